// Run history: the stored runs (GET /api/runs) with their maneuver, controller, verdict and date;
// open one in the results tab, tick two or more to overlay their tracks and errors, delete.

import { api } from "./api.js";
import { COLORS, fmtNumber, linePlot, plotBox, xyPlot } from "./plots.js";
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
  if (metrics.diverged) return "diverged";
  const em = metrics.emulation;
  return em && em.verdict ? em.verdict : "completed";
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
    this.details = new Map(); // id -> RunOut (scenario; a stored run never changes)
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
      const details = await Promise.all(page.items.map((r) => this.detail(r.id).catch(() => null)));
      this.body.replaceChildren(...page.items.map((r, i) => this.row(r, details[i])));
      this.state.textContent = page.total
        ? `${page.total} stored run${page.total === 1 ? "" : "s"}${page.total > page.items.length ? `, newest ${page.items.length} shown` : ""}`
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

  async remove(ids) {
    if (!ids.length) {
      this.state.textContent = "tick the runs to delete first";
      return;
    }
    for (const id of ids) {
      await api.del(`/api/runs/${id}`).catch(() => null);
      this.details.delete(id);
    }
    await this.refresh();
    this.state.textContent = `deleted ${ids.length} run${ids.length === 1 ? "" : "s"}; ${this.state.textContent}`;
  }

  /** Position, tracking error and (for emulations) the mapped-back orbit track of the picked runs, overlaid. */
  async overlay(ids) {
    if (ids.length < 2) {
      this.state.textContent = "tick two or more runs to overlay them";
      return;
    }
    this.root.dataset.overlay = "busy";
    const runs = await Promise.all(ids.map(async (id) => ({ run: await this.detail(id), series: (await api.get(`/api/runs/${id}/series`)).series })));
    this.plots.replaceChildren();
    const box = (id) => plotBox(this.plots, id);
    const color = (i) => COLORS[i % COLORS.length];
    // Runs of different lengths: each is drawn on the longest run's time grid, absent where it ended.
    const longest = runs.reduce((a, r) => (r.series.t.length > a.series.t.length ? r : a), runs[0]);
    const t = longest.series.t;
    const onGrid = (s, values) => {
      const out = new Array(t.length).fill(null);
      let j = 0;
      for (let i = 0; i < t.length; i++) {
        while (j < s.t.length - 1 && s.t[j] < t[i] - 1e-12) j++;
        if (Math.abs(s.t[j] - t[i]) <= 1e-9 * Math.max(1, t[i])) out[i] = values[j];
      }
      return out;
    };
    for (const a of ["x", "y", "z"]) {
      linePlot(box(`history-position-${a}`), {
        title: `Position ${a}`, unit: "m", x: t, sync: "history", height: 170,
        series: runs.map((r, i) => ({ label: r.run.name, values: onGrid(r.series, r.series[a]), color: color(i) })),
      });
    }
    linePlot(box("history-error"), {
      title: "Tracking error |p − p_ref|", unit: "m", x: t, sync: "history",
      series: runs.map((r, i) => {
        const s = r.series;
        return { label: r.run.name, color: color(i), values: onGrid(s, s.t.map((_, k) => Math.hypot(s.x[k] - s.x_ref[k], s.y[k] - s.y_ref[k], s.z[k] - s.z_ref[k]))) };
      }),
    });
    const orbit = runs.filter((r) => r.series.lvlh_x_m);
    if (orbit.length) {
      xyPlot(box("history-orbit"), {
        title: "Orbit tracks in LVLH (mapped back)", xLabel: "along-track y", yLabel: "radial x", unit: "m", height: 300,
        tracks: orbit.map((r, i) => ({ label: r.run.name, x: r.series.lvlh_y_m, y: r.series.lvlh_x_m, color: color(runs.indexOf(r)), marker: true, dash: i > 0 })),
      });
    }
    const caption = document.createElement("p");
    caption.className = "muted small";
    caption.textContent = runs.map((r) => `${r.run.name}: ${runVerdict(r.run.metrics)}, energy ${fmtNumber(r.run.metrics.energy_j)} J`).join(" · ");
    this.plots.append(caption);
    this.root.dataset.overlay = String(runs.length);
  }
}
