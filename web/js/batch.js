// Monte Carlo batch panel: the spec (runs, seed, one distribution per plant scale factor), a
// progress bar while the server runs it, then box plots (from the summary) and histograms (from
// the members' metrics) of the main metrics.

import { api, ApiError } from "./api.js";
import { splitPath } from "./form.js";
import { boxPlots, COLORS, fmtNumber, histogram } from "./plots.js";

const FACTORS = [
  ["mass_scale", "mass", { vary: true, distribution: "normal", mean: 1.0, std: 0.1, low: 0.5, high: 1.5 }],
  ["inertia_scale", "inertia", { vary: false, distribution: "normal", mean: 1.0, std: 0.1, low: 0.5, high: 1.5 }],
  ["thrust_coefficient_scale", "thrust coefficient b", { vary: false, distribution: "uniform", mean: 1.0, std: 0.05, low: 0.9, high: 1.1 }],
  ["drag_coefficient_scale", "drag coefficient d", { vary: false, distribution: "uniform", mean: 1.0, std: 0.05, low: 0.9, high: 1.1 }],
];

/** The metrics the panel plots: [key in the flattened metrics, label, unit, transform?]. */
export function batchMetrics(lengthScale) {
  const list = [
    ["rms_error_norm", "RMS tracking error |e| (lab)", "m"],
    ["max_error_norm", "max tracking error, worst axis (lab)", "m"],
    ["energy_j", "energy (shaft)", "J"],
    ["max_rotor_speed_rad_s", "peak rotor speed", "rad/s"],
    ["saturation_fraction", "time at saturation", "share"],
    ["max_attitude_error_deg", "max attitude error", "deg"],
  ];
  if (lengthScale) list.splice(1, 0, ["orbit_rms_error", "RMS error mapped to orbit (|e| / λ_L)", "m"]);
  return list;
}

function derive(metrics, lengthScale) {
  const out = { ...metrics };
  const r = metrics.rms_error_m;
  if (r) out.rms_error_norm = Math.hypot(r.x, r.y, r.z);
  const mx = metrics.max_error_m;
  if (mx) out.max_error_norm = Math.max(mx.x, mx.y, mx.z);
  if (lengthScale && out.rms_error_norm != null) out.orbit_rms_error = out.rms_error_norm / lengthScale;
  return out;
}

function quantiles(values) {
  const v = values.filter(Number.isFinite).sort((a, b) => a - b);
  if (!v.length) return null;
  const q = (p) => {
    const x = (v.length - 1) * p;
    const i = Math.floor(x);
    return v[i] + (v[Math.min(i + 1, v.length - 1)] - v[i]) * (x - i);
  };
  return { p5: q(0.05), p25: q(0.25), p50: q(0.5), p75: q(0.75), p95: q(0.95), mean: v.reduce((a, b) => a + b, 0) / v.length };
}

export class BatchPanel {
  /**
   * @param root  the batch tab
   * @param ctx   {openapi, scenario: () => scenario doc | null, lengthScale: () => λ_L | null}
   */
  constructor(root, ctx) {
    this.root = root;
    this.ctx = ctx;
    this.fieldsBox = root.querySelector("#batch-fields");
    this.table = root.querySelector("#batch-distributions tbody");
    this.errors = root.querySelector("#batch-errors");
    this.button = root.querySelector("#batch-button");
    this.cancelButton = root.querySelector("#batch-cancel");
    this.progress = root.querySelector("#batch-progress");
    this.state = root.querySelector("#batch-state");
    this.boxes = root.querySelector("#batch-box");
    this.hists = root.querySelector("#batch-histograms");
    this.inputs = {};
    this.build();
    this.button.addEventListener("click", () => this.start());
    this.cancelButton.addEventListener("click", () => this.cancel());
  }

  build() {
    const mk = (name, label, unit, value) => {
      const input = document.createElement("input");
      input.type = "text";
      input.className = "num";
      input.value = value;
      input.id = `batch-${name}`;
      input.name = `monte_carlo.${name}`;
      const row = document.createElement("div");
      row.className = "field";
      row.dataset.path = `monte_carlo.${name}`;
      const l = document.createElement("label");
      l.htmlFor = input.id;
      l.textContent = label;
      const u = document.createElement("span");
      u.className = "unit";
      u.textContent = unit;
      const e = document.createElement("div");
      e.className = "field-error";
      row.append(l, input, u, e);
      this.fieldsBox.append(row);
      this.inputs[`monte_carlo.${name}`] = { input, row, err: e };
    };
    mk("runs", "Runs", "runs", "200");
    mk("seed", "Seed", "–", "1");
    for (const [name, label, d] of FACTORS) {
      const tr = document.createElement("tr");
      tr.dataset.path = `monte_carlo.${name}`;
      const cells = [];
      const th = document.createElement("th");
      th.textContent = `${label} (× nominal)`;
      cells.push(th);
      const vary = document.createElement("input");
      vary.type = "checkbox";
      vary.checked = d.vary;
      vary.name = `monte_carlo.${name}.vary`;
      vary.setAttribute("aria-label", `vary ${label}`);
      cells.push(vary);
      const dist = document.createElement("select");
      dist.name = `monte_carlo.${name}.distribution`;
      for (const o of ["normal", "uniform"]) dist.append(new Option(o, o, false, o === d.distribution));
      cells.push(dist);
      const nums = {};
      for (const k of ["mean", "std", "low", "high"]) {
        const i = document.createElement("input");
        i.type = "text";
        i.className = "num";
        i.value = String(d[k]);
        i.name = `monte_carlo.${name}.${k}`;
        i.setAttribute("aria-label", `${label} ${k}`);
        nums[k] = i;
        cells.push(i);
      }
      for (const c of cells) {
        const td = document.createElement(c.tagName === "TH" ? "th" : "td");
        if (c.tagName === "TH") tr.append(c);
        else {
          td.append(c);
          tr.append(td);
        }
      }
      const errRow = document.createElement("tr");
      const errCell = document.createElement("td");
      errCell.colSpan = 7;
      errCell.className = "field-error";
      errRow.append(errCell);
      this.table.append(tr, errRow);
      this.inputs[`monte_carlo.${name}`] = { vary, dist, nums, row: tr, err: errCell };
    }
  }

  /** ``{monte_carlo}`` from the inputs (numbers parsed; text left as is for the server to name). */
  spec() {
    const num = (text) => {
      const t = String(text).trim();
      return t !== "" && Number.isFinite(Number(t)) ? Number(t) : t;
    };
    const mc = { runs: num(this.inputs["monte_carlo.runs"].input.value), seed: num(this.inputs["monte_carlo.seed"].input.value) };
    for (const [name] of FACTORS) {
      const f = this.inputs[`monte_carlo.${name}`];
      mc[name] = f.vary.checked
        ? { distribution: f.dist.value, mean: num(f.nums.mean.value), std: num(f.nums.std.value), low: num(f.nums.low.value), high: num(f.nums.high.value) }
        : null;
    }
    return { monte_carlo: mc };
  }

  clearErrors() {
    this.errors.replaceChildren();
    for (const f of Object.values(this.inputs)) {
      f.err.textContent = "";
      f.row.classList.remove("invalid");
    }
  }

  showError(field, message) {
    const parts = splitPath(field);
    for (let n = parts.length; n > 0; n--) {
      const f = this.inputs[parts.slice(0, n).join(".")];
      if (f) {
        const rest = parts.slice(n).join(".");
        f.err.textContent = rest ? `${rest}: ${message}` : message;
        f.row.classList.add("invalid");
        return true;
      }
    }
    return false;
  }

  async start() {
    this.clearErrors();
    const scenario = await this.ctx.scenario();
    if (!scenario) {
      this.state.textContent = "fix the form first (fields marked in red)";
      return;
    }
    const spec = { ...this.spec(), scenario };
    this.button.disabled = true;
    this.boxes.replaceChildren();
    this.hists.replaceChildren();
    this.progress.value = 0;
    this.state.textContent = "queueing…";
    this.root.dataset.state = "busy";
    try {
      const batch = await api.post("/api/batches", spec);
      this.batchId = batch.id;
      this.root.dataset.batchId = batch.id;
      this.cancelButton.classList.remove("hidden");
      await this.poll();
    } catch (err) {
      this.root.dataset.state = "error";
      if (err instanceof ApiError && err.errors.length) {
        for (const e of err.errors) {
          if (e.field.startsWith("scenario")) this.ctx.showScenarioError(e.field.replace(/^scenario\.?/, ""), e.message);
          else if (!this.showError(e.field, e.message)) this.errors.append(Object.assign(document.createElement("div"), { textContent: `${e.field}: ${e.message}` }));
        }
        this.state.textContent = `the server refused the batch (${err.status})`;
      } else {
        this.state.textContent = `batch failed: ${err.message}`;
      }
    } finally {
      this.button.disabled = false;
      this.cancelButton.classList.add("hidden");
    }
  }

  async cancel() {
    if (this.batchId) await api.del(`/api/batches/${this.batchId}`).catch(() => null);
  }

  async poll() {
    for (;;) {
      const b = await api.get(`/api/batches/${this.batchId}`);
      this.progress.max = b.total || 1;
      this.progress.value = b.done;
      this.state.textContent = `${b.status}: ${b.done} / ${b.total} runs (${b.executor} executor)`;
      if (["done", "failed", "cancelled"].includes(b.status)) {
        if (b.status === "failed") this.state.textContent += ` — ${b.error || "failed"}`;
        await this.showDistributions(b);
        this.root.dataset.state = b.status;
        return;
      }
      await new Promise((r) => setTimeout(r, 400));
    }
  }

  async showDistributions(batch) {
    const members = [];
    for (let offset = 0; ; offset += 1000) {
      const page = await api.get(`/api/batches/${batch.id}/runs?offset=${offset}&limit=1000`);
      members.push(...page.items);
      if (members.length >= page.total || !page.items.length) break;
    }
    const lengthScale = this.ctx.lengthScale();
    const rows = members.map((m) => derive(m.metrics, lengthScale));
    const list = batchMetrics(lengthScale);
    const summary = batch.summary || {};
    const entries = [];
    for (const [key, label, unit] of list) {
      const s = summary[key];
      const q = s && Number.isFinite(s.p50) ? s : quantiles(rows.map((r) => r[key]));
      if (q) entries.push({ label: `${label} (${unit})`, ...q });
    }
    const diverged = summary.diverged ? summary.diverged.fraction_true : rows.filter((r) => r.diverged).length / Math.max(1, rows.length);
    const head = document.createElement("p");
    head.id = "batch-summary";
    head.textContent = `${members.length} runs · ${fmtNumber(100 * diverged)} % diverged`;
    this.boxes.replaceChildren(head);
    const boxHost = document.createElement("div");
    this.boxes.append(boxHost);
    boxPlots(boxHost, { title: "Distribution of the main metrics (box 25–75 %, whiskers 5–95 %, red median, dot mean)", entries });
    this.hists.replaceChildren();
    list.forEach(([key, label, unit], i) => {
      const d = document.createElement("div");
      d.className = "plot-box";
      d.dataset.metric = key;
      this.hists.append(d);
      histogram(d, { title: label, unit, values: rows.map((r) => r[key]), color: COLORS[i % COLORS.length] });
    });
  }
}
