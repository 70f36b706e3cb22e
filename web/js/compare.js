// Compare controllers side by side on the form's scenario (POST /api/compare: one batch, same plant,
// reference and start): the comparison table (a column per controller) plus the emulation's
// orbit-side errors, and overlaid position / error / thrust plots.

import { api, ApiError } from "./api.js";
import { COLORS, fmtNumber, linePlot, plotBox } from "./plots.js";
import { flattenMetrics, formatValue, isEmpty, labelOf } from "./results.js";

// "Best" is marked only where lower is better and the lowest value beats the next one by more than
// this fraction: 0.1579 against 0.158 is a tie, not a winner.
export const CLEAR_MARGIN = 0.01;
const LOWER_IS_BETTER = /error|energy|saturation|rotor_speed|deviation|lag|overshoot|settling/;

/** Index of the clear winner (lowest by more than CLEAR_MARGIN) among `values`, or null. */
export function clearBest(values) {
  const finite = values.map((v, i) => [v, i]).filter(([v]) => typeof v === "number" && Number.isFinite(v)).sort((a, b) => a[0] - b[0]);
  if (finite.length < 2) return null;
  const [[first, index], [second]] = finite;
  const margin = CLEAR_MARGIN * Math.max(Math.abs(first), Math.abs(second));
  return second - first > margin && second - first > 1e-12 ? index : null;
}

const EMULATION_KEYS = ["emulation.rms_error_m", "emulation.max_error_m", "emulation.max_error_percent", "emulation.attitude.max_deviation_deg"];

function escapeRegExp(text) {
  return text.replace(/[.*+?^${}()|[\]\\]/g, "\\$&");
}

export class ComparePanel {
  /**
   * @param ctx {controllers, scenario: () => Promise<doc | null>, controllerFromForm: () => settings,
   *             completeController: (settings) => Promise<settings>, showScenarioError(field, message)}
   */
  constructor(root, ctx) {
    this.root = root;
    this.ctx = ctx;
    this.choices = root.querySelector("#compare-choices");
    this.button = root.querySelector("#compare-button");
    this.state = root.querySelector("#compare-state");
    this.table = root.querySelector("#compare-table");
    this.plots = root.querySelector("#compare-plots");
    for (const c of ctx.controllers) {
      if (!c.emulates) continue;
      const label = document.createElement("label");
      label.className = "check";
      const box = document.createElement("input");
      box.type = "checkbox";
      box.value = c.type;
      box.name = "compare-controller";
      box.checked = c.comparedByDefault; // the registry's compared_by_default, as GET /api/presets serves it
      label.append(box, document.createTextNode(` ${c.label}`));
      label.title = c.title;
      this.choices.append(label);
    }
    this.button.addEventListener("click", () => this.run());
  }

  /** The settings `type` flies with: the form's own when it is the form's controller, else the
   * defaults; either way completed by the server as the emulation flies them (tilt limit from the lab). */
  async settingsFor(type) {
    const fromForm = this.ctx.controllerFromForm();
    const entry = this.ctx.controllers.find((c) => c.type === type);
    const settings = fromForm && fromForm.type === type ? fromForm : { ...(entry ? entry.defaults : {}), type };
    return this.ctx.completeController(settings);
  }

  async run() {
    const scenario = await this.ctx.scenario();
    if (!scenario) {
      this.state.textContent = "fix the form first (fields marked in red)";
      return;
    }
    const types = [...this.choices.querySelectorAll("input:checked")].map((b) => b.value);
    if (!types.length) {
      this.state.textContent = "tick at least one controller";
      return;
    }
    this.button.disabled = true;
    this.root.dataset.state = "busy";
    this.state.textContent = `flying ${types.join(", ")}…`;
    try {
      const controllers = await Promise.all(types.map((t) => this.settingsFor(t)));
      this.lastRequest = { scenario, controllers };
      const result = await api.post("/api/compare", this.lastRequest);
      this.show(this.fromComparison(result, controllers));
      this.root.dataset.state = "ready";
    } catch (err) {
      this.root.dataset.state = "error";
      if (err instanceof ApiError && err.errors.length) {
        for (const e of err.errors) this.ctx.showScenarioError(e.field.replace(/^scenario\.?/, ""), e.message);
        this.state.textContent = `the server refused the comparison: ${err.errors.map((e) => `${e.field}: ${e.message}`).join("; ")}`;
      } else {
        this.state.textContent = `comparison failed: ${err.message}`;
      }
    } finally {
      this.button.disabled = false;
    }
  }

  /** Fly member `i` of the last comparison as a stored run (POST /api/runs), which the server plays in the live view. */
  async sendToLiveView(i, label) {
    const request = this.lastRequest;
    if (!request) return;
    // The form's name ends with the form's controller: the member flown is another one, say only that.
    const formController = this.ctx.controllers.find((c) => c.type === request.scenario.controller.type);
    const base = String(request.scenario.name || "").replace(new RegExp(` · (${request.scenario.controller.type}|${escapeRegExp(formController ? formController.label : "")})$`), "");
    const scenario = { ...request.scenario, controller: request.controllers[i], name: `${base} · ${label}`.slice(0, 200) };
    this.state.textContent = `flying ${label} for the live view…`;
    try {
      const run = await api.post("/api/runs", scenario);
      this.root.dataset.liveRun = run.id;
      this.state.textContent = `${label} stored as run "${run.name}" and playing in the live 3D view`;
    } catch (err) {
      this.state.textContent = `could not send ${label} to the live view: ${err.message}`;
    }
  }

  /** Entries [{label, metrics, table, series}] from POST /api/compare's ComparisonResult. */
  fromComparison(result, controllers) {
    const rows = result.rows || [];
    return (result.runs || []).map((r, i) => {
      const table = rows.find((x) => x.label === r.label);
      return {
        label: r.label || controllers[i]?.type || `#${i + 1}`,
        metrics: r.metrics,
        table: table ? Object.fromEntries(Object.entries(table).filter(([k]) => k !== "label" && k !== "type")) : null,
        series: r.series || null,
      };
    });
  }

  show(entries) {
    this.state.textContent = `${entries.length} controllers on the same plant and reference`;
    const thead = this.table.querySelector("thead");
    const tbody = this.table.querySelector("tbody");
    const head = document.createElement("tr");
    head.append(Object.assign(document.createElement("th"), { textContent: "metric" }));
    entries.forEach((e, i) => {
      const th = Object.assign(document.createElement("th"), { className: "num" });
      th.append(Object.assign(document.createElement("span"), { className: "col-label", textContent: e.label }));
      const live = Object.assign(document.createElement("button"), {
        type: "button", textContent: "3D", className: "small-button compare-live", title: `fly ${e.label} again as a stored run: it plays in the live 3D view`,
      });
      live.dataset.member = String(i);
      live.addEventListener("click", () => this.sendToLiveView(i, e.label));
      th.append(" ", live);
      head.append(th);
    });
    thead.replaceChildren(head);
    // The comparison's own table (when the server gives one), plus the emulation's orbit-side errors.
    const values = entries.map((e) => {
      const all = new Map(flattenMetrics(e.metrics));
      const shown = e.table ? new Map(flattenMetrics(e.table)) : all;
      for (const k of EMULATION_KEYS) if (all.has(k)) shown.set(k, all.get(k));
      return shown;
    });
    const keys = [];
    for (const m of values) for (const [k, v] of m) if (!keys.includes(k) && !isEmpty(v)) keys.push(k);
    keys.sort((a, b) => (EMULATION_KEYS.includes(b) ? 1 : 0) - (EMULATION_KEYS.includes(a) ? 1 : 0));
    tbody.replaceChildren(...keys.map((k) => {
      const tr = document.createElement("tr");
      tr.dataset.metric = k;
      const th = document.createElement("th");
      const { label, unit } = labelOf(k);
      th.textContent = unit ? `${label} (${unit})` : label;
      th.title = k;
      tr.append(th);
      const nums = values.map((m) => m.get(k)).map((v) => (typeof v === "number" ? v : null));
      const best = LOWER_IS_BETTER.test(k) ? clearBest(nums) : null;
      values.forEach((m, i) => {
        const td = document.createElement("td");
        const v = m.get(k);
        td.className = v && typeof v === "object" ? "num wrap" : "num";
        td.textContent = formatValue(v);
        if (best === i) {
          td.classList.add("best");
          td.title = `lowest, by more than ${100 * CLEAR_MARGIN} % over the next controller`;
        }
        tr.append(td);
      });
      return tr;
    }));
    this.table.classList.remove("hidden");
    const note = this.root.querySelector("#compare-note");
    note.textContent = `Green: the lowest value of a row where lower is better (errors, energy, saturation, deviations), marked only when it beats the next controller by more than ${100 * CLEAR_MARGIN} %; a row without a clear winner has none.`;
    note.classList.remove("hidden");

    this.plots.replaceChildren();
    const withSeries = entries.filter((e) => e.series);
    if (!withSeries.length) return;
    const t = withSeries[0].series.t;
    const box = (id) => plotBox(this.plots, id);
    for (const a of ["x", "y", "z"]) {
      linePlot(box(`compare-position-${a}`), {
        title: `Position ${a}`, unit: "m", x: t, sync: "compare", height: 170,
        series: [
          { label: "reference", values: withSeries[0].series[`${a}_ref`], color: "#222", dash: [6, 4], width: 1.2 },
          ...withSeries.map((e, i) => ({ label: e.label, values: e.series[a], color: COLORS[i % COLORS.length] })),
        ],
      });
    }
    linePlot(box("compare-error"), {
      title: "Tracking error |p − p_ref|", unit: "m", x: t, sync: "compare",
      series: withSeries.map((e, i) => ({
        label: e.label, color: COLORS[i % COLORS.length],
        values: e.series.t.map((_, k) => Math.hypot(e.series.x[k] - e.series.x_ref[k], e.series.y[k] - e.series.y_ref[k], e.series.z[k] - e.series.z_ref[k])),
      })),
    });
    linePlot(box("compare-thrust"), {
      title: "Total thrust U1", unit: "N", x: t, sync: "compare", height: 170,
      series: withSeries.map((e, i) => ({ label: e.label, values: e.series.u1, color: COLORS[i % COLORS.length] })),
    });
    const caption = document.createElement("p");
    caption.className = "muted small";
    caption.textContent = `Energy: ${withSeries.map((e) => `${e.label} ${fmtNumber(e.metrics.energy_j)} J`).join(" · ")}`;
    this.plots.append(caption);
  }
}
