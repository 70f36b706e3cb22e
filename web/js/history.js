// Run history: the stored runs (GET /api/runs) with their maneuver, controller, verdict and date;
// open one in the results tab, tick two or more to overlay their tracks and errors, delete.
// The member runs of a formation (their list items name it: `formation_id`, `member`) show as one
// row for the formation, read with GET /api/runs/{formation_id}: opened, the results tab shows
// the formation as after flying it; deleted, the formation goes with its members.

import { api } from "./api.js";
import { COLORS, fmtNumber, linePlot, plotBox, xyPlot } from "./plots.js";
import { formationVerdict } from "./formation.js";
import { VERDICT_CLASS } from "./results.js";

const PAGE_SIZE = 50;

function cell(text, cls) {
  const td = document.createElement("td");
  if (text instanceof Node) td.append(text);
  else td.textContent = text;
  if (cls) td.className = cls;
  return td;
}

/** A run's verdict word: the emulation's, else diverged / completed. */
export function runVerdict(metrics) {
  if (!metrics) return "–";
  const em = metrics.emulation;
  if (em && em.verdict) return em.verdict; // an emulation's one word, a divergence included
  return metrics.diverged ? "diverged" : "completed";
}

/**
 * `values` sampled at times `ts`, linearly interpolated at the times `t` of a common grid; null
 * outside [ts[0], ts[last]] (a run that ended earlier, or started later, draws nothing there).
 */
export function resample(ts, values, t) {
  const out = new Array(t.length).fill(null);
  const n = ts.length;
  if (!n) return out;
  const tol = 1e-9 * Math.max(1, Math.abs(ts[n - 1]));
  let j = 0;
  for (let i = 0; i < t.length; i++) {
    const x = t[i];
    if (x < ts[0] - tol || x > ts[n - 1] + tol) continue;
    while (j < n - 2 && ts[j + 1] < x) j++;
    const k = Math.min(j + 1, n - 1);
    const a = values[j];
    const b = values[k];
    if (a == null || b == null) continue;
    const span = ts[k] - ts[j];
    const f = span > 0 ? Math.min(1, Math.max(0, (x - ts[j]) / span)) : 0;
    out[i] = a + f * (b - a);
  }
  return out;
}

/**
 * The rows of a page of GET /api/runs: `{kind: "run", run}` for a run of its own, one
 * `{kind: "formation", id, runs}` for the member runs of each formation (where its newest member
 * on the page is), in the page's order.
 */
export function historyRows(items) {
  const rows = [];
  const formations = new Map();
  for (const run of items) {
    if (run.formation_id == null) {
      rows.push({ kind: "run", run });
      continue;
    }
    let row = formations.get(run.formation_id);
    if (!row) {
      row = { kind: "formation", id: run.formation_id, runs: [] };
      formations.set(run.formation_id, row);
      rows.push(row);
    }
    row.runs.push(run);
  }
  return rows;
}

/** Legend names that tell runs apart: a name shared by several runs gets each run's id (and time). */
export function distinctNames(runs) {
  const count = new Map();
  for (const r of runs) count.set(r.name, (count.get(r.name) || 0) + 1);
  return runs.map((r) => {
    if (count.get(r.name) === 1) return r.name;
    const when = new Date(r.created_at);
    const time = Number.isNaN(when.getTime()) ? "" : ` ${when.toLocaleTimeString()}`;
    return `${r.name} (#${String(r.id).slice(0, 6)}${time})`;
  });
}

const MAX_GRID_POINTS = 20_001;

/** A common time grid: from the earliest start to the latest end at the finest row spacing (capped). */
export function commonGrid(times) {
  const starts = times.filter((ts) => ts.length).map((ts) => ts[0]);
  const ends = times.filter((ts) => ts.length).map((ts) => ts[ts.length - 1]);
  if (!starts.length) return [];
  const t0 = Math.min(...starts);
  const t1 = Math.max(...ends);
  let step = Infinity;
  for (const ts of times) if (ts.length > 1) step = Math.min(step, (ts[ts.length - 1] - ts[0]) / (ts.length - 1));
  if (!(step > 0) || !(t1 > t0)) return [t0];
  const n = Math.min(MAX_GRID_POINTS, Math.floor((t1 - t0) / step + 1e-9) + 1);
  const dt = (t1 - t0) / (n - 1);
  return Array.from({ length: n }, (_, i) => (i === n - 1 ? t1 : t0 + i * dt));
}

export class HistoryPanel {
  /**
   * @param root  the history tab
   * @param ctx   {openRun: (id) => Promise}
   */
  constructor(root, ctx) {
    this.root = root;
    this.ctx = ctx;
    this.body = root.querySelector("#history-table tbody");
    this.state = root.querySelector("#history-state");
    this.plots = root.querySelector("#history-plots");
    this.details = new Map(); // id -> RunOut or FormationRunOut (a stored run or formation never changes)
    this.formations = new Set(); // ids of the formation rows shown (left out of overlays)
    root.querySelector("#history-refresh").addEventListener("click", () => this.refresh());
    root.querySelector("#history-overlay").addEventListener("click", () => this.overlay(this.selected()));
    root.querySelector("#history-delete").addEventListener("click", () => this.remove(this.selected()));
  }

  selected() {
    return [...this.body.querySelectorAll("input[name=history-pick]:checked")].map((b) => b.value);
  }

  async detail(id) {
    if (!this.details.has(id)) this.details.set(id, await api.get(`/api/runs/${id}`));
    return this.details.get(id);
  }

  async refresh() {
    this.root.dataset.state = "busy";
    this.state.textContent = "loading the stored runs…";
    try {
      const page = await api.get(`/api/runs?limit=${PAGE_SIZE}`);
      const rows = historyRows(page.items);
      // One GET per row: a run's own, or the formation's (not one per member).
      const details = await Promise.all(rows.map((r) => this.detail(r.kind === "run" ? r.run.id : r.id).catch(() => null)));
      this.formations = new Set(rows.filter((r) => r.kind === "formation").map((r) => r.id));
      this.body.replaceChildren(...rows.map((r, i) => (r.kind === "run" ? this.row(r.run, details[i]) : this.formationRow(r, details[i]))));
      const members = rows.reduce((n, r) => n + (r.kind === "formation" ? r.runs.length : 0), 0);
      const grouped = members
        ? ` (${members} of them the member runs of ${this.formations.size === 1 ? "1 formation, shown as one row" : `${this.formations.size} formations, one row per formation`})`
        : "";
      this.state.textContent = page.total
        ? `${page.total} stored run${page.total === 1 ? "" : "s"}${page.total > page.items.length ? `, newest ${page.items.length} shown` : ""}${grouped}`
        : "No stored runs yet: run an emulation.";
      this.root.dataset.state = "ready";
    } catch (err) {
      this.state.textContent = `Cannot list the runs: ${err.message}`;
      this.root.dataset.state = "error";
    }
  }

  row(run, detail) {
    const tr = document.createElement("tr");
    tr.dataset.runId = run.id;
    const pick = document.createElement("input");
    pick.type = "checkbox";
    pick.name = "history-pick";
    pick.value = run.id;
    pick.setAttribute("aria-label", `select ${run.name}`);
    const sc = detail ? detail.scenario : null;
    const ref = sc && sc.reference;
    const maneuver = ref && ref.type === "satellite" ? ref.satellite.maneuver.type.replace(/_/g, " ") : ref ? ref.type : "–";
    const controller = sc ? sc.controller.type.replace(/_/g, " ") : "–";
    const verdict = runVerdict(run.metrics);
    const badge = document.createElement("span");
    badge.className = `verdict ${VERDICT_CLASS[verdict] || "ok"}`;
    badge.textContent = verdict;
    const open = document.createElement("button");
    open.type = "button";
    open.textContent = "open";
    open.className = "history-open";
    open.addEventListener("click", () => this.ctx.openRun(run.id));
    const del = document.createElement("button");
    del.type = "button";
    del.textContent = "delete";
    del.className = "history-delete";
    del.addEventListener("click", () => this.remove([run.id]));
    const when = new Date(run.created_at);
    tr.append(cell(pick), cell(run.name), cell(maneuver), cell(controller), cell(badge),
      cell(Number.isNaN(when.getTime()) ? String(run.created_at) : when.toLocaleString()), cell(open), cell(del));
    tr.cells[2].dataset.field = "maneuver";
    tr.cells[3].dataset.field = "controller";
    tr.cells[4].dataset.field = "verdict";
    return tr;
  }

  /**
   * One row for a formation: its name, "formation of N satellites", the members' maneuvers, its
   * controller and the formation verdict (from its FormationRunOut, `detail`); open and delete
   * act on the formation (GET / DELETE /api/runs/{formation_id}).
   */
  formationRow(group, detail) {
    const tr = document.createElement("tr");
    tr.dataset.runId = group.id;
    tr.dataset.formation = "true";
    const members = detail && Array.isArray(detail.members) ? detail.members.length : group.runs.length;
    tr.dataset.members = String(members);
    const pick = document.createElement("input");
    pick.type = "checkbox";
    pick.name = "history-pick";
    pick.value = group.id;
    const name = detail ? detail.name : `formation ${group.id.slice(0, 6)}`;
    pick.setAttribute("aria-label", `select ${name}`);
    pick.title = "A formation is left out of overlays (open it to see every member's track); ticked, Delete ticked deletes it with its member runs.";
    const title = document.createElement("span");
    title.textContent = name;
    const size = document.createElement("span");
    size.className = "muted small history-formation-size";
    size.textContent = ` · formation of ${members} satellite${members === 1 ? "" : "s"}`;
    size.title = `${members} satellites flown as one batch, one quadrotor each; the row stands for its ${members} member runs`;
    const nameCell = document.createElement("span");
    nameCell.append(title, size);
    const satellites = detail && detail.request && Array.isArray(detail.request.satellites) ? detail.request.satellites : [];
    const maneuvers = [...new Set(satellites.map((s) => (s.maneuver && s.maneuver.type ? s.maneuver.type.replace(/_/g, " ") : "–")))];
    const ctl = detail ? detail.controller : null;
    const controller = typeof ctl === "string" ? ctl.replace(/_/g, " ") : ctl && ctl.type ? ctl.type.replace(/_/g, " ") : "–";
    const verdict = detail ? formationVerdict(detail) : { word: "–", cls: "warn" };
    const badge = document.createElement("span");
    badge.className = `verdict ${detail ? verdict.cls : ""}`;
    badge.textContent = verdict.word;
    if (detail) badge.title = verdict.text;
    const open = document.createElement("button");
    open.type = "button";
    open.textContent = "open";
    open.className = "history-open";
    open.addEventListener("click", () => this.ctx.openRun(group.id));
    const del = document.createElement("button");
    del.type = "button";
    del.textContent = "delete";
    del.className = "history-delete";
    del.title = `delete the formation with its ${members} member runs`;
    del.addEventListener("click", () => this.remove([group.id]));
    const when = new Date(detail ? detail.created_at : group.runs[0].created_at);
    tr.append(cell(pick), cell(nameCell), cell(maneuvers.length ? maneuvers.join(" + ") : "–"), cell(controller), cell(badge),
      cell(Number.isNaN(when.getTime()) ? "–" : when.toLocaleString()), cell(open), cell(del));
    tr.cells[1].dataset.field = "name";
    tr.cells[2].dataset.field = "maneuver";
    tr.cells[3].dataset.field = "controller";
    tr.cells[4].dataset.field = "verdict";
    return tr;
  }

  async remove(ids) {
    if (!ids.length) {
      this.state.textContent = "tick the runs to delete first";
      return;
    }
    // A formation's id deletes the formation with its member runs (DELETE /api/runs/{formation_id}).
    const formations = ids.filter((id) => this.formations.has(id)).length;
    for (const id of ids) {
      await api.del(`/api/runs/${id}`).catch(() => null);
      this.details.delete(id);
    }
    await this.refresh();
    const runs = ids.length - formations;
    const what = [runs ? `${runs} run${runs === 1 ? "" : "s"}` : "", formations ? `${formations} formation${formations === 1 ? "" : "s"} with ${formations === 1 ? "its" : "their"} member runs` : ""];
    this.state.textContent = `deleted ${what.filter(Boolean).join(" and ")}; ${this.state.textContent}`;
  }

  /** Position, tracking error and (for emulations) the mapped-back orbit track of the picked runs, overlaid. */
  async overlay(picked) {
    const ids = picked.filter((id) => !this.formations.has(id)); // a formation's tracks are in its own results
    const left = picked.length - ids.length;
    if (ids.length < 2) {
      this.state.textContent = `tick two or more runs to overlay them${left ? " (formations are left out of overlays: open one to see its members' tracks)" : ""}`;
      return;
    }
    this.root.dataset.overlay = "busy";
    const runs = await Promise.all(ids.map(async (id) => ({ run: await this.detail(id), series: (await api.get(`/api/runs/${id}/series`)).series })));
    this.plots.replaceChildren();
    const box = (id) => plotBox(this.plots, id);
    const color = (i) => COLORS[i % COLORS.length];
    // One time grid for all (uPlot shares x): the finest row spacing of the picked runs over the
    // longest span, each run interpolated onto it and absent outside its own span, so runs with
    // different row spacings or lengths all draw.
    const names = distinctNames(runs.map((r) => r.run));
    const t = commonGrid(runs.map((r) => r.series.t));
    const onGrid = (s, values) => resample(s.t, values, t);
    for (const a of ["x", "y", "z"]) {
      linePlot(box(`history-position-${a}`), {
        title: `Position ${a}`, unit: "m", x: t, sync: "history", height: 170,
        series: runs.map((r, i) => ({ label: names[i], values: onGrid(r.series, r.series[a]), color: color(i) })),
      });
    }
    linePlot(box("history-error"), {
      title: "Tracking error |p − p_ref|", unit: "m", x: t, sync: "history",
      series: runs.map((r, i) => {
        const s = r.series;
        return { label: names[i], color: color(i), values: onGrid(s, s.t.map((_, k) => Math.hypot(s.x[k] - s.x_ref[k], s.y[k] - s.y_ref[k], s.z[k] - s.z_ref[k]))) };
      }),
    });
    const orbit = runs.filter((r) => r.series.lvlh_x_m);
    if (orbit.length) {
      xyPlot(box("history-orbit"), {
        title: "Orbit tracks in LVLH (mapped back)", xLabel: "along-track y", yLabel: "radial x", unit: "m", height: 300,
        tracks: orbit.map((r, i) => ({ label: names[runs.indexOf(r)], x: r.series.lvlh_y_m, y: r.series.lvlh_x_m, color: color(runs.indexOf(r)), marker: true, dash: i > 0 })),
      });
    }
    const caption = document.createElement("p");
    caption.className = "muted small";
    caption.textContent = runs.map((r, i) => `${names[i]}: ${runVerdict(r.run.metrics)}, energy ${fmtNumber(r.run.metrics.energy_j)} J`).join(" · ");
    this.plots.append(caption);
    this.root.dataset.overlay = String(runs.length);
  }
}
