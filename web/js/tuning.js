// Tuning panel: POST /api/tuning searches one controller's settings (the search space the registry
// declares, /api/presets "controllers" rows' search_space) over a seeded Monte Carlo of the plant;
// while it runs a progress bar, then the Pareto front (error vs excess energy, coloured by the worst
// member's error, the untuned design starred), a table of the front, and per point: use it as the
// form's controller, fly it, compare it with the untuned design, or download its settings for
// `quadsat export-firmware`.

import { api, ApiError } from "./api.js";
import { fmtNumber } from "./plots.js";
import { saveBlob } from "./results.js";

const OBJECTIVES = ["rms_error", "max_error", "excess_energy", "energy", "peak_rotor_speed", "saturation_time", "rms_attitude_error"];
const SVG = "http://www.w3.org/2000/svg";
const POLL_MS = 700;

function node(tag, attrs = {}, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text != null) e.textContent = text;
  return e;
}

function svg(tag, attrs = {}) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, String(v));
  return e;
}

/** Viridis-like colour of t in [0, 1] (dark blue → yellow). */
function colour(t) {
  const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  const x = Math.min(1, Math.max(0, Number.isFinite(t) ? t : 0)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(x));
  const f = x - i;
  const c = stops[i].map((v, k) => Math.round(v + (stops[i + 1][k] - v) * f));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

/**
 * The front as an SVG scatter: trials grey, front points coloured by robustness and numbered,
 * the untuned design a red star. Exported for the tests.
 */
export function paretoPlot(container, result) {
  const [xName, yName] = result.objectives.map((o) => o.name);
  const units = Object.fromEntries(result.reported.map((o) => [o.name, o.unit]));
  const yKey = yName || xName;
  const pts = (list) => list.filter((p) => p.objectives[xName] != null && p.objectives[yKey] != null);
  const trials = pts(result.trials.filter((t) => t.feasible));
  const front = pts(result.pareto);
  const all = trials.concat(front, pts([result.default]));
  const xs = all.map((p) => (yName ? p.objectives[xName] : p.trial ?? -1));
  const ys = all.map((p) => p.objectives[yKey]);
  const span = (v) => {
    let lo = Math.min(...v), hi = Math.max(...v);
    if (!(hi > lo)) { lo -= 1; hi += 1; }
    const pad = (hi - lo) * 0.06;
    return [lo - pad, hi + pad];
  };
  const [x0, x1] = span(xs.length ? xs : [0, 1]);
  const [y0, y1] = span(ys.length ? ys : [0, 1]);
  // Enough digits that neighbouring ticks differ even on a narrow front; the left margin fits the
  // longest y tick (12 px digits ≈ 7 px wide) beside the rotated axis title, so neither is clipped.
  const tick = (v, lo, hi) => v.toPrecision(Math.min(12, Math.max(3, 2 + Math.ceil(Math.log10(Math.max(Math.abs(lo), Math.abs(hi)) / (hi - lo))))));
  const yTicks = [0, 1, 2, 3, 4].map((k) => tick(y0 + ((y1 - y0) * k) / 4, y0, y1));
  const W = 600, H = 360, R = 20, T = 20, B = 46;
  const L = Math.max(70, 30 + 7.2 * Math.max(...yTicks.map((t) => t.length)));
  const px = (v) => L + ((v - x0) / (x1 - x0)) * (W - L - R);
  const py = (v) => H - B - ((v - y0) / (y1 - y0)) * (H - T - B);
  const s = svg("svg", { viewBox: `0 0 ${W} ${H}`, width: W, height: H, class: "pareto-plot", role: "img",
                         "aria-label": `Pareto front: ${yKey} against ${xName}, ${front.length} points on the front, the untuned design starred` });
  s.append(svg("rect", { x: L, y: T, width: W - L - R, height: H - T - B, fill: "none", stroke: "#999" }));
  for (let k = 0; k <= 4; k++) {
    const vx = x0 + ((x1 - x0) * k) / 4, vy = y0 + ((y1 - y0) * k) / 4;
    const tx = svg("text", { x: px(vx), y: H - B + 16, "text-anchor": "middle", "font-size": 12 });
    tx.textContent = tick(vx, x0, x1);
    const ty = svg("text", { x: L - 6, y: py(vy) + 4, "text-anchor": "end", "font-size": 12 });
    ty.textContent = tick(vy, y0, y1);
    s.append(tx, ty);
  }
  const xl = svg("text", { x: (L + W - R) / 2, y: H - 8, "text-anchor": "middle", "font-size": 12 });
  xl.textContent = yName ? `${xName} (${units[xName]}, ${result.statistic})` : "trial";
  const yl = svg("text", { x: 14, y: (T + H - B) / 2, "text-anchor": "middle", "font-size": 12,
                           transform: `rotate(-90 14 ${(T + H - B) / 2})` });
  yl.textContent = `${yKey} (${units[yKey]}, ${result.statistic})`;
  s.append(xl, yl);
  const at = (p) => [px(yName ? p.objectives[xName] : p.trial ?? -1), py(p.objectives[yKey])];
  for (const t of trials) {
    const [cx, cy] = at(t);
    s.append(svg("circle", { cx, cy, r: 2.5, fill: "#bbb", class: "trial" }));
  }
  const worst = front.map((p) => p.spread[xName].max);
  const [w0, w1] = [Math.min(...worst), Math.max(...worst)];
  front.forEach((p, k) => {
    const [cx, cy] = at(p);
    const c = svg("circle", { cx, cy, r: 5, fill: colour(w1 > w0 ? (worst[k] - w0) / (w1 - w0) : 0), stroke: "#000",
                              "stroke-width": 0.6, class: "front-point", "data-point": k });
    const title = svg("title");
    title.textContent = `#${k} trial ${p.trial}: ${xName} ${fmtNumber(p.objectives[xName])}, ${yKey} ${fmtNumber(p.objectives[yKey])}, worst ${xName} ${fmtNumber(worst[k])}`;
    c.append(title);
    const label = svg("text", { x: cx + 6, y: cy - 5, "font-size": 12 });
    label.textContent = String(k);
    s.append(c, label);
  });
  if (result.default.objectives[xName] != null) {
    const [cx, cy] = yName ? at(result.default) : [px(-1), py(result.default.objectives[xName])];
    const star = svg("text", { x: cx, y: cy + 6, "text-anchor": "middle", "font-size": 20, fill: "#d62728", class: "default-point" });
    star.textContent = "★";
    s.append(star);
  }
  const legend = node("p", { class: "muted" },
    `★ untuned design · grey: feasible trials · front coloured by the worst Monte Carlo member's ${xName} ` +
    `(dark ${fmtNumber(w0)} → yellow ${fmtNumber(w1)} ${units[xName]})`);
  container.replaceChildren(s, legend);
  return s;
}

const INTEGRAL_AXES = { xy: ["x", "y"], x: ["x"], y: ["y"], z: ["z"], yaw: ["yaw"] };

/**
 * Whether a declared tunable parameter applies to `settings` (sim_core.tuning.space
 * TunableParameter.applies_to, from what GET /api/presets publishes): every `requires` value
 * matches, and an integral maximum's axes are integrated (integral_axes).
 */
export function appliesTo(parameter, settings) {
  for (const [field, value] of Object.entries(parameter.requires || {})) if (settings[field] !== value) return false;
  const m = /^integral_max\.(\w+)$/.exec(parameter.name);
  if (m) {
    const axes = INTEGRAL_AXES[m[1]] || [m[1]];
    const integrated = Array.isArray(settings.integral_axes) ? settings.integral_axes : [];
    return axes.every((a) => integrated.includes(a));
  }
  return true;
}

export class TuningPanel {
  /**
   * @param root  the tuning tab
   * @param ctx   {presets: GET /api/presets, scenario: () => Promise<scenario | null>,
   *               loadScenario(doc), openRun(id)}
   */
  constructor(root, ctx) {
    this.root = root;
    this.ctx = ctx;
    this.fields = root.querySelector("#tuning-fields");
    this.params = root.querySelector("#tuning-parameters");
    this.errors = root.querySelector("#tuning-errors");
    this.button = root.querySelector("#tuning-button");
    this.cancelButton = root.querySelector("#tuning-cancel");
    this.progress = root.querySelector("#tuning-progress");
    this.state = root.querySelector("#tuning-state");
    this.plot = root.querySelector("#tuning-plot");
    this.table = root.querySelector("#tuning-table");
    this.actions = root.querySelector("#tuning-actions");
    this.inputs = {};
    this.jobId = null;
    this.result = null;
    this.build();
    this.button.addEventListener("click", () => this.start());
    this.cancelButton.addEventListener("click", () => this.cancel());
  }

  tunable() {
    // The registry rows of GET /api/presets carry each controller's search space.
    return ((this.ctx.presets && this.ctx.presets.controllers) || []).filter((c) => c.search_space && c.search_space.length);
  }

  build() {
    const row = (name, label, input) => {
      input.id = `tuning-${name}`;
      input.name = name;
      const r = node("div", { class: "field", "data-path": name });
      const l = node("label", { for: input.id }, label);
      const e = node("div", { class: "field-error" });
      r.append(l, input, e);
      this.fields.append(r);
      this.inputs[name] = { input, row: r, err: e };
    };
    const select = (options, value) => {
      const s = node("select");
      for (const [v, text] of options) s.append(node("option", { value: v }, text));
      s.value = value;
      return s;
    };
    const text = (value) => {
      const i = node("input", { type: "text", class: "num" });
      i.value = value;
      return i;
    };
    const tunable = this.tunable();
    // The form's controller when it can be tuned (integral LQR by default), else the first that can.
    const formType = this.ctx.controllerFromForm ? (this.ctx.controllerFromForm() || {}).type : null;
    const first = tunable.some((c) => c.type === formType) ? formType : tunable.length ? tunable[0].type : "";
    row("controller", "Controller", select(tunable.map((c) => [c.type, c.label]), first));
    row("objective_x", "Objective 1", select(OBJECTIVES.map((o) => [o, o]), "rms_error"));
    row("objective_y", "Objective 2", select(OBJECTIVES.map((o) => [o, o]), "excess_energy"));
    row("statistic", "Over the plants", select([["mean", "mean"], ["p90", "90th percentile"], ["max", "worst"]], "mean"));
    row("trials", "Trials", text("48"));
    row("population", "Per generation", text("16"));
    row("runs", "Monte Carlo plants", text("8"));
    row("seed", "Seed", text("0"));
    this.inputs.controller.input.addEventListener("change", () => this.buildParameters());
    this.buildParameters();
  }

  /** The settings the untuned design flies: the form's controller when it is this type, else the defaults. */
  untunedSettings(entry) {
    const fromForm = this.ctx.controllerFromForm ? this.ctx.controllerFromForm() : null;
    if (fromForm && fromForm.type === entry.type) return fromForm;
    return entry.default_settings || entry.defaults || { type: entry.type };
  }

  /** One checkbox per parameter the chosen controller's settings make tunable (checked: searched, else fixed). */
  buildParameters() {
    const entry = this.tunable().find((c) => c.type === this.inputs.controller.input.value);
    this.params.replaceChildren();
    const settings = entry ? this.untunedSettings(entry) : {};
    for (const p of entry ? entry.search_space.filter((x) => appliesTo(x, settings)) : []) {
      const id = `tuning-param-${p.name.replace(/\W/g, "_")}`;
      const box = node("input", { type: "checkbox", id, "data-parameter": p.name });
      box.checked = true;
      const label = node("label", { for: id, title: p.description }, `${p.name} (${p.unit})`);
      const wrap = node("span", { class: "tuning-parameter" });
      wrap.append(box, label);
      this.params.append(wrap, " ");
    }
  }

  spec(scenario) {
    const v = (name) => this.inputs[name].input.value.trim();
    const objectives = [v("objective_x")];
    if (v("objective_y") !== v("objective_x")) objectives.push(v("objective_y"));
    const search = [...this.params.querySelectorAll("input[data-parameter]")].filter((b) => b.checked).map((b) => b.dataset.parameter);
    const mass = (scenario.plant && scenario.plant.mass_scale) || 1.0;
    return {
      scenario, controller: v("controller"), objectives, statistic: v("statistic"), trials: Number(v("trials")),
      population: Number(v("population")), seed: Number(v("seed")), search,
      monte_carlo: { runs: Number(v("runs")), seed: Number(v("seed")),
                     // as the server's default: ± 5 % within [0.5, 1.5] of the mass, the upper end at most the largest plant scale (10)
                     mass_scale: { distribution: "normal", mean: mass, std: 0.05 * mass, low: 0.5 * mass, high: Math.min(1.5 * mass, 10) } },
    };
  }

  showErrors(errors) {
    for (const { err } of Object.values(this.inputs)) err.textContent = "";
    const rest = [];
    for (const e of errors) {
      const key = { "monte_carlo.runs": "runs", "objectives[0]": "objective_x", "objectives[1]": "objective_y" }[e.field] || e.field;
      if (this.inputs[key]) this.inputs[key].err.textContent = e.message;
      else rest.push(`${e.field}: ${e.message}`);
    }
    this.errors.textContent = rest.join("\n");
  }

  async start() {
    this.showErrors([]);
    const scenario = await this.ctx.scenario();
    if (!scenario) return;
    try {
      const job = await api.post("/api/tuning", this.spec(scenario));
      this.jobId = job.id;
      this.cancelButton.classList.remove("hidden");
      this.button.disabled = true;
      this.poll();
    } catch (e) {
      if (e instanceof ApiError) this.showErrors(e.errors.length ? e.errors : [{ field: "tuning", message: e.message }]);
      else throw e;
    }
  }

  async poll() {
    if (!this.jobId) return;
    const job = await api.get(`/api/tuning/${this.jobId}`);
    this.progress.value = job.progress;
    this.state.textContent = `${job.status}: ${job.done}/${job.total} trials${job.error ? ` — ${job.error}` : ""}`;
    if (job.status === "queued" || job.status === "running") {
      setTimeout(() => this.poll(), POLL_MS);
      return;
    }
    this.button.disabled = false;
    this.cancelButton.classList.add("hidden");
    if (job.status === "done") this.show(job.result);
  }

  async cancel() {
    if (this.jobId) await api.del(`/api/tuning/${this.jobId}`);
  }

  /** The front: plot, table and the point actions. */
  show(result) {
    this.result = result;
    paretoPlot(this.plot, result);
    const names = result.objectives.map((o) => o.name);
    const units = Object.fromEntries(result.reported.map((o) => [o.name, o.unit]));
    const cols = names.concat(names.includes("energy") ? [] : ["energy"]);
    const thead = node("thead");
    const head = node("tr");
    for (const h of ["#", "trial", ...cols.map((c) => `${c} (${units[c]})`), `worst ${names[0]}`, "beats default", ""]) head.append(node("th", {}, h));
    thead.append(head);
    const tbody = node("tbody");
    const line = (label, trial, p, extra) => {
      const tr = node("tr");
      tr.append(node("td", {}, label), node("td", {}, trial));
      for (const c of cols) tr.append(node("td", { class: "num" }, fmtNumber(p.objectives[c])));
      tr.append(node("td", { class: "num" }, fmtNumber(p.spread[names[0]].max)), node("td", {}, extra));
      return tr;
    };
    tbody.append(line("untuned", "—", result.default, ""));
    result.pareto.forEach((p, k) => {
      const tr = line(String(k), String(p.trial), p, p.dominates_default ? "yes" : "");
      const td = node("td");
      for (const [label, action] of [["Use", "use"], ["Fly", "fly"], ["Compare", "compare"], ["Settings JSON", "export"]]) {
        const b = node("button", { type: "button", "data-action": action, "data-point": k }, label);
        b.addEventListener("click", () => this.act(action, k));
        td.append(b, " ");
      }
      tr.append(td);
      tbody.append(tr);
    });
    this.table.replaceChildren(thead, tbody);
  }

  scenarioWith(point) {
    return { ...this.result.scenario, controller: point.settings };
  }

  async act(action, k) {
    const point = this.result.pareto[k];
    const scenario = this.scenarioWith(point);
    this.actions.textContent = "";
    try {
      if (action === "use") {
        this.ctx.loadScenario(scenario);
        this.actions.textContent = `Point ${k} is now the form's controller.`;
      } else if (action === "fly") {
        const run = await api.post("/api/runs", { ...scenario, name: `${this.result.scenario.name || "tuning"} · tuned ${point.settings.type} #${k} (trial ${point.trial})` });
        this.ctx.openRun(run.id);
      } else if (action === "compare") {
        const untuned = { ...this.result.default.settings, label: "untuned" };
        const tuned = { ...point.settings, label: `tuned #${k}` };
        const cmp = await api.post("/api/compare", { scenario, controllers: [untuned, tuned], max_points: 2 });
        const rows = cmp.rows.map((r) => `${r.label}: RMS error ${fmtNumber(Math.hypot(r.rms_error_m.x, r.rms_error_m.y, r.rms_error_m.z))} m, energy ${fmtNumber(r.energy_j)} J, peak rotor ${fmtNumber(r.peak_rotor_speed_rad_s)} rad/s`);
        this.actions.textContent = rows.join(" · ");
      } else if (action === "export") {
        saveBlob(`tuned_${this.result.controller}_${k}.json`, new Blob([JSON.stringify(point.settings, null, 2)], { type: "application/json" }));
        this.actions.textContent = `Firmware: quadsat export-firmware --controller ${this.result.controller} --settings tuned_${this.result.controller}_${k}.json --out firmware/`;
      }
    } catch (e) {
      this.actions.textContent = e instanceof ApiError ? `${e.message}: ${e.errors.map((x) => `${x.field}: ${x.message}`).join("; ")}` : String(e);
    }
  }
}
