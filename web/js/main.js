// quadsat page: builds the satellite-emulation form from the server's presets and schemas, keeps
// the mapping preview current as the user types, runs emulations, comparisons and batches.

import { api, ApiError, setToken } from "./api.js";
import { BatchPanel } from "./batch.js";
import { controllerEntries } from "./controllers.js";
import { ComparePanel } from "./compare.js";
import { completeScenario } from "./emulation.js";
import { el, getPath, ScenarioForm, setPath } from "./form.js";
import { LivePanel } from "./live.js";
import { MappingPreview } from "./mapping.js";
import { fmtNumber } from "./plots.js";
import { resolve } from "./schema.js";
import { ResultsView, saveBlob } from "./results.js";

const SAT = "reference.satellite";
const LAB = "reference.lab";
const MAPPING_DEBOUNCE_MS = 350;
// Mirrors of the server's validators that JSON schema cannot express (sim_core.satellite.specification,
// sim_core.satellite.relative_motion.MIN_ALTITUDE_KM, sim_core.scenario).
const MIN_ALTITUDE_KM = 100;
const MAX_ALTITUDE_KM = 100000;
const MAX_STEPS = 5_000_000;

const $ = (sel) => document.querySelector(sel);

function pageError(text) {
  const box = $("#page-error");
  box.textContent = text || "";
  box.classList.toggle("hidden", !text);
}

function requestSchema(openapi, path) {
  return openapi.paths[path].post.requestBody.content["application/json"].schema;
}

function schemaDefaults(node, root) {
  const n = resolve(node, root);
  const out = {};
  for (const [k, v] of Object.entries(n.properties || {})) if (v.default !== undefined && v.default !== null) out[k] = structuredClone(v.default);
  return out;
}

/** A controller's settings as the emulation uses them: every feed-forward switch on (tilt limit from the lab). */
function emulationSettings(settings) {
  const out = structuredClone(settings);
  for (const k of Object.keys(out)) if (/feed_?forward/.test(k) && typeof out[k] === "boolean") out[k] = true;
  return out;
}

// --- checks the schema cannot carry (mirrors of the server's model validators) -------------------
function eigenvaluesSymmetric3(m) {
  // Jacobi rotations on a symmetric 3×3 matrix.
  const a = m.map((r) => r.slice());
  for (let sweep = 0; sweep < 50; sweep++) {
    let off = 0;
    for (let p = 0; p < 3; p++) for (let q = p + 1; q < 3; q++) off += a[p][q] ** 2;
    if (off < 1e-30) break;
    for (let p = 0; p < 3; p++) {
      for (let q = p + 1; q < 3; q++) {
        if (Math.abs(a[p][q]) < 1e-300) continue;
        const theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
        const t = Math.sign(theta || 1) / (Math.abs(theta) + Math.sqrt(theta * theta + 1));
        const c = 1 / Math.sqrt(t * t + 1);
        const s = t * c;
        for (let k = 0; k < 3; k++) {
          const akp = a[k][p];
          const akq = a[k][q];
          a[k][p] = c * akp - s * akq;
          a[k][q] = s * akp + c * akq;
        }
        for (let k = 0; k < 3; k++) {
          const apk = a[p][k];
          const aqk = a[q][k];
          a[p][k] = c * apk - s * aqk;
          a[q][k] = s * apk + c * aqk;
        }
      }
    }
  }
  return [a[0][0], a[1][1], a[2][2]].sort((x, y) => x - y);
}

export function crossFieldChecks(doc) {
  const errors = [];
  const sat = getPath(doc, SAT) || {};
  const lab = getPath(doc, LAB) || {};
  const inertia = sat.inertia_kgm2;
  if (Array.isArray(inertia) && inertia.flat().every(Number.isFinite)) {
    const sym = [[0, 1], [0, 2], [1, 2]].every(([i, j]) => Math.abs(inertia[i][j] - inertia[j][i]) <= 1e-9 * Math.max(1e-15, Math.abs(inertia[i][j])));
    if (!sym) errors.push({ field: `${SAT}.inertia_kgm2`, message: "must be symmetric" });
    else {
      const e = eigenvaluesSymmetric3(inertia);
      if (e[0] <= 0) errors.push({ field: `${SAT}.inertia_kgm2`, message: `must be positive definite (principal moments ${e.map(fmtNumber).join(", ")})` });
      else if (e[0] + e[1] < e[2] * (1 - 1e-9)) {
        errors.push({ field: `${SAT}.inertia_kgm2`, message: `principal moments ${e.map(fmtNumber).join(", ")} violate the triangle inequality I1 + I2 ≥ I3 (no rigid body has them)` });
      }
    }
  }
  if (Number.isFinite(sat.altitude_km) && (sat.altitude_km < MIN_ALTITUDE_KM || sat.altitude_km > MAX_ALTITUDE_KM)) {
    errors.push({ field: `${SAT}.altitude_km`, message: `must be between ${MIN_ALTITUDE_KM} and ${MAX_ALTITUDE_KM} km (below ${MIN_ALTITUDE_KM} km the atmosphere allows no circular orbit)` });
  }
  for (const key of ["thrust_max_n", "torque_max_nm"]) {
    if (Array.isArray(sat[key]) && sat[key].some((v) => v < 0)) errors.push({ field: `${SAT}.${key}`, message: "must be non-negative on every axis" });
  }
  const lo = lab.volume_min_m;
  const hi = lab.volume_max_m;
  if (Array.isArray(lo) && Array.isArray(hi)) {
    if (lo.some((v, i) => !(hi[i] > v))) errors.push({ field: `${LAB}.volume_max_m`, message: "must exceed volume_min_m on every axis" });
    else if (Array.isArray(lab.hover_centre_m) && lab.hover_centre_m.some((c, i) => !(c > lo[i] && c < hi[i]))) {
      errors.push({ field: `${LAB}.hover_centre_m`, message: "must lie inside the flight volume" });
    }
  }
  if (Array.isArray(lab.lab_axes)) {
    const names = lab.lab_axes.map((a) => a.replace(/^[+-]/, ""));
    const perm = { radial: 0, along_track: 1, cross_track: 2 };
    const idx = names.map((n) => perm[n]);
    const signs = lab.lab_axes.map((a) => (a.startsWith("-") ? -1 : 1));
    const unique = new Set(idx).size === 3;
    const parity = unique ? ((idx[0] === 0 && idx[1] === 1) || (idx[0] === 1 && idx[1] === 2) || (idx[0] === 2 && idx[1] === 0) ? 1 : -1) : 0;
    if (!unique || parity * signs[0] * signs[1] * signs[2] !== 1) {
      errors.push({ field: `${LAB}.lab_axes`, message: "must name each LVLH axis once and form a right-handed frame" });
    }
  }
  const inertiaScale = doc.plant && doc.plant.inertia_scale;
  const scales = Array.isArray(inertiaScale) ? inertiaScale : [inertiaScale];
  if (inertiaScale != null && scales.some((v) => !(Number.isFinite(v) && v > 0 && v <= 10))) {
    errors.push({ field: "plant.inertia_scale", message: "inertia_scale must be in (0, 10]" });
  }
  const { physics_rate_hz: phys, control_rate_hz: ctrl, duration_s: dur } = doc;
  if ([phys, ctrl].every(Number.isFinite)) {
    if (ctrl > phys) errors.push({ field: "control_rate_hz", message: "must not exceed physics_rate_hz" });
    else if (Math.abs(phys / ctrl - Math.round(phys / ctrl)) > 1e-9 * (phys / ctrl)) {
      errors.push({ field: "control_rate_hz", message: `must divide physics_rate_hz (ratio ${fmtNumber(phys / ctrl)} is not whole)` });
    } else if (Number.isFinite(dur) && Math.floor(dur * ctrl + 1e-9) * Math.round(phys / ctrl) > MAX_STEPS) {
      errors.push({ field: "duration_s", message: `duration_s × physics_rate_hz exceeds the limit of ${MAX_STEPS} steps` });
    }
  }
  return errors;
}

// --- the page -------------------------------------------------------------------------------------
class App {
  constructor(health, presets, openapi) {
    this.health = health;
    this.presets = presets;
    this.openapi = openapi;
    this.controllers = controllerEntries(presets, openapi);
    this.mappingTimer = null;
    this.mappingAbort = null;
    this.mappingPromise = null;
    this.mapping = null; // the last MappingResult for the current form state
    this.mappingKey = null;
    this.autoDuration = true;

    const scenarioSchema = requestSchema(openapi, "/api/runs");
    this.form = new ScenarioForm({ schema: scenarioSchema, root: openapi, base: this.initialDocument() });
    this.form.extraChecks.push(crossFieldChecks);
    this.preview = new MappingPreview($("#mapping"));
    this.results = new ResultsView($("#tab-results"));
    this.live = new LivePanel($("#tab-live"), $("#live-link"));
    this.buildForm();
    this.form.load(this.form.base);
    this.updateVehicleFacts();

    const ctx = {
      presets,
      openapi,
      controllers: this.controllers,
      scenario: () => this.scenarioOrNull(),  // a promise: the mapping is settled first
      controllerFromForm: () => {
        const doc = this.form.read();
        if ("tilt_max_deg" in doc.controller) doc.controller.tilt_max_deg = getPath(doc, `${LAB}.emulation_tilt_limit_deg`);
        return doc.controller;
      },
      emulationSettings: (s) => {
        const out = emulationSettings(s);
        if ("tilt_max_deg" in out) out.tilt_max_deg = getPath(this.form.read(), `${LAB}.emulation_tilt_limit_deg`);
        return out;
      },
      showScenarioError: (field, message) => this.showErrors([{ field, message }]),
      lengthScale: () => (this.mapping ? this.mapping.length_scale : null),
      browserChecks: () => this.form.browserChecks,
    };
    this.compare = new ComparePanel($("#tab-compare"), ctx);
    this.batch = new BatchPanel($("#tab-batch"), ctx);

    this.form.onChange((path) => this.onFieldChange(path));
    $("#scenario-form").addEventListener("submit", (e) => {
      e.preventDefault();
      this.runEmulation();
    });
    $("#browser-checks").addEventListener("change", (e) => {
      this.form.browserChecks = e.target.checked;
      this.form.clearErrors();
      this.scheduleMapping(0);
    });
    $("#download-scenario").addEventListener("click", () => {
      const doc = this.buildScenario();
      saveBlob("scenario.json", new Blob([JSON.stringify(doc, null, 2)], { type: "application/json" }));
    });
    $("#load-scenario").addEventListener("change", (e) => this.loadFile(e.target.files[0]));
    for (const b of document.querySelectorAll(".tabs button")) b.addEventListener("click", () => this.selectTab(b.dataset.tab));
    this.live.refresh();
    this.scheduleMapping(0);
  }

  initialDocument() {
    const p = this.presets;
    const satName = "cubesat_3u" in p.satellites ? "cubesat_3u" : Object.keys(p.satellites)[0];
    const maneuver = p.maneuvers.circumnavigation ? "circumnavigation" : Object.keys(p.maneuvers)[0];
    const controller = this.controllerEntry("pd") || this.controllers.find((c) => c.emulates);
    const lab = schemaDefaults({ $ref: "#/components/schemas/LabSpec" }, this.openapi);
    return {
      name: "",
      vehicle: { preset: "os4" in p.vehicles ? "os4" : Object.keys(p.vehicles)[0] },
      plant: { mass_scale: 1, inertia_scale: 1, thrust_coefficient_scale: 1, drag_coefficient_scale: 1 },
      controller: emulationSettings(controller.defaults),
      reference: {
        type: "satellite",
        satellite: {
          name: satName, preset: satName, ...structuredClone(p.satellites[satName]),
          attitude: { yaw_deg: 0, pitch_deg: 0, roll_deg: 0 },
          maneuver: structuredClone(p.maneuvers[maneuver].defaults),
        },
        lab,
      },
      duration_s: lab.flight_time_budget_s,
      physics_rate_hz: 1000,
      control_rate_hz: 100,
      seed: 0,
    };
  }

  /** The controller row of `type` (from GET /api/presets), or undefined. */
  controllerEntry(type) {
    return this.controllers.find((c) => c.type === type);
  }

  section(id, path, title) {
    const box = $(id);
    this.form.section(path, box.closest(".form-section"));
    return box;
  }

  buildForm() {
    const f = this.form;
    const p = this.presets;
    // Satellite
    const sat = this.section("#satellite-fields", SAT);
    const satPresets = Object.keys(p.satellites).map((k) => ({ value: k, label: k.replace(/_/g, " ") }));
    f.select(sat, `${SAT}.preset`, [...satPresets, { value: null, label: "custom (give every field)" }], {
      label: "Preset", help: "Fills the fields below from the preset (sources in sim_core/satellite/presets.py)",
    });
    f.fields.get(`${SAT}.preset`).inputs[0].id = "satellite-preset";
    f.fields.get(`${SAT}.preset`).keepNull = true; // null means "no preset": it must reach the server
    f.number(sat, `${SAT}.mass_kg`, { label: "Mass M" });
    f.matrix3(sat, `${SAT}.inertia_kgm2`, { label: "Inertia (body axes)", unit: "kg·m²" });
    f.vector(sat, `${SAT}.thrust_max_n`, { label: "Max thrust per axis", names: ["body x", "body y", "body z"], unit: "N" });
    f.vector(sat, `${SAT}.torque_max_nm`, { label: "Max torque per axis", names: ["body x", "body y", "body z"], unit: "N·m" });
    f.number(sat, `${SAT}.altitude_km`, { label: "Orbit altitude", unit: "km" });
    f.number(sat, `${SAT}.duration_s`, { label: "Maneuver duration", nullable: true, placeholder: "one orbit", unit: "s" });
    const att = $("#attitude-fields");
    f.number(att, `${SAT}.attitude.yaw_deg`, { label: "Yaw (about radial)", unit: "deg" });
    f.number(att, `${SAT}.attitude.pitch_deg`, { label: "Pitch (about cross-track)", unit: "deg" });
    f.number(att, `${SAT}.attitude.roll_deg`, { label: "Roll (about along-track)", unit: "deg" });
    f.select($("#maneuver-type"), `${SAT}.maneuver.type`, Object.entries(p.maneuvers).map(([k, m]) => ({ value: k, label: k.replace(/_/g, " ") })), {
      label: "Maneuver",
    });
    f.fields.get(`${SAT}.maneuver.type`).inputs[0].id = "maneuver-select";
    this.buildManeuverFields(getPath(f.base, `${SAT}.maneuver.type`));

    // Lab
    const lab = this.section("#lab-fields", LAB);
    f.vector(lab, `${LAB}.volume_min_m`, { label: "Flight volume, lower corner" });
    f.vector(lab, `${LAB}.volume_max_m`, { label: "Flight volume, upper corner" });
    f.vector(lab, `${LAB}.hover_centre_m`, { label: "Hover centre", nullable: true, help: "Empty: the centre of the flight volume" });
    f.number(lab, `${LAB}.flight_time_budget_s`, { label: "Flight-time budget" });
    f.number(lab, `${LAB}.emulation_tilt_limit_deg`, { label: "Emulation tilt limit", help: "Roll/pitch limit while emulating; also the controller's tilt limit" });
    f.number(lab, `${LAB}.max_speed_m_s`, { label: "Max lab speed" });
    const adv = $("#lab-advanced");
    f.number(adv, `${LAB}.capability_margin`, { label: "Capability margin", unit: "share" });
    f.number(adv, `${LAB}.fill_fraction`, { label: "Fill fraction", unit: "share" });
    f.number(adv, `${LAB}.length_scale`, { label: "λ_L fixed", nullable: true, placeholder: "auto", unit: "lab m/m" });
    f.number(adv, `${LAB}.time_scale`, { label: "λ_T fixed", nullable: true, placeholder: "auto", unit: "lab s/s" });
    f.select(adv, `${LAB}.anchor`, [{ value: "maneuver_centre", label: "maneuver centre" }, { value: "target", label: "target" }], { label: "At hover centre" });
    const axes = ["radial", "along_track", "cross_track"];
    f.selects(adv, `${LAB}.lab_axes`, ["lab x", "lab y", "lab z"], [...axes, ...axes.map((a) => `-${a}`)], { label: "LVLH axis along" });

    // Vehicle and controller
    const veh = this.section("#vehicle-fields", "vehicle");
    f.select(veh, "vehicle.preset", Object.keys(p.vehicles).map((k) => ({ value: k })), { label: "Quadrotor preset" });
    const ctrlTypes = this.controllers.filter((c) => c.emulates).map((c) => ({ value: c.type, label: c.label }));
    f.select($("#controller-type"), "controller.type", ctrlTypes, { label: "Controller" });
    f.fields.get("controller.type").inputs[0].id = "controller-select";
    this.form.section("controller", $("#controller-fields").closest(".form-section"));
    this.buildControllerFields(getPath(f.base, "controller.type"));

    // Plant uncertainty
    const plant = this.section("#plant-fields", "plant");
    f.number(plant, "plant.mass_scale", { label: "Mass", unit: "×" });
    f.number(plant, "plant.inertia_scale", { label: "Inertia", unit: "×" });
    f.number(plant, "plant.thrust_coefficient_scale", { label: "Thrust coefficient b", unit: "×" });
    f.number(plant, "plant.drag_coefficient_scale", { label: "Drag coefficient d", unit: "×" });

    // Run
    const run = this.section("#run-fields", "(run)");
    f.text(run, "name", { label: "Run name", nullable: true });
    f.fields.get("name").inputs[0].placeholder = "auto";
    const auto = el("input", { type: "checkbox", id: "auto-duration" });
    auto.checked = true;
    run.append(el("div", { class: "field" }, el("label", { for: "auto-duration", text: "Lab duration from mapping" }), el("span", {}, auto, el("span", { class: "muted small", text: " λ_T × maneuver duration" })), el("span")));
    auto.addEventListener("change", () => {
      this.autoDuration = auto.checked;
      f.fields.get("duration_s").inputs[0].readOnly = auto.checked;
      if (auto.checked && this.mapping) f.write("duration_s", Number(this.mapping.lab.duration_s.toPrecision(10)));
    });
    f.number(run, "duration_s", { label: "Lab flight duration" });
    f.fields.get("duration_s").inputs[0].readOnly = true;
    f.number(run, "physics_rate_hz", { label: "Physics rate (RK4)" });
    f.number(run, "control_rate_hz", { label: "Control rate" });
    f.number(run, "seed", { label: "Seed", unit: "–" });
    run.append(el("p", { class: "facts muted", text: "The quadrotor starts on the scaled trajectory (position, velocity, the tilt and rotor speeds its initial acceleration needs)." }));
  }

  buildManeuverFields(type) {
    const box = $("#maneuver-fields");
    box.replaceChildren();
    this.form.dropFields(`${SAT}.maneuver`, { keep: [`${SAT}.maneuver.type`] });
    const m = this.presets.maneuvers[type];
    if (!m) return;
    const hint = el("p", { class: "facts muted", text: m.title });
    box.append(hint);
    this.form.fromSchema(box, `${SAT}.maneuver`, m.json_schema, { labels: { "offset_m.names": ["x radial", "y along", "z cross"] } });
  }

  buildControllerFields(type) {
    const box = $("#controller-fields");
    box.replaceChildren();
    this.form.dropFields("controller", { keep: ["controller.type"] });
    const c = this.controllerEntry(type);
    if (!c || !c.json_schema) return;
    box.append(el("p", { class: "facts muted", text: `${c.title} Tilt limit: the lab's emulation tilt limit.` }));
    this.form.fromSchema(box, "controller", c.json_schema, { exclude: ["type", "tilt_max_deg"] });
  }

  updateVehicleFacts() {
    const name = getPath(this.form.read({ raw: true }), "vehicle.preset");
    const v = this.presets.vehicles[name];
    if (!v) return;
    const d = v.derived || {};
    $("#vehicle-facts").textContent = `m = ${fmtNumber(v.mass_kg)} kg · arm ${fmtNumber(v.arm_length_m)} m · Ω max ${fmtNumber(v.rotor_speed_max_rad_s)} rad/s · hover Ω ${fmtNumber(d.hover_rotor_speed_rad_s)} rad/s · U1 max ${fmtNumber(d.thrust_max_n)} N · thrust/weight ${fmtNumber(d.thrust_to_weight)}`;
  }

  onFieldChange(path) {
    const f = this.form;
    if (path === `${SAT}.preset`) {
      const name = f.read({ raw: true }).reference.satellite.preset;
      const preset = this.presets.satellites[name];
      if (preset) {
        for (const [k, v] of Object.entries(preset)) f.write(`${SAT}.${k}`, structuredClone(v));
        f.write(`${SAT}.name`, name);
        for (const k of Object.keys(preset)) {
          const field = f.fields.get(`${SAT}.${k}`);
          if (field) f.setError(field, null);
        }
      }
    } else if (path === `${SAT}.maneuver.type`) {
      // Keep every other field as typed; the new maneuver starts from its defaults.
      const doc = f.read({ raw: true });
      const type = doc.reference.satellite.maneuver.type;
      setPath(doc, `${SAT}.maneuver`, structuredClone(this.presets.maneuvers[type].defaults));
      f.base = doc;
      this.buildManeuverFields(type);
      f.load(doc);
    } else if (path === "controller.type") {
      const doc = f.read({ raw: true });
      const type = doc.controller.type;
      const c = this.controllerEntry(type);
      setPath(doc, "controller", emulationSettings(c ? c.defaults : { type }));
      f.base = doc;
      this.buildControllerFields(type);
      f.load(doc);
    } else if (path === "vehicle.preset") {
      this.updateVehicleFacts();
    }
    if (path.startsWith("reference.") || path.startsWith("vehicle.")) this.scheduleMapping();
  }

  // --- mapping preview ------------------------------------------------------------------------------
  mappingRequest() {
    const doc = this.form.read();
    return { satellite: doc.reference.satellite, lab: doc.reference.lab, vehicle: doc.vehicle };
  }

  scheduleMapping(delay = MAPPING_DEBOUNCE_MS) {
    clearTimeout(this.mappingTimer);
    this.preview.busy("typing…");
    this.mappingTimer = setTimeout(() => {
      this.mappingPromise = this.updateMapping();
    }, delay);
  }

  /** Settle the mapping for the current fields (flushes a pending debounce). */
  async mappingNow() {
    const key = JSON.stringify(this.mappingRequest());
    if (this.mappingKey === key && this.mapping) return this.mapping;
    clearTimeout(this.mappingTimer);
    this.mappingPromise = this.updateMapping();
    return this.mappingPromise;
  }

  async updateMapping() {
    const request = this.mappingRequest();
    const key = JSON.stringify(request);
    if (this.form.browserChecks) {
      const bad = [...this.form.fields.values()].filter((fl) => (fl.path.startsWith("reference.") || fl.path.startsWith("vehicle.")) && fl.row.isConnected && this.form.checkField(fl));
      const cross = crossFieldChecks(this.form.read()).filter((e) => e.field.startsWith("reference."));
      for (const e of cross) this.form.showError(e.field, e.message, "browser");
      if (bad.length || cross.length) {
        this.mapping = null;
        this.mappingKey = null;
        this.preview.failed("Fix the fields marked in red to see the mapping.");
        return null;
      }
    }
    if (this.mappingAbort) this.mappingAbort.abort();
    const abort = new AbortController();
    this.mappingAbort = abort;
    this.preview.busy("mapping…");
    try {
      const result = await api.post("/api/mapping", request, { signal: abort.signal });
      if (abort.signal.aborted) return null;
      this.clearServerErrors(["reference.", "vehicle."]);
      this.mapping = result;
      this.mappingKey = key;
      this.preview.show(result, request.lab);
      if (this.autoDuration) this.form.write("duration_s", Number(result.lab.duration_s.toPrecision(10)));
      return result;
    } catch (err) {
      if (err.name === "AbortError") return null;
      this.mapping = null;
      this.mappingKey = null;
      if (err instanceof ApiError && err.errors.length) {
        this.clearServerErrors(["reference.", "vehicle."]);
        this.showErrors(err.errors.map((e) => ({ field: e.field.replace(/^(satellite|lab)\b/, "reference.$1"), message: e.message })));
        this.preview.failed(`The server refused the mapping: ${err.errors.length} field${err.errors.length === 1 ? "" : "s"} marked in red.`);
      } else {
        this.preview.failed(`Mapping failed: ${err.message}`);
      }
      return null;
    }
  }

  clearServerErrors(prefixes) {
    for (const fl of this.form.fields.values()) {
      if (fl.err.dataset.source === "server" && prefixes.some((p) => fl.path.startsWith(p))) this.form.setError(fl, null);
    }
    for (const [path, s] of this.form.sections) if (prefixes.some((p) => `${path}.`.startsWith(p))) s.box.replaceChildren();
  }

  /** Show server (or browser) errors next to their fields; those no field claims go in the form's box. */
  showErrors(errors) {
    const box = $("#form-errors");
    let unplaced = 0;
    for (const e of errors) {
      if (!this.form.showError(e.field, e.message, "server")) {
        box.append(el("div", { text: `${e.field}: ${e.message}` }));
        unplaced += 1;
      }
    }
    return errors.length - unplaced;
  }

  // --- the scenario ---------------------------------------------------------------------------------
  buildScenario(mapping = this.mapping) {
    const doc = this.form.read();
    const vehicle = this.presets.vehicles[doc.vehicle.preset];
    completeScenario(doc, mapping, vehicle, { autoDuration: this.autoDuration });
    if (!doc.name) {
      const sat = doc.reference.satellite;
      doc.name = `${sat.preset || sat.name || "satellite"} ${sat.maneuver.type.replace(/_/g, " ")} · ${doc.controller.type}`;
    }
    return doc;
  }

  /** The scenario (its mapping settled first) when the form passes the browser checks (those being on), else null. */
  async scenarioOrNull() {
    if (this.form.browserChecks && this.form.validate().length) return null;
    return this.buildScenario(await this.mappingNow());
  }

  async runEmulation() {
    const button = $("#run-button");
    this.form.clearErrors();
    $("#form-errors").replaceChildren();
    pageError("");
    if (this.form.browserChecks) {
      const errors = this.form.validate();
      if (errors.length) {
        this.results.failed(`Not sent: ${errors.length} field${errors.length === 1 ? "" : "s"} to fix (marked in red).`);
        this.selectTab("results");
        return;
      }
    }
    button.disabled = true;
    this.selectTab("results");
    this.results.busy("mapping…");
    try {
      const mapping = await this.mappingNow();
      const scenario = this.buildScenario(mapping);
      this.results.busy("simulating…");
      const run = await api.post("/api/runs", scenario);
      this.results.busy("loading the series…");
      const series = await api.get(`/api/runs/${run.id}/series`);
      this.results.show(run, series, mapping, this.presets.vehicles[scenario.vehicle.preset]);
    } catch (err) {
      if (err instanceof ApiError && err.errors.length) {
        const placed = this.showErrors(err.errors);
        const n = err.errors.length;
        this.results.failed(`The server refused the run (${err.status}): ${n} error${n === 1 ? "" : "s"}`
          + `${placed ? `, ${placed} marked in red next to ${placed === 1 ? "its field" : "their fields"}` : ""}`
          + `${placed < n ? "; the others are listed under the form" : ""}.`);
      } else {
        this.results.failed(`Run failed: ${err.message}`);
      }
    } finally {
      button.disabled = false;
    }
  }

  /**
   * The form's document for a loaded file: a scenario whose reference is a satellite, or a mapping
   * request ({satellite, lab, vehicle}: the format of examples/satellite/*.json). Fields the file
   * leaves out come from the satellite preset it names, the maneuver's and controller's defaults
   * and the form's defaults, so every field shows a value.
   */
  documentFromFile(data) {
    if (!data || typeof data !== "object" || Array.isArray(data)) throw new Error("the file must hold a JSON object");
    const mappingFormat = !("reference" in data) && ("satellite" in data || "lab" in data);
    let doc = data;
    if (mappingFormat) {
      const { satellite = {}, lab = {}, vehicle, ...rest } = data;
      const extra = Object.keys(rest);
      if (extra.length) throw new Error(`a mapping request has only satellite, lab and vehicle; not ${extra.join(", ")}`);
      doc = { reference: { type: "satellite", satellite, lab } };
      if (vehicle !== undefined) doc.vehicle = vehicle;
    } else if (getPath(data, "reference.type") !== "satellite") {
      const type = getPath(data, "reference.type") || "(none)";
      throw new Error(`this form edits satellite emulations (reference.type "satellite", or a mapping request {satellite, lab, vehicle}); this scenario's reference is "${type}": run it with \`quadsat simulate\` or POST /api/runs`);
    }
    const base = this.initialDocument();
    const ref = doc.reference || {};
    const sat = ref.satellite || {};
    const preset = sat.preset != null ? this.presets.satellites[sat.preset] : null;
    if (sat.preset != null && !preset) throw new Error(`unknown satellite preset "${sat.preset}"; known: ${Object.keys(this.presets.satellites).join(", ")}`);
    const maneuverType = (sat.maneuver && sat.maneuver.type) || getPath(base, `${SAT}.maneuver.type`);
    const maneuver = this.presets.maneuvers[maneuverType];
    if (!maneuver) throw new Error(`unknown maneuver "${maneuverType}"; known: ${Object.keys(this.presets.maneuvers).join(", ")}`);
    const baseSat = base.reference.satellite;
    const satellite = {
      ...baseSat, ...(preset ? structuredClone(preset) : {}), name: sat.name || sat.preset || baseSat.name, ...sat,
      attitude: { ...baseSat.attitude, ...(sat.attitude || {}) },
      maneuver: { ...structuredClone(maneuver.defaults || {}), ...(sat.maneuver || {}) },
    };
    const vehicle = typeof doc.vehicle === "string" ? { preset: doc.vehicle } : { ...base.vehicle, ...(doc.vehicle || {}) };
    const controllerType = (doc.controller && doc.controller.type) || base.controller.type;
    const entry = this.controllerEntry(controllerType);
    if (!entry) throw new Error(`unknown controller "${controllerType}"`);
    const controller = { ...emulationSettings(entry.defaults), ...(doc.controller || {}) };
    return {
      ...base, ...doc, vehicle, controller,
      plant: { ...base.plant, ...(doc.plant || {}) },
      reference: { ...ref, type: "satellite", satellite, lab: { ...base.reference.lab, ...(ref.lab || {}) } },
    };
  }

  /** Put `doc` in the form: rebuild the maneuver's and controller's fields for its types, then fill them. */
  loadDocument(doc) {
    this.form.base = structuredClone(doc);
    this.buildManeuverFields(getPath(doc, `${SAT}.maneuver.type`));
    this.buildControllerFields(getPath(doc, "controller.type"));
    this.form.load(doc);
    this.form.clearErrors();
    this.updateVehicleFacts();
    this.scheduleMapping(0);
  }

  async loadFile(file) {
    if (!file) return;
    try {
      const doc = this.documentFromFile(JSON.parse(await file.text()));
      this.loadDocument(doc);
      pageError("");
    } catch (err) {
      pageError(`Cannot load ${file.name}: ${err.message}`);
    } finally {
      $("#load-scenario").value = "";
    }
  }

  selectTab(name) {
    for (const b of document.querySelectorAll(".tabs button")) b.setAttribute("aria-selected", String(b.dataset.tab === name));
    for (const t of document.querySelectorAll(".tab")) t.classList.toggle("hidden", t.id !== `tab-${name}`);
  }
}

async function boot() {
  const status = $("#server-status");
  let health;
  try {
    health = await api.get("/api/health");
  } catch (err) {
    status.textContent = "server unreachable";
    status.className = "badge bad";
    pageError(`Cannot reach the quadsat server: ${err.message}`);
    return;
  }
  status.textContent = `server ${health.version} · ${health.executor} executor · ${health.database}`;
  status.className = "badge ok";
  try {
    const [presets, openapi] = await Promise.all([api.get("/api/presets"), api.get("/openapi.json")]);
    window.quadsat = new App(health, presets, openapi);
    document.body.dataset.ready = "true";
  } catch (err) {
    if (err instanceof ApiError && err.status === 401) {
      askToken();
      return;
    }
    pageError(`Cannot load the presets: ${err.message}`);
  }
}

function askToken() {
  const box = $("#page-error");
  box.classList.remove("hidden");
  box.replaceChildren(
    el("span", { text: "This server needs an API token: " }),
    el("input", { type: "password", id: "token-input", "aria-label": "API token" }),
    el("button", { type: "button", id: "token-button", text: "Use" }),
  );
  $("#token-button").addEventListener("click", () => {
    setToken($("#token-input").value.trim());
    box.classList.add("hidden");
    boot();
  });
}

boot();
