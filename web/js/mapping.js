// Mapping preview: λ_L, λ_T, the feasibility verdict with its reasons, the quadrotor-side demands
// against their limits, and the scaled trajectory in the flight volume (top and side views).

import { COLORS, fmtNumber, memberColor, TARGET_COLOR, xyPlot } from "./plots.js";

const CHECK_LABELS = {
  horizontal_acceleration: "peak horizontal acceleration",
  climb_acceleration: "peak climb acceleration",
  descent_acceleration: "peak descent acceleration",
  thrust: "peak total thrust",
  tilt: "peak tilt",
  speed: "peak speed",
  angular_acceleration: "peak roll/pitch angular acceleration",
  flight_time_budget: "lab flight duration",
  flight_volume: "largest excursion from hover centre",
  held_attitude: "held attitude's roll/pitch",
};

function row(cells, cls) {
  const tr = document.createElement("tr");
  if (cls) tr.className = cls;
  for (const c of cells) {
    const td = document.createElement("td");
    if (c && typeof c === "object") {
      td.textContent = c.text;
      if (c.cls) td.className = c.cls;
      if (c.title) td.title = c.title;
    } else {
      td.textContent = c;
    }
    tr.append(td);
  }
  return tr;
}

/** Bar of |required| / available (full width = available; red past it), or the word why there is none. */
function bar(p) {
  const box = document.createElement("div");
  box.className = "need-bar";
  if (p.available == null || !Number.isFinite(p.available) || p.available <= 0 || !Number.isFinite(p.lab_value)) {
    box.textContent = p.ok ? "ok" : "not met";
    box.classList.add(p.ok ? "ok" : "bad");
    return box;
  }
  const share = Math.abs(p.lab_value) / p.available;
  const fill = document.createElement("span");
  fill.className = `fill ${p.ok ? "ok" : "bad"}`;
  fill.style.width = `${Math.min(100, 100 * share)}%`;
  const label = document.createElement("small");
  label.textContent = `${fmtNumber(100 * share)} %`;
  box.title = `${fmtNumber(Math.abs(p.lab_value))} of ${fmtNumber(p.available)} ${p.unit || ""} (${fmtNumber(100 * share)} %)`;
  box.dataset.share = String(share);
  box.append(fill, label);
  return box;
}

/**
 * Explanations the mapping result carries besides its limit reasons: string fields named
 * "…reason…" or "…stability…" (top level, or in time_scale_range), or a {reason} object under such a name.
 */
export function mappingNotes(result) {
  const out = [];
  const look = (obj, where) => {
    for (const [k, v] of Object.entries(obj || {})) {
      if (!/reason|stability/.test(k) || k === "reasons") continue;
      if (typeof v === "string" && v) out.push(`${where}${k.replace(/_/g, " ")}: ${v}`);
      else if (v && typeof v === "object" && typeof v.reason === "string") out.push(`${where}${k.replace(/_/g, " ")}: ${v.reason}`);
    }
  };
  look(result, "");
  look(result.time_scale_range, "λ_T ");
  return out;
}

/** Every quantity over its limit in the mapping's two tables (quadrotor checks, scaled parameters). */
export function overLimits(result) {
  const out = [];
  for (const [name, c] of Object.entries(result.quadrotor || {})) if (!c.ok) out.push(CHECK_LABELS[name] || name.replace(/_/g, " "));
  for (const [name, c] of Object.entries(result.satellite_limits || {})) if (!c.ok) out.push(`satellite ${name.replace(/^satellite_/, "").replace(/_/g, " ")}`);
  for (const p of result.quadrotor_parameters || []) if (!p.ok) out.push(p.name.replace(/_/g, " "));
  return [...new Set(out)];
}

/** The mapping's headline: feasible within every limit only when no table row is over. */
export function mappingHeadline(result, over = overLimits(result)) {
  const n = over.length;
  const list = over.slice(0, 3).join(", ") + (n > 3 ? `, and ${n - 3} more` : "");
  if (!result.feasible) {
    const k = result.reasons.length;
    return { cls: "bad", text: `Not feasible: ${k} limit${k === 1 ? "" : "s"} exceeded${n ? ` (over: ${list})` : ""}` };
  }
  if (n) return { cls: "warn", text: `Feasible by the mapping's checks, but ${n} quantit${n === 1 ? "y is" : "ies are"} over what the quadrotor has: ${list}` };
  return { cls: "ok", text: "Feasible: the quadrotor can fly this maneuver within every limit" };
}

/** The pair that comes closest in the lab by the plan (or null): the formation's tightest spot. */
export function formationClosest(result) {
  const pairs = (result.pairs || []).filter((p) => Number.isFinite(p.min_lab_separation_m));
  return pairs.length ? pairs.reduce((a, b) => (b.min_lab_separation_m < a.min_lab_separation_m ? b : a)) : null;
}

export class MappingPreview {
  constructor(root) {
    this.root = root;
    this.state = root.querySelector("#mapping-state");
    this.verdict = root.querySelector("#mapping-verdict");
    this.scales = root.querySelector("#mapping-scales");
    this.reasons = root.querySelector("#mapping-reasons");
    this.checks = root.querySelector("#mapping-checks tbody");
    this.parameters = root.querySelector("#mapping-parameters");
    this.top = root.querySelector("#mapping-top");
    this.side = root.querySelector("#mapping-side");
    this.result = null;
    this.updates = 0;
  }

  busy(text) {
    this.state.textContent = text;
    this.root.dataset.state = "busy";
  }

  failed(text) {
    this.result = null;
    this.state.textContent = "";
    this.root.dataset.state = "error";
    this.verdict.className = "verdict warn";
    this.verdict.textContent = text;
    this.scales.replaceChildren();
    this.reasons.replaceChildren();
    this.checks.replaceChildren();
    this.checks.closest("table").classList.add("hidden");
    this.parameters.classList.add("hidden");
    this.parameters.querySelector("tbody").replaceChildren();
    this.top.replaceChildren();
    this.side.replaceChildren();
  }

  show(result, lab) {
    if (result && result.is_formation) {
      this.showFormation(result, lab);
      return;
    }
    this.root.dataset.formation = "false";
    this.result = result;
    this.updates += 1;
    this.root.dataset.state = "ready";
    this.root.dataset.updates = String(this.updates);
    this.state.textContent = `updated ${new Date().toLocaleTimeString()}`;
    // The headline says what the tables below it say: a limit over in either table is named here.
    const over = overLimits(result);
    const { cls, text } = mappingHeadline(result, over);
    this.verdict.className = `verdict ${cls}`;
    this.verdict.dataset.over = String(over.length);
    this.verdict.textContent = text;

    const range = result.time_scale_range || {};
    const scales = [
      ["λ_L (lab m / orbit m)", fmtNumber(result.length_scale), "length-scale"],
      ["λ_T (lab s / orbit s)", fmtNumber(result.time_scale), "time-scale"],
      ["λ_T allowed", `${range.minimum == null ? "any" : `≥ ${fmtNumber(range.minimum)}`} · ≤ ${fmtNumber(range.maximum)}`, "time-scale-range"],
      ["accel. scale λ_L/λ_T²", fmtNumber(result.length_scale / result.time_scale ** 2), null],
      ["orbit period", `${fmtNumber(result.orbit.period_s)} s`, null],
      ["maneuver", `${result.maneuver.type.replace(/_/g, " ")}, ${fmtNumber(result.maneuver.duration_s)} s, ${fmtNumber(result.maneuver.size_m)} m`, null],
      ["lab flight", `${fmtNumber(result.lab.duration_s)} s of ${fmtNumber(result.lab.flight_time_budget_s)} s budget`, "lab-duration"],
      ["lab size of maneuver", `${fmtNumber(result.lab.size_m)} m`, null],
      ["held yaw", `${fmtNumber(result.attitude.held_yaw_deg)} deg`, null],
      ["satellite Δv", `${fmtNumber(result.satellite.delta_v_m_s)} m/s`, null],
    ];
    this.scales.replaceChildren(...scales.map(([k, v, id]) => {
      const d = document.createElement("div");
      const dt = document.createElement("dt");
      dt.textContent = k;
      const dd = document.createElement("dd");
      dd.textContent = v;
      if (id) dd.id = `mapping-${id}`;
      d.append(dt, dd);
      return d;
    }));

    this.reasons.replaceChildren(...result.reasons.map((r) => {
      const li = document.createElement("li");
      li.textContent = r.message;
      li.dataset.limit = r.limit;
      return li;
    }));
    // Why the mapping chose (or changed, or refused) its time scale, when the server says: e.g. the
    // satellite loop's stability at the control rate.
    const notes = mappingNotes(result);
    let box = this.root.querySelector("#mapping-notes");
    if (!box) {
      box = document.createElement("ul");
      box.id = "mapping-notes";
      box.className = "mapping-notes muted";
      this.reasons.after(box);
    }
    box.replaceChildren(...notes.map((text) => Object.assign(document.createElement("li"), { textContent: text })));

    const rows = [];
    for (const [name, c] of Object.entries(result.quadrotor)) {
      rows.push(row([
        { text: CHECK_LABELS[name] || name.replace(/_/g, " "), title: c.description },
        { text: fmtNumber(c.required), cls: "num" },
        { text: fmtNumber(c.available), cls: "num" },
        c.unit,
        { text: c.ok ? "ok" : `${fmtNumber(100 * (c.required / c.available - 1))} % over`, cls: c.ok ? "ok" : "bad" },
      ], c.ok ? "" : "over"));
    }
    for (const [name, c] of Object.entries(result.satellite_limits || {})) {
      rows.push(row([
        { text: `satellite: ${name.replace(/^satellite_/, "")}`, title: c.description },
        { text: fmtNumber(c.required), cls: "num" },
        { text: fmtNumber(c.available), cls: "num" },
        c.unit,
        { text: c.ok ? "ok" : "over", cls: c.ok ? "ok" : "bad" },
      ], c.ok ? "" : "over"));
    }
    this.checks.replaceChildren(...rows);
    this.checks.closest("table").classList.remove("hidden");
    this.showParameters(result.quadrotor_parameters);
    this.plot(result, lab);
  }

  /**
   * A formation's preview (FormationMappingResult): the one map (λ_L, λ_T), the verdict with every
   * member's and every separation reason, the planned closest lab separation of each pair against
   * the limit, each member's quadrotor checks, and every member's scaled trajectory in the volume.
   */
  showFormation(result, lab) {
    this.result = result;
    this.updates += 1;
    this.root.dataset.state = "ready";
    this.root.dataset.formation = "true";
    this.root.dataset.updates = String(this.updates);
    this.state.textContent = `updated ${new Date().toLocaleTimeString()}`;
    const members = result.members || [];
    const pairs = result.pairs || [];
    const k = (result.reasons || []).length;
    const separation = (result.reasons || []).filter((r) => r.limit === "min_separation").length;
    this.verdict.className = `verdict ${result.feasible ? "ok" : "bad"}`;
    this.verdict.dataset.over = String(k);
    this.verdict.textContent = result.feasible
      ? `Feasible formation: ${members.length} quadrotors fly it within every limit, apart by at least the separation`
      : `Not feasible: ${k} limit${k === 1 ? "" : "s"} exceeded${separation ? ` (${separation} separation)` : ""}`;
    const closest = formationClosest(result);
    const scales = [
      ["λ_L (lab m / orbit m), shared", fmtNumber(result.length_scale), "length-scale"],
      ["λ_T (lab s / orbit s), shared", fmtNumber(result.time_scale), "time-scale"],
      ["accel. scale λ_L/λ_T²", fmtNumber(result.length_scale / result.time_scale ** 2), null],
      ["members", String(members.length), "members"],
      ["separation limit (lab)", `${fmtNumber(result.min_separation_m)} m, vertical × ${fmtNumber(result.downwash_ratio)}`, "min-separation"],
      ["closest planned lab separation", closest ? `${fmtNumber(closest.min_lab_separation_m)} m, members ${closest.members.map((i) => i + 1).join("–")} at ${fmtNumber(closest.min_lab_separation_at_s)} s` : "–", "min-lab-separation"],
    ];
    if (members[0] && members[0].lab) scales.push(["lab flight", `${fmtNumber(members[0].lab.duration_s)} s of ${fmtNumber(members[0].lab.flight_time_budget_s)} s budget`, "lab-duration"]);
    members.forEach((m, i) => {
      if (m.maneuver) scales.push([`member ${i + 1} maneuver`, `${m.maneuver.type.replace(/_/g, " ")}, ${fmtNumber(m.maneuver.duration_s)} s, ${fmtNumber(m.maneuver.size_m)} m`, `member-${i + 1}-maneuver`]);
    });
    this.scales.replaceChildren(...scales.map(([key, v, id]) => {
      const d = document.createElement("div");
      const dt = document.createElement("dt");
      dt.textContent = key;
      const dd = document.createElement("dd");
      dd.textContent = v;
      if (id) dd.id = `mapping-${id}`;
      d.append(dt, dd);
      return d;
    }));
    this.reasons.replaceChildren(...(result.reasons || []).map((r) => {
      const li = document.createElement("li");
      li.textContent = r.message;
      li.dataset.limit = r.limit;
      return li;
    }));
    const notes = this.root.querySelector("#mapping-notes");
    if (notes) notes.replaceChildren();
    const rows = [];
    for (const p of pairs) {
      const ok = !(p.min_lab_separation_m < result.min_separation_m);
      const tr = row([
        { text: `members ${p.members.map((i) => i + 1).join("–")}: closest lab separation (ellipsoid)` },
        { text: fmtNumber(result.min_separation_m), cls: "num" },
        { text: fmtNumber(p.min_lab_separation_m), cls: "num" },
        "m",
        { text: ok ? "ok" : "too close", cls: ok ? "ok" : "bad" },
      ], ok ? "" : "over");
      tr.dataset.pair = p.members.join("-");
      rows.push(tr);
    }
    members.forEach((m, i) => {
      for (const [name, c] of Object.entries(m.quadrotor || {})) {
        rows.push(row([
          { text: `member ${i + 1}: ${CHECK_LABELS[name] || name.replace(/_/g, " ")}`, title: c.description },
          { text: fmtNumber(c.required), cls: "num" },
          { text: fmtNumber(c.available), cls: "num" },
          c.unit,
          { text: c.ok ? "ok" : `${fmtNumber(100 * (c.required / c.available - 1))} % over`, cls: c.ok ? "ok" : "bad" },
        ], c.ok ? "" : "over"));
      }
    });
    this.checks.replaceChildren(...rows);
    this.checks.closest("table").classList.remove("hidden");
    this.showParameters(null);
    this.plotFormation(result, lab);
  }

  /** Every member's scaled trajectory (one colour each) with the target and the hover centre. */
  plotFormation(result, lab) {
    const members = result.members || [];
    if (!members.length) {
      this.top.replaceChildren();
      this.side.replaceChildren();
      return;
    }
    const lo = lab.volume_min_m;
    const hi = lab.volume_max_m;
    const c = members[0].lab.hover_centre_m;
    const target = members[0].lab.target_m;
    const view = (title, j, yLabel) => ({
      unit: "m", height: 230, title, xLabel: "lab x", yLabel,
      tracks: [
        // The target first: a member holding the LVLH origin is drawn over it, not hidden under it.
        { label: "target (LVLH origin)", x: [target[0]], y: [target[j]], color: TARGET_COLOR, marker: true },
        ...members.map((m, i) => {
          const p = m.trajectory.position_m;
          return { label: `member ${i + 1} reference`, x: p.map((r) => r[0]), y: p.map((r) => r[j]), t: m.trajectory.time_s, color: memberColor(i), marker: true };
        }),
        { label: "hover centre", x: [c[0]], y: [c[j]], color: "#000", marker: "ring" },
      ],
      rects: [{ x0: lo[0], y0: lo[j], x1: hi[0], y1: hi[j], label: "flight volume", color: "#777" }],
    });
    xyPlot(this.top, view("Scaled trajectories of every member, top view", 1, "lab y"));
    xyPlot(this.side, view("Scaled trajectories of every member, side view", 2, "lab z"));
  }

  /** The satellite's quantities scaled to the lab, each with a bar: required (lab value) vs available. */
  showParameters(list) {
    const body = this.parameters.querySelector("tbody");
    if (!Array.isArray(list) || !list.length) {
      body.replaceChildren();
      this.parameters.classList.add("hidden");
      return;
    }
    body.replaceChildren(...list.map((p) => {
      const tr = row([
        { text: p.name.replace(/_/g, " "), title: p.description || "" },
        { text: fmtNumber(p.satellite_value), cls: "num" },
        { text: fmtNumber(p.lab_value), cls: "num" },
        { text: p.available == null ? "–" : fmtNumber(p.available), cls: "num" },
        p.unit || "",
        "",
      ], p.ok ? "" : "over");
      tr.dataset.parameter = p.name;
      tr.dataset.ok = String(!!p.ok);
      tr.lastChild.append(bar(p));
      return tr;
    }));
    this.parameters.classList.remove("hidden");
  }

  plot(result, lab) {
    const p = result.trajectory.position_m;
    const x = p.map((r) => r[0]);
    const y = p.map((r) => r[1]);
    const z = p.map((r) => r[2]);
    const t = result.trajectory.time_s;
    const lo = lab.volume_min_m;
    const hi = lab.volume_max_m;
    const c = result.lab.hover_centre_m;
    const target = result.lab.target_m;
    const common = { unit: "m", height: 230 };
    xyPlot(this.top, {
      ...common,
      title: "Scaled trajectory, top view",
      xLabel: "lab x",
      yLabel: "lab y",
      tracks: [
        { label: "quadrotor reference", x, y, t, color: COLORS[0], marker: true },
        { label: "target", x: [target[0]], y: [target[1]], color: TARGET_COLOR, marker: true },
        { label: "hover centre", x: [c[0]], y: [c[1]], color: "#000", marker: "ring" },
      ],
      rects: [{ x0: lo[0], y0: lo[1], x1: hi[0], y1: hi[1], label: "flight volume", color: "#777" }],
    });
    xyPlot(this.side, {
      ...common,
      title: "Scaled trajectory, side view",
      xLabel: "lab x",
      yLabel: "lab z",
      tracks: [
        { label: "quadrotor reference", x, y: z, t, color: COLORS[0], marker: true },
        { label: "target", x: [target[0]], y: [target[2]], color: TARGET_COLOR, marker: true },
        { label: "hover centre", x: [c[0]], y: [c[2]], color: "#000", marker: "ring" },
      ],
      rects: [{ x0: lo[0], y0: lo[2], x1: hi[0], y1: hi[2], label: "flight volume", color: "#777" }],
    });
  }
}
