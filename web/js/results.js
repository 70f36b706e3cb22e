// Results of one run: verdict, metrics table, downloads, and the plots of the paper's figures
// (position and velocity tracking, q, ω, U, rotor speeds), energy, and the mapped-back orbit track.

import { api } from "./api.js";
import { interpolateRows, toOrbit } from "./emulation.js";
import { formationVerdict, showFormationResults } from "./formation.js";
import { COLORS, fmtNumber, linePlot, plotBox, TARGET_COLOR, xyPlot } from "./plots.js";

const AXIS_COLORS = [COLORS[0], COLORS[1], COLORS[2]];

const UNIT_BY_SUFFIX = [
  ["_1_s2", "1/s²"], ["_1_s", "1/s"], ["_1_rad", "1/rad"], ["_s_rad", "s/rad"], ["_rad_s2", "rad/s²"], ["_m_s2", "m/s²"],
  ["_percent", "%"], ["_deg", "deg"], ["_rad_s", "rad/s"], ["_m_s", "m/s"], ["_j", "J"], ["_s", "s"],
  ["_m", "m"], ["_n", "N"], ["_nm", "N·m"], ["_kg", "kg"], ["_fraction", "–"],
];

export const METRIC_LABELS = {
  rms_error_m: "RMS tracking error (lab)",
  max_error_m: "max tracking error (lab)",
  final_error_m: "final error (lab)",
  max_rotor_speed_rad_s: "peak rotor speed",
  energy_j: "energy ∫Σ dΩ³ dt (shaft)",
  saturation_fraction: "time at saturation",
  rms_attitude_error_deg: "RMS attitude error",
  max_attitude_error_deg: "max attitude error",
  diverged: "diverged",
  diverged_at_s: "diverged at",
  divergence_reason: "divergence reason",
  simulated_s: "simulated time",
  "emulation.rms_error_m": "orbit track RMS error (mapped back)",
  "emulation.max_error_m": "orbit track max error (mapped back)",
  "emulation.final_error_m": "orbit track final error",
  "emulation.rms_error_percent": "orbit RMS error, % of maneuver size",
  "emulation.max_error_percent": "orbit max error, % of maneuver size",
  "emulation.rms_error_axes_m": "orbit RMS error per LVLH axis",
  "emulation.max_error_axes_m": "orbit max error per LVLH axis",
  "emulation.rms_velocity_error_m_s": "orbit RMS velocity error",
  "emulation.max_velocity_error_m_s": "orbit max velocity error",
  "emulation.maneuver_size_m": "maneuver size",
  "emulation.length_scale": "λ_L",
  "emulation.time_scale": "λ_T",
  "emulation.orbit_time_s": "orbit time flown",
  "emulation.attitude.max_deviation_deg": "max deviation from held attitude",
  "emulation.attitude.rms_deviation_deg": "RMS deviation from held attitude",
  "emulation.attitude.max_yaw_error_deg": "max yaw error",
  "emulation.attitude.max_tilt_deg": "peak tilt",
  "emulation.attitude.held_yaw_deg": "held yaw",
  "emulation.attitude.emulation_tilt_limit_deg": "emulation tilt limit",
  "emulation.attitude.unemulated_tilt_deg": "held roll/pitch not emulated",
  "emulation.controller_tilt_max_deg": "controller tilt limit",
  "emulation.mapping_feasible": "mapping feasible",
  "emulation.complete": "flew the whole maneuver",
  "emulation.mode": "emulation mode",
  "emulation.final_position_error_m": "final position error (orbit)",
  "emulation.final_position_error_percent": "final position error, % of maneuver size",
  "emulation.satellite_delta_v_m_s": "satellite Δv (orbit)",
  "emulation.satellite_propellant_kg": "satellite propellant (rocket equation, Isp)",
  "emulation.thrust_saturation_fraction": "satellite thrust saturated (share of control steps)",
  "emulation.lab_energy_j": "lab energy (shaft)",
  "emulation.attitude.not_emulated.roll_pitch_deg": "held roll/pitch not emulated",
  "emulation.attitude.not_emulated.note": "not emulated",
  "emulation.verdict": "verdict",
  "emulation.verdict_reason": "verdict reason",
};

function unitOfMetric(key) {
  if (key.endsWith("_m") || key.endsWith("_axes_m")) return "m";
  for (const [suffix, unit] of UNIT_BY_SUFFIX) if (key.endsWith(suffix)) return unit;
  return "";
}

/** Flatten nested metrics to [key, value] pairs; per-axis dicts ({x, y, z} or LVLH axes) stay whole. */
export function flattenMetrics(metrics, prefix = "") {
  const out = [];
  for (const [k, v] of Object.entries(metrics || {})) {
    const key = prefix ? `${prefix}.${k}` : k;
    if (v && typeof v === "object" && !Array.isArray(v)) {
      const keys = Object.keys(v);
      const axes = keys.length > 0 && keys.length <= 4 && keys.every((a) => typeof v[a] === "number" || v[a] == null)
        && (keys.every((a) => ["x", "y", "z"].includes(a)) || keys.every((a) => ["radial", "along_track", "cross_track"].includes(a))
          || keys.every((a) => /^U[1-4]$/.test(a)));
      if (axes) out.push([key, v]);
      else out.push(...flattenMetrics(v, key));
    } else {
      out.push([key, v]);
    }
  }
  return out;
}

export function formatValue(v) {
  if (v === true) return "yes";
  if (v === false) return "no";
  if (v == null) return "–";
  if (typeof v === "number") return fmtNumber(v);
  if (Array.isArray(v)) return v.length ? v.join(", ") : "none";
  if (typeof v === "object") return Object.entries(v).map(([a, x]) => `${a.replace(/_/g, "-")} ${fmtNumber(x)}`).join(" · ");
  return String(v);
}

const ORDER = [
  "emulation.mode", "emulation.rms_error_m", "emulation.max_error_m", "emulation.rms_error_percent", "emulation.max_error_percent",
  "emulation.final_position_error_m", "emulation.final_position_error_percent",
  "emulation.satellite_delta_v_m_s", "emulation.satellite_propellant_kg", "emulation.thrust_saturation_fraction",
  "emulation.lab_energy_j",
  "emulation.rms_error_axes_m", "emulation.attitude.max_deviation_deg", "emulation.attitude.not_emulated.roll_pitch_deg",
  "emulation.attitude.max_tilt_deg",
  "rms_error_m", "max_error_m", "final_error_m", "energy_j", "max_rotor_speed_rad_s", "saturation_fraction",
  "rms_attitude_error_deg", "max_attitude_error_deg", "diverged", "diverged_at_s", "divergence_reason",
  "emulation.mapping_feasible", "emulation.complete",
];

/** Whether a metric has nothing to show (null, or an axis dict of nulls). */
export function isEmpty(v) {
  if (v == null) return true;
  if (Array.isArray(v)) return false;
  if (typeof v === "object") return Object.values(v).every((x) => x == null);
  return false;
}

/** Label and unit of a metric key: the known label, else the key without its unit suffix. */
export function labelOf(key) {
  if (METRIC_LABELS[key]) return { label: METRIC_LABELS[key], unit: unitOfMetric(key) };
  const unit = unitOfMetric(key);
  const bare = key.replace(/^emulation\./, "").replace(/_(1_s2|1_s|1_rad|s_rad|rad_s2|m_s2|percent|deg|rad_s|m_s|j|s|m|n|nm|fraction)$/, "");
  const label = `${key.startsWith("emulation.") ? "emulation: " : ""}${bare.replace(/[._]/g, " ")}`;
  return { label, unit };
}

function metricRow([k, v]) {
  const tr = document.createElement("tr");
  tr.dataset.metric = k;
  const { label, unit } = labelOf(k);
  const th = document.createElement("th");
  th.textContent = label;
  th.title = k;
  const td = document.createElement("td");
  td.className = v && typeof v === "object" ? "num wrap" : "num";
  td.textContent = formatValue(v);
  const tu = document.createElement("td");
  tu.textContent = typeof v === "boolean" || typeof v === "string" ? "" : unit;
  tr.append(th, td, tu);
  return tr;
}

export function metricRows(metrics) {
  const rows = flattenMetrics(metrics);
  const rank = (k) => {
    const i = ORDER.indexOf(k);
    return i < 0 ? ORDER.length + (k.startsWith("emulation.") ? 0 : 1) : i;
  };
  return rows.sort((a, b) => rank(a[0]) - rank(b[0]));
}

function saveBlob(name, blob) {
  const url = URL.createObjectURL(blob);
  const a = document.createElement("a");
  a.href = url;
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
}
export { saveBlob };

const FLIGHT_FILES = { crazyflie: "trajectory.csv", csv: "setpoints.csv", mavlink: "flight-mavlink.zip" };

/** Flight export of the shown run (GET /api/runs/{id}/flight): format, force, download, what came back. */
function flightControl(container, currentRun) {
  if (!container) return;
  const box = document.createElement("span");
  box.className = "flight-export";
  box.style.cssText = "display:inline-flex;align-items:center;gap:0.5em;flex-wrap:wrap";
  box.innerHTML = `<select id="flight-format" aria-label="Flight export format" style="width:auto">
      <option value="crazyflie">Crazyflie polynomials</option><option value="mavlink">MAVLink setpoints</option>
      <option value="csv">setpoints CSV</option></select>
    <label title="Write it even outside the safety envelope, with a warning in the file"><input type="checkbox" id="flight-force"> force</label>
    <a id="download-flight" href="#">flight ↓</a> <span id="flight-status" class="flight-status"></span>`;
  container.append(box);
  const status = box.querySelector("#flight-status");
  box.querySelector("#download-flight").addEventListener("click", async (e) => {
    e.preventDefault();
    const run = currentRun();
    if (!run) return;
    const format = box.querySelector("#flight-format").value;
    const force = box.querySelector("#flight-force").checked;
    status.textContent = "fitting…";
    try {
      const response = await api.raw(`/api/runs/${run.id}/flight?format=${format}&force=${force}`);
      const summary = JSON.parse(response.headers.get("X-Quadsat-Flight") || "{}");
      saveBlob(`run-${run.id}-${FLIGHT_FILES[format]}`, await response.blob());
      const flown = summary.flight_pieces > summary.pieces ? ` (${summary.flight_pieces} uploaded with the lead-in / lead-out)` : "";
      status.textContent = `${summary.pieces} pieces${flown}, fit within ${fmtNumber(summary.max_fit_error_m * 1000)} mm, ${summary.bytes} bytes${summary.forced ? " (forced)" : ""}`;
    } catch (err) {
      status.textContent = [err.message, ...(err.errors || []).map((x) => x.message)].join("; ");
    }
  });
}

/** Colour class of a run's verdict: faithful green, degraded amber, infeasible (or diverged) red. */
export const VERDICT_CLASS = { faithful: "ok", degraded: "warn", infeasible: "bad", diverged: "bad", completed: "ok" };

function diverged(m) {
  return !!m.diverged;
}

/**
 * The headline of a run, one word for one fact: a satellite emulation's verdict from the server
 * (faithful green, degraded amber, infeasible red), with its reason (a divergence among them) and
 * the orbit-side error; a run without an emulation: completed or diverged.
 */
export function verdictOf(m) {
  const em = m.emulation;
  const orbit = em && em.max_error_m != null ? `orbit track within ${fmtNumber(em.max_error_m)} m (${fmtNumber(em.max_error_percent)} % of the maneuver), RMS ${fmtNumber(em.rms_error_m)} m` : "";
  const divergence = diverged(m) ? `diverged at ${fmtNumber(m.diverged_at_s)} s (${m.divergence_reason})` : "";
  if (em && em.verdict) {
    const word = em.verdict.charAt(0).toUpperCase() + em.verdict.slice(1);
    const why = [divergence, em.verdict_reason].filter(Boolean).join("; ");
    return { cls: VERDICT_CLASS[em.verdict] || "warn", word: em.verdict, text: `${word} emulation${why ? `: ${why}` : ""}${orbit ? ` — ${orbit}` : ""}` };
  }
  if (divergence) return { cls: "bad", word: "diverged", text: `Diverged at ${fmtNumber(m.diverged_at_s)} s (${m.divergence_reason})` };
  if (em) {
    // A server without a verdict: an infeasible mapping or an incomplete flight is not a success.
    const ok = em.mapping_feasible !== false && em.complete !== false;
    return { cls: ok ? "ok" : "warn", word: "completed", text: `${ok ? "Completed" : "Completed, but the mapping was not feasible"}: ${orbit}` };
  }
  return { cls: "ok", word: "completed", text: `Completed: RMS tracking error ${fmtNumber(Math.hypot(m.rms_error_m.x, m.rms_error_m.y, m.rms_error_m.z))} m` };
}

/** The run's warnings (a list of strings), from the run or its metrics, when the server gives them. */
export function warningsOf(run) {
  const list = [].concat(Array.isArray(run.warnings) ? run.warnings : [], Array.isArray(run.metrics && run.metrics.warnings) ? run.metrics.warnings : []);
  return [...new Set(list.filter((w) => typeof w === "string" && w))];
}

/**
 * What the emulation concluded, when the server says it: fidelity against the satellite twin,
 * maneuver against the plan, their reasons, the twin's error, where the flight left the volume.
 * Empty (null) for a server that computes none of these.
 */
export function emulationFindings(em) {
  if (!em) return null;
  const items = [];
  if (em.fidelity) items.push({ key: "fidelity", cls: em.fidelity === "faithful" ? "ok" : "warn", text: `Fidelity: ${em.fidelity} (the flown track against the satellite twin flying the same loop)` });
  if (em.maneuver) items.push({ key: "maneuver", cls: em.maneuver === "achieved" ? "ok" : "bad", text: `Maneuver: ${em.maneuver} (against the planned track)` });
  if (em.twin_error_percent != null) items.push({ key: "twin_error_percent", cls: "", text: `Twin error: ${fmtNumber(em.twin_error_percent)} % of the maneuver size${em.twin_final_error_m != null ? `, final ${fmtNumber(em.twin_final_error_m)} m` : ""}` });
  else if (em.twin_final_error_m != null) items.push({ key: "twin_final_error_m", cls: "", text: `Twin final error: ${fmtNumber(em.twin_final_error_m)} m` });
  if (em.left_flight_volume_at_s != null) items.push({ key: "left_flight_volume_at_s", cls: "bad", text: `Left the flight volume at ${fmtNumber(em.left_flight_volume_at_s)} s (lab time)` });
  const reasons = Array.isArray(em.reasons) ? em.reasons.filter((r) => typeof r === "string") : [];
  if (!items.length && !reasons.length) return null;
  return { items, reasons };
}

export class ResultsView {
  constructor(root) {
    this.root = root;
    this.state = root.querySelector("#run-state");
    this.summary = root.querySelector("#run-summary");
    this.verdict = root.querySelector("#run-verdict");
    this.table = root.querySelector("#metrics-table");
    this.plots = root.querySelector("#result-plots");
    this.csvLink = root.querySelector("#download-csv");
    this.scenarioLink = root.querySelector("#download-run-scenario");
    this.run = null;
    this.csvLink.addEventListener("click", async (e) => {
      if (!this.run) return;
      e.preventDefault();
      const response = await api.raw(`/api/runs/${this.run.id}/series?format=csv`);
      saveBlob(`run-${this.run.id}.csv`, await response.blob());
    });
    flightControl(root.querySelector("#run-summary .downloads"), () => this.run);
  }

  /** While a new run computes (or after it failed) nothing of the previous run stays on screen. */
  clear() {
    this.run = null;
    this.summary.classList.add("hidden");
    this.verdict.textContent = "";
    this.verdict.className = "verdict";
    this.table.classList.add("hidden");
    this.table.querySelector("tbody").replaceChildren();
    const more = this.root.querySelector("#metrics-more");
    more.classList.add("hidden");
    more.querySelector("tbody").replaceChildren();
    this.plots.replaceChildren();
    const findings = this.root.querySelector("#run-findings");
    findings.replaceChildren();
    findings.classList.add("hidden");
    const formation = this.root.querySelector("#formation-results");
    formation.replaceChildren();
    formation.classList.add("hidden");
    this.root.querySelector("#run-summary .downloads").classList.remove("hidden");
    delete this.root.dataset.runId;
    delete this.root.dataset.formation;
    delete this.root.dataset.members;
  }

  /**
   * Show a formation run: its verdict, closest approach and lab separation, the pairs and members
   * tables, one track per member in the lab, each pair's range (flown vs twins vs plan).
   * `members`: [{index, run_id, name, vehicle}]; `series`: each member's series answer.
   */
  showFormation(run, members, series, mapping) {
    this.clear();
    const { cls, word, text } = formationVerdict(run);
    this.verdict.className = `verdict ${cls}`;
    this.verdict.dataset.verdict = word;
    this.verdict.textContent = text;
    this.summary.classList.remove("hidden");
    // The downloads and the flight export are a single run's: each member's are in its row.
    this.root.querySelector("#run-summary .downloads").classList.add("hidden");
    this.state.textContent = `${run.name} · ${members.length} members flown as one batch · simulated in ${fmtNumber((run.wall_time_s || 0) * 1000)} ms · formation id ${run.id}`;
    showFormationResults(this.root.querySelector("#formation-results"), this.plots, {
      run, members, series, mapping, openRun: (id) => (this.onOpenRun ? this.onOpenRun(id) : null) });
    this.root.dataset.state = "ready";
    this.root.dataset.runId = run.id;
    this.root.dataset.formation = "true";
    this.root.dataset.members = String(members.length);
  }

  busy(text) {
    if (this.root.dataset.state !== "busy") this.clear();
    this.state.textContent = text;
    this.root.dataset.state = "busy";
  }

  failed(text) {
    this.clear();
    this.state.textContent = text;
    this.root.dataset.state = "error";
  }

  /** Show a stored run (RunOut), its series (SeriesOut) and the mapping it was flown with. */
  show(run, series, mapping, vehicle) {
    this.run = run;
    const m = run.metrics;
    const em = m.emulation;
    const { cls, text } = verdictOf(m);
    this.verdict.className = `verdict ${cls}`;
    this.verdict.dataset.verdict = verdictOf(m).word;
    this.verdict.textContent = text;
    this.showFindings(run, em);
    this.state.textContent = `${run.name} · ${series.rows} rows · simulated in ${fmtNumber(run.wall_time_s * 1000)} ms · run id ${run.id}`;
    this.summary.classList.remove("hidden");
    this.csvLink.href = `/api/runs/${run.id}/series?format=csv`;
    this.csvLink.setAttribute("download", `run-${run.id}.csv`);
    const scenarioBlob = new Blob([JSON.stringify(run.scenario, null, 2)], { type: "application/json" });
    if (this.scenarioLink.href.startsWith("blob:")) URL.revokeObjectURL(this.scenarioLink.href);
    this.scenarioLink.href = URL.createObjectURL(scenarioBlob);
    this.scenarioLink.setAttribute("download", `scenario-${run.id}.json`);

    const tbody = this.table.querySelector("tbody");
    const rows = metricRows(m).filter(([, v]) => !isEmpty(v));
    const main = rows.filter(([k]) => ORDER.includes(k));
    const rest = rows.filter(([k]) => !ORDER.includes(k));
    tbody.replaceChildren(...main.map(metricRow));
    const more = this.root.querySelector("#metrics-more");
    more.querySelector("summary").textContent = `All other metrics (${rest.length})`;
    more.querySelector("tbody").replaceChildren(...rest.map(metricRow));
    more.classList.toggle("hidden", !rest.length);
    this.table.classList.remove("hidden");
    this.drawPlots(run, series, mapping, vehicle);
    this.root.dataset.state = "ready";
    this.root.dataset.runId = run.id;
  }

  /** The emulation's findings (two verdicts, reasons, twin error, volume exit) and the run's warnings. */
  showFindings(run, em) {
    const box = this.root.querySelector("#run-findings");
    box.replaceChildren();
    const findings = emulationFindings(em);
    const warnings = warningsOf(run);
    if (findings) {
      const list = document.createElement("ul");
      list.className = "findings";
      for (const f of findings.items) {
        const li = document.createElement("li");
        li.dataset.finding = f.key;
        if (f.cls) li.className = f.cls;
        li.textContent = f.text;
        list.append(li);
      }
      box.append(list);
      if (findings.reasons.length) {
        const reasons = document.createElement("ul");
        reasons.className = "emulation-reasons";
        reasons.setAttribute("aria-label", "Why");
        for (const r of findings.reasons) {
          const li = document.createElement("li");
          li.textContent = r;
          reasons.append(li);
        }
        box.append(reasons);
      }
    }
    if (warnings.length) {
      const w = document.createElement("div");
      w.className = "run-warnings";
      w.setAttribute("role", "note");
      w.append(document.createTextNode(`Warning${warnings.length === 1 ? "" : "s"}: `));
      const ul = document.createElement("ul");
      for (const text of warnings) {
        const li = document.createElement("li");
        li.textContent = text;
        ul.append(li);
      }
      w.append(ul);
      box.append(w);
    }
    box.classList.toggle("hidden", !findings && !warnings.length);
  }

  drawPlots(run, series, mapping, vehicle) {
    const s = series.series;
    const t = s.t;
    this.plots.replaceChildren();
    const box = (id) => plotBox(this.plots, id);
    const sync = `run-${run.id}`;
    const axes = ["x", "y", "z"];
    for (const [j, a] of axes.entries()) {
      linePlot(box(`plot-position-${a}`), {
        title: `Position ${a}: flown vs reference`, unit: "m", x: t, sync, height: 170,
        series: [
          { label: a, values: s[a], color: AXIS_COLORS[j], width: 1.8 },
          { label: `${a} ref`, values: s[`${a}_ref`], color: "#222", dash: [6, 4], width: 1.2 },
        ],
      });
    }
    const velocity = [
      { label: "vx", values: s.vx, color: AXIS_COLORS[0] },
      { label: "vy", values: s.vy, color: AXIS_COLORS[1] },
      { label: "vz", values: s.vz, color: AXIS_COLORS[2] },
    ];
    if (mapping) {
      const ref = interpolateRows(mapping.trajectory.time_s, mapping.trajectory.velocity_m_s, t);
      axes.forEach((a, j) => velocity.push({ label: `v${a} ref`, values: ref.map((r) => r[j]), color: AXIS_COLORS[j], dash: [6, 4], width: 1 }));
    }
    linePlot(box("plot-velocity"), { title: "Velocity: flown vs reference", unit: "m/s", x: t, sync, series: velocity });
    const err = t.map((_, i) => Math.hypot(s.x[i] - s.x_ref[i], s.y[i] - s.y_ref[i], s.z[i] - s.z_ref[i]));
    linePlot(box("plot-error"), { title: "Tracking error |p − p_ref|", unit: "m", x: t, sync, height: 160, series: [{ label: "|e|", values: err, color: COLORS[3] }] });
    linePlot(box("plot-quaternion"), {
      title: "Attitude quaternion q (scalar first, dimensionless)", unit: "", x: t, sync,
      series: ["q0", "q1", "q2", "q3"].map((k, i) => ({ label: k, values: s[k], color: COLORS[i] })),
    });
    linePlot(box("plot-rates"), {
      title: "Body rates ω", unit: "rad/s", x: t, sync,
      series: [["wx", "p (roll)"], ["wy", "q (pitch)"], ["wz", "r (yaw)"]].map(([k, l], i) => ({ label: l, values: s[k], color: AXIS_COLORS[i] })),
    });
    // Commanded U (the controller's) and, when the series has it, delivered U (what the rotors gave).
    const delivered = (k) => s[`${k}_delivered`];
    const thrust = [{ label: "U1 commanded", values: s.u1, color: COLORS[0] }];
    if (delivered("u1")) thrust.push({ label: "U1 delivered", values: delivered("u1"), color: COLORS[4], dash: [6, 4] });
    if (vehicle) thrust.push({ label: "U1 max", values: t.map(() => vehicle.derived.thrust_max_n), color: "#999", dash: [3, 3], width: 1 });
    linePlot(box("plot-thrust"), { title: `Total thrust U1${delivered("u1") ? ": commanded vs delivered" : ""}`, unit: "N", x: t, sync, height: 170, series: thrust });
    const torques = [["u2", "U2 roll"], ["u3", "U3 pitch"], ["u4", "U4 yaw"]];
    linePlot(box("plot-torques"), {
      title: `Body torques U2, U3, U4${delivered("u2") ? ": commanded (solid) vs delivered (dashed)" : ""}`, unit: "N·m", x: t, sync,
      series: torques.flatMap(([k, l], i) => [
        { label: `${l}${delivered(k) ? " cmd" : ""}`, values: s[k], color: AXIS_COLORS[i] },
        ...(delivered(k) ? [{ label: `${l} delivered`, values: delivered(k), color: AXIS_COLORS[i], dash: [6, 4], width: 1.2 }] : []),
      ]),
    });
    const rotors = ["omega1", "omega2", "omega3", "omega4"].map((k, i) => ({ label: `Ω${i + 1}`, values: s[k], color: COLORS[i] }));
    if (vehicle) rotors.push({ label: "Ω max", values: t.map(() => vehicle.rotor_speed_max_rad_s), color: "#999", dash: [3, 3], width: 1 });
    linePlot(box("plot-rotors"), { title: "Rotor speeds", unit: "rad/s", x: t, sync, series: rotors });
    if (vehicle) {
      const d = (run.scenario.vehicle.drag_coefficient ?? vehicle.drag_coefficient) * (run.scenario.plant?.drag_coefficient_scale ?? 1);
      const power = t.map((_, i) => d * (s.omega1[i] ** 3 + s.omega2[i] ** 3 + s.omega3[i] ** 3 + s.omega4[i] ** 3));
      const energy = [0];
      for (let i = 1; i < t.length; i++) energy.push(energy[i - 1] + 0.5 * (power[i] + power[i - 1]) * (t[i] - t[i - 1]));
      linePlot(box("plot-energy"), {
        title: `Energy ∫ Σ d Ω³ dt (total ${fmtNumber(run.metrics.energy_j)})`, unit: "J", x: t, sync, height: 170,
        series: [{ label: "energy", values: energy, color: COLORS[4] }],
      });
    }
    if (mapping && run.scenario.reference?.type === "satellite") this.drawOrbit(run, s, mapping, box);
  }

  drawOrbit(run, s, mapping, box) {
    // The reference is the scaled satellite track, so mapping it back gives the satellite's own
    // track at the run's rows exactly (no interpolation of the mapping's coarser samples).
    const flown = s.lvlh_x_m
      ? s.t.map((_, i) => [s.lvlh_x_m[i], s.lvlh_y_m[i], s.lvlh_z_m[i]]) // the server's map-back
      : toOrbit(mapping, s.t.map((_, i) => [s.x[i], s.y[i], s.z[i]]));
    const own = toOrbit(mapping, s.t.map((_, i) => [s.x_ref[i], s.y_ref[i], s.z_ref[i]]));
    const orbitT = s.t_orbit_s || s.t.map((x) => x / mapping.time_scale);
    // The satellite twin (the same loop flown by the satellite's own model), when the server gives it.
    const twin = s.twin_lvlh_x_m ? s.t.map((_, i) => [s.twin_lvlh_x_m[i], s.twin_lvlh_y_m[i], s.twin_lvlh_z_m[i]]) : null;
    const tracks = [
      { label: "planned (CW)", x: own.map((r) => r[1]), y: own.map((r) => r[0]), t: orbitT, color: COLORS[3], width: 2.5, marker: true },
      ...(twin ? [{ label: "satellite twin", x: twin.map((r) => r[1]), y: twin.map((r) => r[0]), t: orbitT, color: COLORS[2], width: 1.8, marker: true }] : []),
      { label: "quadrotor, mapped back", x: flown.map((r) => r[1]), y: flown.map((r) => r[0]), t: orbitT, color: COLORS[4], dash: true, marker: true },
      { label: "target", x: [0], y: [0], color: TARGET_COLOR, marker: true },
    ];
    xyPlot(box("plot-orbit"), {
      title: `Orbit track in LVLH: quadrotor mapped back vs ${twin ? "the satellite twin and " : ""}the plan`,
      xLabel: "along-track y", yLabel: "radial x", unit: "m", height: 300, tracks,
    });
    linePlot(box("plot-orbit-cross"), {
      title: `Cross-track z (LVLH): quadrotor mapped back vs ${twin ? "twin and " : ""}plan`, unit: "m", x: orbitT, xLabel: "orbit time (s)", height: 170,
      series: [
        { label: "planned", values: own.map((r) => r[2]), color: COLORS[3], width: 2 },
        ...(twin ? [{ label: "twin", values: twin.map((r) => r[2]), color: COLORS[2], width: 1.5 }] : []),
        { label: "quadrotor", values: flown.map((r) => r[2]), color: COLORS[4], dash: [6, 4] },
      ],
    });
    if (twin) {
      linePlot(box("plot-twin-error"), {
        title: "Quadrotor mapped back minus the satellite twin, per LVLH axis (orbit metres)", unit: "m", x: orbitT, xLabel: "orbit time (s)",
        series: ["radial", "along-track", "cross-track"].map((name, j) => ({ label: name, values: flown.map((r, i) => r[j] - twin[i][j]), color: AXIS_COLORS[j] })),
      });
    }
    linePlot(box("plot-orbit-error"), {
      title: "Mapped-back error per LVLH axis (orbit metres)", unit: "m", x: orbitT, xLabel: "orbit time (s)",
      series: ["radial", "along-track", "cross-track"].map((name, j) => ({ label: name, values: flown.map((r, i) => r[j] - own[i][j]), color: AXIS_COLORS[j] })),
    });
  }
}
