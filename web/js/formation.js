// Results of a formation run (POST/GET /api/runs answering kind "formation"): the formation's
// verdict, closest approach (orbit) and smallest lab separation, one row per pair and per member,
// one track per member in the lab, and the range of each pair flown (mapped back) against the
// satellite twins' and the plan's.

import { fmtNumber, linePlot, memberColor, plotBox, TARGET_COLOR, xyPlot } from "./plots.js";

/** Colour class of a formation verdict. */
const VERDICT_CLASS = { faithful: "ok", degraded: "warn", failed: "bad" };

function cell(tag, text, cls) {
  const c = document.createElement(tag);
  c.textContent = text;
  if (cls) c.className = cls;
  return c;
}

function table(id, caption, head, rows) {
  const t = document.createElement("table");
  t.id = id;
  t.className = "metrics formation-table";
  if (caption) t.append(Object.assign(document.createElement("caption"), { textContent: caption }));
  const thead = document.createElement("thead");
  const tr = document.createElement("tr");
  for (const h of head) tr.append(cell("th", h));
  thead.append(tr);
  const tbody = document.createElement("tbody");
  for (const r of rows) tbody.append(r);
  t.append(thead, tbody);
  const box = document.createElement("div");
  box.className = "table-scroll";
  box.append(t);
  return box;
}

const pairName = (members) => members.map((i) => i + 1).join("–");

/**
 * The columns of one pair's range series as the server passes them on
 * (sim_core.satellite.formation.pair_range_series): orbit time, the flown range (the quadrotors
 * mapped back), the twins' range and the planned range, each a list over the rows both members flew.
 */
export function pairColumns(pair) {
  const has = (k) => Array.isArray(pair[k]);
  return {
    time: has("time_orbit_s") ? "time_orbit_s" : null,
    flown: has("flown_range_m") ? "flown_range_m" : null,
    twin: has("twin_range_m") ? "twin_range_m" : null,
    planned: has("planned_range_m") ? "planned_range_m" : null,
  };
}

/** The lab separation of two members' flown tracks at each common row (the ellipsoid metric). */
export function labSeparation(a, b, downwashRatio) {
  const n = Math.min(a.x.length, b.x.length);
  const out = new Array(n);
  for (let i = 0; i < n; i++) {
    const dz = (a.z[i] - b.z[i]) / downwashRatio;
    out[i] = Math.hypot(a.x[i] - b.x[i], a.y[i] - b.y[i], dz);
  }
  return out;
}

/** The headline of a formation run: its verdict, the closest approach and the smallest lab separation. */
export function formationVerdict(run) {
  const f = run.formation || {};
  const word = f.formation_verdict || (run.status === "diverged" ? "failed" : "completed");
  const limit = run.mapping && run.mapping.min_separation_m;
  const text = `${word.charAt(0).toUpperCase()}${word.slice(1)} formation of ${(run.members || f.members || []).length} quadrotors`
    + ` — closest approach ${fmtNumber(f.closest_approach_m)} m (orbit), smallest lab separation ${fmtNumber(f.min_lab_separation_m)} m`
    + `${limit != null ? ` (limit ${fmtNumber(limit)} m)` : ""}`;
  return { cls: VERDICT_CLASS[word] || "warn", word, text };
}

/**
 * Fill `box` (the formation's tables) and `plots` for a formation run.
 * @param {object} run  the formation answer (kind "formation")
 * @param {object[]} members  [{index, run_id, name, vehicle, status}]
 * @param {object[]} series  each member's GET /api/runs/{run_id}/series answer, in member order
 * @param {object|null} mapping  the formation's mapping preview (FormationMappingResult), for the lab volume and plan
 * @param {object} openRun  (id) => void: open a member's own run
 */
export function showFormationResults(box, plots, { run, members, series, mapping, openRun }) {
  const f = run.formation || {};
  const lab = (run.request && run.request.lab) || {};
  const downwash = (run.mapping && run.mapping.downwash_ratio) || (mapping && mapping.downwash_ratio) || 1;
  box.replaceChildren();
  const facts = [
    ["formation verdict", f.formation_verdict ?? "–", "verdict"],
    ["closest approach (orbit, flown)", `${fmtNumber(f.closest_approach_m)} m`, "closest-approach"],
    ["smallest lab separation (flown, ellipsoid)", `${fmtNumber(f.min_lab_separation_m)} m`, "min-lab-separation"],
    ["separation limit (lab)", run.mapping && run.mapping.min_separation_m != null ? `${fmtNumber(run.mapping.min_separation_m)} m, vertical × ${fmtNumber(downwash)}` : "–", "min-separation"],
    ["λ_L, λ_T (shared)", run.mapping ? `${fmtNumber(run.mapping.length_scale)}, ${fmtNumber(run.mapping.time_scale)}` : "–", "scales"],
  ];
  const dl = document.createElement("dl");
  dl.className = "scales";
  dl.id = "formation-facts";
  for (const [k, v, id] of facts) {
    const d = document.createElement("div");
    d.append(cell("dt", k));
    const dd = cell("dd", v);
    dd.id = `formation-${id}`;
    d.append(dd);
    dl.append(d);
  }
  box.append(dl);

  const pairRows = (f.pairs || []).map((p) => {
    const tr = document.createElement("tr");
    tr.dataset.pair = p.members.join("-");
    tr.append(cell("th", `members ${pairName(p.members)}`),
      cell("td", fmtNumber(p.max_range_error_percent), "num"),
      cell("td", fmtNumber(p.closest_approach_m), "num"),
      cell("td", fmtNumber(p.planned_closest_approach_m), "num"),
      cell("td", fmtNumber(p.min_lab_separation_m), "num"),
      cell("td", fmtNumber(p.min_lab_separation_at_s), "num"),
      cell("td", p.verdict ?? "–", VERDICT_CLASS[p.verdict] || ""));
    return tr;
  });
  box.append(table("formation-pairs", "Pairs: range mapped back against the twins', closest approach (orbit), smallest lab separation",
    ["pair", "max range error (% of max range)", "closest approach (m)", "planned closest (m)", "min lab separation (m)", "at lab time (s)", "verdict"], pairRows));

  const memberMetrics = f.members || [];
  const memberRows = members.map((m, k) => {
    const em = memberMetrics[k] || {};
    const tr = document.createElement("tr");
    tr.dataset.member = String(k);
    tr.dataset.runId = m.run_id;
    const open = document.createElement("a");
    open.href = `#run=${m.run_id}`;
    open.textContent = "open run";
    open.addEventListener("click", (e) => {
      e.preventDefault();
      openRun(m.run_id);
    });
    const csv = document.createElement("a");
    csv.href = `/api/runs/${m.run_id}/series?format=csv`;
    csv.setAttribute("download", `run-${m.run_id}.csv`);
    csv.textContent = "series CSV ↓";
    const links = document.createElement("td");
    links.append(open, " · ", csv);
    const swatch = document.createElement("i");
    swatch.className = "swatch";
    swatch.style.background = memberColor(k);
    // The stored name starts with the server's own 0-based "member i: "; the page counts from 1.
    const who = cell("th", ` member ${k + 1}: ${String(m.name || "").replace(/^member \d+:\s*/, "")}`);
    who.prepend(swatch);
    tr.append(who, cell("td", typeof m.vehicle === "string" ? m.vehicle : (m.vehicle && m.vehicle.preset) || "–"),
      cell("td", em.verdict ?? m.status ?? "–", VERDICT_CLASS[em.verdict] || ({ faithful: "ok", infeasible: "bad" })[em.verdict] || ""),
      cell("td", fmtNumber(em.max_error_percent), "num"), links);
    return tr;
  });
  box.append(table("formation-members", "Members: each satellite's emulation on its own quadrotor",
    ["member", "quadrotor", "verdict", "orbit max error (% of maneuver)", ""], memberRows));

  const reasons = (f.reasons || []).filter((r) => typeof r === "string" || (r && r.message));
  if (reasons.length) {
    const ul = document.createElement("ul");
    ul.className = "emulation-reasons";
    ul.id = "formation-reasons";
    for (const r of reasons) ul.append(cell("li", typeof r === "string" ? r : r.message));
    box.append(ul);
  }
  box.classList.remove("hidden");

  plots.replaceChildren();
  const tracks = series.map((sr) => sr.series);
  drawLab(plots, tracks, lab, mapping);
  for (const p of run.pairs || []) drawPairRange(plots, p);
  if (tracks.length > 1 && run.mapping && run.mapping.min_separation_m != null) drawSeparations(plots, run, tracks, downwash);
}

/** Top and side views of the lab: one flown track (solid) and reference (dashed) per member. */
function drawLab(plots, tracks, lab, mapping) {
  const lo = lab.volume_min_m;
  const hi = lab.volume_max_m;
  const first = mapping && mapping.members && mapping.members[0] && mapping.members[0].lab;
  const view = (title, j, yLabel) => ({
    title, xLabel: "lab x", yLabel, unit: "m", height: 300,
    tracks: [
      // The target first: a member holding the LVLH origin is drawn over it, not hidden under it.
      ...(first ? [{ label: "target (LVLH origin)", x: [first.target_m[0]], y: [first.target_m[j]], color: TARGET_COLOR, marker: true }] : []),
      ...tracks.map((s, k) => ({ label: `member ${k + 1} flown`, x: s.x, y: s[["x", "y", "z"][j]], t: s.t, color: memberColor(k), width: 2, marker: true })),
      ...tracks.map((s, k) => ({ label: `member ${k + 1} reference`, x: s.x_ref, y: s[`${["x", "y", "z"][j]}_ref`], t: s.t, color: memberColor(k), dash: true, width: 1 })),
    ],
    rects: lo && hi ? [{ x0: lo[0], y0: lo[j], x1: hi[0], y1: hi[j], label: "flight volume", color: "#777" }] : [],
  });
  xyPlot(plotBox(plots, "plot-formation-top"), view("Lab, top view: every member's quadrotor, flown vs reference", 1, "lab y"));
  xyPlot(plotBox(plots, "plot-formation-side"), view("Lab, side view: every member's quadrotor, flown vs reference", 2, "lab z"));
}

/** One pair's range in orbit metres: the quadrotors mapped back, the satellite twins, the plan. */
function drawPairRange(plots, pair) {
  const c = pairColumns(pair);
  if (!c.time) return;
  const series = [];
  if (c.planned) series.push({ label: "planned (CW)", values: pair[c.planned], color: memberColor(2), width: 2.5 });
  if (c.twin) series.push({ label: "satellite twins", values: pair[c.twin], color: memberColor(1), width: 1.8 });
  if (c.flown) series.push({ label: "quadrotors, mapped back", values: pair[c.flown], color: memberColor(3), dash: [6, 4], width: 1.8 });
  const box = plotBox(plots, `plot-pair-range-${pair.members.join("-")}`);
  box.dataset.pair = pair.members.join("-");
  linePlot(box, {
    title: `Range between members ${pairName(pair.members)} (orbit): quadrotors mapped back vs twins vs plan`, unit: "m",
    x: pair[c.time], xLabel: "orbit time (s)", height: 200, series,
  });
}

/** Every pair's lab separation over lab time from the flown tracks, against the limit. */
function drawSeparations(plots, run, tracks, downwash) {
  const limit = run.mapping.min_separation_m;
  const t = tracks[0].t;
  const series = [];
  for (let i = 0; i < tracks.length; i++) {
    for (let j = i + 1; j < tracks.length; j++) {
      series.push({ label: `members ${i + 1}–${j + 1}`, values: labSeparation(tracks[i], tracks[j], downwash), color: memberColor(i + j) });
    }
  }
  series.push({ label: "limit", values: t.map(() => limit), color: TARGET_COLOR, dash: [3, 3], width: 1 });
  const n = Math.min(...tracks.map((s) => s.t.length));
  linePlot(plotBox(plots, "plot-formation-separation"), {
    title: `Lab separation of each pair (ellipsoid: vertical ÷ ${fmtNumber(downwash)}), flown`, unit: "m",
    x: t.slice(0, n), xLabel: "lab time (s)", height: 200, series: series.map((s) => ({ ...s, values: s.values.slice(0, n) })),
  });
}
