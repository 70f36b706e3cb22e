// Monte Carlo batch panel: the spec (runs, seed, one distribution per plant scale factor), a
// progress bar while the server runs it, then box plots (from the summary) and histograms (from
// the members' metrics) of the main metrics. When the form holds a formation the same spec is the
// formation Monte Carlo (POST /api/batches with `formation`): each draw flies every member, and the
// results are per draw: the formation verdicts, the closest approach (orbit), the smallest lab
// separation against the limit and the worst pair's range error.

import { api, ApiError } from "./api.js";
import { splitPath } from "./form.js";
import { boxPlots, COLORS, fmtNumber, histogram, xyPlot } from "./plots.js";
import { VERDICT_CLASS } from "./results.js";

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
    ["saturation_fraction", "time at saturation", "fraction"],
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
  const em = metrics.emulation;
  if (em && Number.isFinite(em.twin_error_percent)) out.twin_error_percent = em.twin_error_percent;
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

/** "faithful 180 · degraded 20 · infeasible 0" of a satellite batch's members (null for other batches). */
function verdictCounts(members) {
  const counts = {};
  for (const m of members) {
    const v = m.metrics && m.metrics.emulation && m.metrics.emulation.verdict;
    if (v) counts[v] = (counts[v] || 0) + 1;
  }
  if (!Object.keys(counts).length) return null;
  const p = document.createElement("p");
  p.id = "batch-verdicts";
  p.append("Emulation verdicts: ");
  for (const v of ["faithful", "degraded", "infeasible"]) {
    const span = document.createElement("span");
    span.className = `verdict ${VERDICT_CLASS[v]}`;
    span.dataset.verdict = v;
    span.textContent = `${v} ${counts[v] || 0}`;
    p.append(span, " ");
  }
  return p;
}

/** The metrics of a formation draw the panel plots: [key in the stored draw, label, unit]. */
export const FORMATION_METRICS = [
  ["closest_approach_m", "closest approach of any pair (orbit)", "m"],
  ["min_lab_separation_m", "smallest separation of any pair (lab)", "m"],
  ["max_range_error_percent", "worst pair's range error against the twins", "%"],
];

const FORMATION_VERDICTS = ["faithful", "degraded", "failed"];
const FORMATION_VERDICT_CLASS = { faithful: "ok", degraded: "warn", failed: "bad" };

/** "faithful 2 · degraded 1 · failed 0" of a formation Monte Carlo's draws. */
function formationVerdictCounts(draws) {
  const counts = {};
  for (const d of draws) {
    const v = d.metrics && d.metrics.formation_verdict;
    if (v) counts[v] = (counts[v] || 0) + 1;
  }
  const p = document.createElement("p");
  p.id = "batch-verdicts";
  p.dataset.formation = "true";
  p.append("Formation verdicts (one per draw): ");
  for (const v of [...FORMATION_VERDICTS, ...Object.keys(counts).filter((k) => !FORMATION_VERDICTS.includes(k))]) {
    const span = document.createElement("span");
    span.className = `verdict ${FORMATION_VERDICT_CLASS[v] || "warn"}`;
    span.dataset.verdict = v;
    span.textContent = `${v} ${counts[v] || 0}`;
    p.append(span, " ");
  }
  return p;
}

/** The pair ("i-j", 0-based) with the largest range error of a draw, and that error (%). */
function worstPair(metrics) {
  let worst = null;
  for (const [key, pair] of Object.entries(metrics.pairs || {})) {
    const e = pair && pair.max_range_error_percent;
    if (Number.isFinite(e) && (!worst || e > worst.error)) worst = { key, error: e };
  }
  return worst;
}

/**
 * Seconds left at the rate of the recent progress samples ([seconds, members]); null until the
 * members move (a pool starting up is no rate).
 */
export function timeLeft(samples, total) {
  if (samples.length < 2) return null;
  const [t0, m0] = samples[0];
  const [t1, m1] = samples[samples.length - 1];
  if (!(m1 > m0) || !(t1 > t0) || m1 >= total) return null;
  return ((t1 - t0) / (m1 - m0)) * (total - m1);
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
    this.note = document.createElement("p");
    this.note.id = "batch-formation-note";
    this.note.className = "muted hidden";
    this.fieldsBox.before(this.note);
    this.build();
    this.showMode();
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
      dist.setAttribute("aria-label", `${label} distribution`);
      for (const o of ["normal", "uniform"]) dist.append(new Option(o, o, false, o === d.distribution));
      cells.push(dist);
      const nums = {};
      for (const k of ["mean", "std", "low", "high"]) {
        const i = document.createElement("input");
        i.dataset.key = k;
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
      // A uniform draw uses only [low, high]: mean and std do not apply to it.
      const sync = () => {
        for (const k of ["mean", "std"]) {
          nums[k].disabled = dist.value === "uniform" || !vary.checked;
          nums[k].title = dist.value === "uniform" ? "not used by a uniform distribution" : "";
        }
        for (const k of ["low", "high"]) nums[k].disabled = !vary.checked;
        dist.disabled = !vary.checked;
      };
      dist.addEventListener("change", sync);
      vary.addEventListener("change", sync);
      sync();
    }
  }

  /**
   * Say on the tab whether a batch is one satellite's or the formation's (each draw flies every
   * member); true for a formation.
   */
  showMode() {
    const n = this.ctx.memberCount ? this.ctx.memberCount() : 1;
    const formation = n > 1;
    this.note.classList.toggle("hidden", !formation);
    this.note.textContent = formation
      ? `Formation Monte Carlo: each draw flies every member (${n} quadrotors, each with its own drawn quadrotor and satellite); the results are per draw.`
      : "";
    this.root.dataset.formation = String(!!formation);
    return formation;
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
    const formation = this.showMode() ? this.ctx.formationBatch() : null;
    const spec = formation ? { ...formation, ...this.spec() } : { ...this.spec(), scenario };
    this.lastSpec = spec;
    this.unit = formation ? "draws" : "runs";
    this.button.disabled = true;
    this.boxes.replaceChildren();
    this.hists.replaceChildren();
    this.progress.value = 0;
    this.root.querySelector("#batch-scatter")?.replaceChildren();
    this.root.querySelector("#batch-member")?.remove();
    this.root.querySelector("#batch-draws")?.remove();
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
          if (e.field.startsWith("scenario") && !formation) this.ctx.showScenarioError(e.field.replace(/^scenario\.?/, ""), e.message);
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
    const started = performance.now();
    const samples = []; // [seconds, members done or in flight]: the recent rate gives the time left
    let shown = 0;
    for (;;) {
      const b = await api.get(`/api/batches/${this.batchId}`);
      this.progress.max = b.total || 1;
      // Finished members plus the simulated time of running chunks, so the bar moves before the
      // first chunk ends; never backwards (a chunk's share in flight can shrink as it is stored).
      const moving = Math.min(b.total, Math.max(shown, b.done + (b.members_in_progress || 0)));
      shown = moving;
      this.progress.value = moving;
      const elapsed = (performance.now() - started) / 1000;
      samples.push([elapsed, moving]);
      while (samples.length > 2 && elapsed - samples[0][0] > 15) samples.shift();
      const left = timeLeft(samples, b.total);
      const computing = b.members_in_progress > 0 ? ` (+${fmtNumber(b.members_in_progress)} in flight)` : "";
      const starting = ["queued", "running"].includes(b.status) && !moving;
      this.state.textContent = `${b.status}: ${b.done} / ${b.total} ${this.unit || "runs"}${computing} · ${fmtNumber(elapsed)} s elapsed`
        + `${starting ? ` · starting the ${b.executor} workers and the first chunk of ${b.chunk_size ?? "?"} ${this.unit || "runs"}` : left != null ? ` · about ${fmtNumber(left)} s left` : ""}`
        + ` (${b.executor} executor)`;
      if (["done", "failed", "cancelled"].includes(b.status)) {
        if (b.status === "failed") this.state.textContent += ` — ${b.error || "failed"}`;
        if (b.done > 0) await this.showDistributions(b);
        else {
          this.boxes.replaceChildren(Object.assign(document.createElement("p"), {
            id: "batch-summary",
            textContent: b.status === "cancelled" ? "Cancelled before any run finished: nothing to show." : "No run finished.",
          }));
          this.hists.replaceChildren();
        }
        this.root.dataset.state = b.status;
        return;
      }
      await new Promise((r) => setTimeout(r, 400));
    }
  }

  async fetchMembers(batch) {
    const members = [];
    for (let offset = 0; ; offset += 1000) {
      const page = await api.get(`/api/batches/${batch.id}/runs?offset=${offset}&limit=1000`);
      members.push(...page.items);
      if (members.length >= page.total || !page.items.length) break;
    }
    return members;
  }

  async showDistributions(batch) {
    const members = await this.fetchMembers(batch);
    if (batch.kind === "formation_monte_carlo") {
      this.showFormationDraws(batch, members);
      return;
    }
    const lengthScale = this.ctx.lengthScale();
    const rows = members.map((m) => derive(m.metrics, lengthScale));
    const list = batchMetrics(lengthScale);
    // A satellite batch whose members carry the twin's error: its distribution too.
    if (rows.some((r) => Number.isFinite(r.twin_error_percent))) list.splice(1, 0, ["twin_error_percent", "error against the satellite twin (% of the maneuver size)", "%"]);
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
    const verdicts = verdictCounts(members);
    if (verdicts) this.boxes.append(verdicts);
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
    await this.showScatter(batch, members, rows, list[0]);
    this.showMemberPicker(batch, members, rows, list[0]);
  }

  /**
   * A formation Monte Carlo's draws (each stored member is one draw whose metrics are the
   * formation's): the verdict counts, box plots and histograms of the closest approach (orbit),
   * the smallest lab separation (against the limit) and the worst pair's range error, and a table
   * of the draws.
   */
  showFormationDraws(batch, draws) {
    const summary = batch.summary || {};
    const rows = draws.map((d) => d.metrics || {});
    const limit = this.ctx.separationLimit ? this.ctx.separationLimit() : null;
    const faithful = summary.faithful ? summary.faithful.fraction_true : rows.filter((r) => r.formation_verdict === "faithful").length / Math.max(1, rows.length);
    const head = document.createElement("p");
    head.id = "batch-summary";
    head.textContent = `${draws.length} draws of the formation (each flies every member) · ${fmtNumber(100 * faithful)} % faithful`;
    this.boxes.replaceChildren(head, formationVerdictCounts(draws));
    const seps = rows.map((r) => r.min_lab_separation_m).filter(Number.isFinite);
    if (limit != null) {
      const below = seps.filter((v) => v < limit).length;
      const p = document.createElement("p");
      p.id = "batch-separation";
      p.dataset.below = String(below);
      p.className = `verdict ${below ? "bad" : "ok"}`;
      p.textContent = `Lab separation limit ${fmtNumber(limit)} m: ${below} of ${seps.length} draws came closer`
        + (seps.length ? ` (smallest ${fmtNumber(Math.min(...seps))} m)` : "");
      this.boxes.append(p);
    }
    const entries = [];
    for (const [key, label, unit] of FORMATION_METRICS) {
      const s = summary[key];
      const q = s && Number.isFinite(s.p50) ? s : quantiles(rows.map((r) => r[key]));
      if (q) entries.push({ label: `${label} (${unit})`, ...q });
    }
    const boxHost = document.createElement("div");
    this.boxes.append(boxHost);
    boxPlots(boxHost, { title: "Distribution over the draws (box 25–75 %, whiskers 5–95 %, red median, dot mean)", entries });
    this.hists.replaceChildren();
    FORMATION_METRICS.forEach(([key, label, unit], i) => {
      const d = document.createElement("div");
      d.className = "plot-box";
      d.dataset.metric = key;
      this.hists.append(d);
      const title = key === "min_lab_separation_m" && limit != null ? `${label}, limit ${fmtNumber(limit)} m` : label;
      histogram(d, { title, unit, values: rows.map((r) => r[key]), color: COLORS[i % COLORS.length] });
    });
    // One row per draw: its verdict, closest approach, smallest lab separation, worst pair.
    const box = document.createElement("div");
    box.id = "batch-draws";
    box.className = "table-scroll";
    const table = document.createElement("table");
    table.className = "distributions";
    const headRow = table.createTHead().insertRow();
    for (const h of ["draw", "formation verdict", "closest approach (orbit m)", "smallest lab separation (m)", "worst pair", "its range error (%)"]) {
      headRow.append(Object.assign(document.createElement("th"), { textContent: h }));
    }
    const body = table.createTBody();
    draws.forEach((d, k) => {
      const r = rows[k];
      const worst = worstPair(r);
      const tr = body.insertRow();
      tr.dataset.draw = String(d.index);
      tr.dataset.verdict = r.formation_verdict || "";
      const pairName = worst ? worst.key.split("-").map((m) => Number(m) + 1).join(" – ") : "–";
      const cells = [String(d.index), r.formation_verdict || "–", fmtNumber(r.closest_approach_m), fmtNumber(r.min_lab_separation_m),
        worst ? `members ${pairName}` : "–", worst ? fmtNumber(worst.error) : "–"];
      for (const c of cells) tr.insertCell().textContent = c;
      const v = tr.cells[1];
      v.className = `verdict ${FORMATION_VERDICT_CLASS[r.formation_verdict] || ""}`;
      if (limit != null && r.min_lab_separation_m < limit) tr.cells[3].classList.add("bad");
    });
    box.append(table);
    this.hists.after(box);
  }

  /** Pick a member (the worst by the main metric is proposed) and fly it again for the live view. */
  showMemberPicker(batch, members, rows, [key, label]) {
    let box = this.root.querySelector("#batch-member");
    if (!box) {
      box = document.createElement("div");
      box.id = "batch-member";
      box.className = "actions-row";
      this.boxes.after(box);
    }
    let worst = 0;
    rows.forEach((r, k) => {
      if (Number.isFinite(r[key]) && !(rows[worst][key] >= r[key])) worst = k;
    });
    const input = Object.assign(document.createElement("input"), { type: "text", className: "num", id: "batch-member-index", value: String(members[worst]?.index ?? 0) });
    input.style.width = "6em";
    const button = Object.assign(document.createElement("button"), { type: "button", id: "batch-member-live", textContent: "Show member in 3D" });
    const note = Object.assign(document.createElement("span"), { className: "muted", id: "batch-member-state", textContent: `proposed: the worst ${label}` });
    box.replaceChildren(Object.assign(document.createElement("label"), { htmlFor: input.id, textContent: "member #" }), input, button, note);
    button.addEventListener("click", async () => {
      const index = Number(input.value);
      if (!Number.isInteger(index) || index < 0 || index >= batch.total) {
        note.textContent = `a member number from 0 to ${batch.total - 1}`;
        return;
      }
      note.textContent = `flying member ${index}…`;
      try {
        const page = await api.post(`/api/scenarios/expand?offset=${index}&limit=1&scenarios=true`, this.lastSpec);
        const scenario = { ...page.members[0].scenario, name: `${this.lastSpec.scenario.name} · member ${index}`.slice(0, 200) };
        const run = await api.post("/api/runs", scenario);
        this.root.dataset.liveRun = run.id;
        note.textContent = `member ${index} stored as run "${run.name}" and playing in the live 3D view`;
      } catch (err) {
        note.textContent = `could not fly member ${index}: ${err.message}`;
      }
    });
  }

  /** The first metric against each sampled scale factor, one point per member (POST /api/scenarios/expand). */
  async showScatter(batch, members, rows, [key, label, unit]) {
    let box = this.root.querySelector("#batch-scatter");
    if (!box) {
      box = document.createElement("div");
      box.id = "batch-scatter";
      box.className = "plots grid2";
      this.hists.after(box);
    }
    box.replaceChildren();
    const spec = this.lastSpec;
    const varied = spec ? FACTORS.filter(([name]) => spec.monte_carlo[name]) : [];
    if (!varied.length) return;
    const plants = new Map();
    for (let offset = 0; offset < batch.total; offset += 1000) {
      const page = await api.post(`/api/scenarios/expand?offset=${offset}&limit=1000`, spec);
      for (const m of page.members) plants.set(m.index, m.plant);
    }
    varied.forEach(([name, factorLabel], i) => {
      const points = members.map((m, k) => [plants.get(m.index)?.[name], rows[k][key]]).filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y));
      const d = document.createElement("div");
      d.className = "plot-box";
      d.dataset.factor = name;
      box.append(d);
      xyPlot(d, {
        title: `${label} against the drawn ${factorLabel} (one dot per run)`, xLabel: `${factorLabel} (× nominal)`, yLabel: `${label} (${unit})`,
        unit: "", equal: false, height: 220,
        tracks: [{ label: `${points.length} runs`, x: points.map((p) => p[0]), y: points.map((p) => p[1]), color: COLORS[i % COLORS.length], points: true }],
      });
    });
  }
}
