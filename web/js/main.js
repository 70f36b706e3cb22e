// quadsat page: builds the satellite-emulation form from the server's presets and schemas, keeps
// the mapping preview and the server's verdict on every field current as the user types
// (POST /api/mapping and POST /api/scenarios/validate, debounced), runs emulations, comparisons and
// batches. The page has no copy of the server's checks: every message next to a field is the
// server's, and the scenario it flies is the one the validation route completed.

import { api, ApiError, onReachability, setToken } from "./api.js";
import { BatchPanel } from "./batch.js";
import { TuningPanel } from "./tuning.js";
import { controllerEntries } from "./controllers.js";
import { ComparePanel } from "./compare.js";
import { el, getPath, ScenarioForm, setPath } from "./form.js";
import { HistoryPanel } from "./history.js";
import { LivePanel } from "./live.js";
import { MappingPreview } from "./mapping.js";
import { MemberList, memberTitle } from "./members.js";
import { fmtNumber } from "./plots.js";
import { resolve } from "./schema.js";
import { ResultsView, saveBlob } from "./results.js";

const SAT = "reference.satellite";
const LAB = "reference.lab";
const MAPPING_DEBOUNCE_MS = 350;
const STORED_FORM_KEY = "quadsat.form"; // localStorage: the form as last checked by the server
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
    this.validationTimer = null;
    this.validationAbort = null;
    this.validation = null; // {key, scenario | null, errors} for the last document the server checked
    this.validationPending = null; // {key, promise}
    // The formation's members: [{satellite, vehicle}]; the satellite fields edit members[active]
    // (whose `satellite` is the form's until another member is chosen). One member: today's form.
    this.members = [{ satellite: null, vehicle: null }];
    this.active = 0;

    const scenarioSchema = requestSchema(openapi, "/api/runs");
    this.form = new ScenarioForm({ schema: scenarioSchema, root: openapi, base: this.initialDocument() });
    this.preview = new MappingPreview($("#mapping"));
    this.results = new ResultsView($("#tab-results"));
    this.results.onOpenRun = (id) => this.openRun(id);
    this.live = new LivePanel($("#tab-live"), $("#live-link"));
    this.buildForm();
    this.form.load(this.form.base);
    this.updateVehicleFacts();
    this.memberList = new MemberList($("#member-list"), $("#member-editing"), {
      presets,
      onSelect: (k) => this.selectMember(k),
      onAdd: () => this.addMember(),
      onRemove: (k) => this.removeMember(k),
      onPreset: (k, name) => this.memberPreset(k, name),
      onManeuver: (k, type) => this.memberManeuver(k, type),
      onVehicle: (k, name) => this.memberVehicle(k, name),
    });
    this.renderMembers();

    const ctx = {
      presets,
      openapi,
      controllers: this.controllers,
      scenario: () => this.validatedScenario(), // a promise: the completed scenario, or null (errors shown)
      controllerFromForm: () => this.form.read().controller,
      // The controller as the emulation flies it (tilt limit from the lab …), completed by the server.
      completeController: (controller) => this.completeController(controller),
      showScenarioError: (field, message) => this.showErrors([{ field, message }]),
      lengthScale: () => (this.mapping ? this.mapping.length_scale : null),
      // A formation's Monte Carlo body (every member flown in every draw), null for one satellite.
      formationBatch: () => (this.isFormation ? this.formationBatchBody() : null),
      memberCount: () => this.members.length,
      separationLimit: () => (this.mapping && Number.isFinite(this.mapping.min_separation_m) ? this.mapping.min_separation_m : null),
    };
    this.compare = new ComparePanel($("#tab-compare"), ctx);
    this.history = new HistoryPanel($("#tab-history"), { openRun: (id) => this.openRun(id) });
    this.batch = new BatchPanel($("#tab-batch"), ctx);
    this.tuning = new TuningPanel($("#tab-tuning"), {
      ...ctx, loadScenario: (doc) => this.loadDocument(doc), openRun: (id) => this.openRun(id) });

    this.form.onChange((path) => this.onFieldChange(path));
    $("#scenario-form").addEventListener("submit", (e) => {
      e.preventDefault();
      this.runEmulation();
    });
    $("#download-scenario").addEventListener("click", async () => {
      const doc = (await this.validatedScenario()) || this.requestDocument();
      saveBlob("scenario.json", new Blob([JSON.stringify(doc, null, 2)], { type: "application/json" }));
    });
    $("#load-scenario").addEventListener("change", (e) => this.loadFile(e.target.files[0]));
    const tabs = [...document.querySelectorAll(".tabs [role=tab]")];
    for (const b of tabs) {
      b.addEventListener("click", () => this.selectTab(b.dataset.tab));
      // The tab list's keys: arrows move between tabs, Home / End to the first / last.
      b.addEventListener("keydown", (e) => {
        const i = tabs.indexOf(b);
        const to = { ArrowRight: i + 1, ArrowLeft: i - 1, Home: 0, End: tabs.length - 1 }[e.key];
        if (to === undefined) return;
        e.preventDefault();
        const next = tabs[(to + tabs.length) % tabs.length];
        this.selectTab(next.dataset.tab);
        next.focus();
      });
    }
    this.live.refresh();
    this.restoreForm();
    // Asked now, not on a timer: the server computes the first preview while the browser lays out the form.
    this.mappingNow();
    this.validateNow();
    const linked = /^#run=([0-9a-f]+)$/.exec(window.location.hash);
    if (linked) this.openRun(linked[1]);
  }

  /** The form as the user left it (local storage), when there is one the page can still read. */
  restoreForm() {
    let saved = null;
    try {
      saved = JSON.parse(localStorage.getItem(STORED_FORM_KEY) || "null");
    } catch (_) {
      saved = null;
    }
    if (!saved) return;
    try {
      const doc = this.documentFromFile(saved.document);
      if (saved.autoDuration === false) {
        this.autoDuration = false;
        $("#auto-duration").checked = false;
        this.form.fields.get("duration_s").inputs[0].readOnly = false;
      }
      if (saved.formation && Array.isArray(saved.formation.members) && saved.formation.members.length > 1) {
        doc.formation = saved.formation;
      }
      this.loadDocument(doc);
    } catch (_) {
      localStorage.removeItem(STORED_FORM_KEY); // from an older page or server: start from the defaults
    }
  }

  saveForm(doc) {
    try {
      const formation = this.isFormation ? this.formationState() : undefined;
      localStorage.setItem(STORED_FORM_KEY, JSON.stringify({ document: doc, autoDuration: this.autoDuration, formation }));
    } catch (_) {
      /* storage full or disabled: the form just is not restored */
    }
  }

  /** Show a stored run in the results tab (its mapping recomputed for the orbit plots); the URL links to it. */
  async openRun(id) {
    this.selectTab("results");
    this.results.busy(`loading run ${id}…`);
    try {
      const run = await api.get(`/api/runs/${id}`);
      if (run.kind === "formation") {
        await this.showFormationRun(run, null);
        return;
      }
      const series = await api.get(`/api/runs/${id}/series`);
      const ref = run.scenario.reference;
      const mapping = ref && ref.type === "satellite"
        ? await api.post("/api/mapping", { satellite: ref.satellite, lab: ref.lab, vehicle: run.scenario.vehicle }).catch(() => null)
        : null;
      this.results.show(run, series, mapping, this.presets.vehicles[run.scenario.vehicle.preset]);
      window.history.replaceState(null, "", `#run=${id}`);
    } catch (err) {
      this.results.failed(`Cannot open run ${id}: ${err.message}`);
    }
  }

  initialDocument() {
    const p = this.presets;
    const satName = "cubesat_3u" in p.satellites ? "cubesat_3u" : Object.keys(p.satellites)[0];
    const maneuver = p.maneuvers.circumnavigation ? "circumnavigation" : Object.keys(p.maneuvers)[0];
    // The paper's integral LQR (z integral) is the default emulation controller, as on the command line.
    const controller = this.controllerEntry("integral_lqr") || this.controllers.find((c) => c.emulates);
    const lab = schemaDefaults({ $ref: "#/components/schemas/LabSpec" }, this.openapi);
    return {
      name: "",
      vehicle: { preset: "os4" in p.vehicles ? "os4" : Object.keys(p.vehicles)[0] },
      plant: { mass_scale: 1, inertia_scale: 1, thrust_coefficient_scale: 1, drag_coefficient_scale: 1 },
      controller: this.emulationDefaults(controller),
      reference: {
        type: "satellite",
        satellite: {
          ...schemaDefaults({ $ref: "#/components/schemas/SatelliteSpec" }, this.openapi),
          name: satName, preset: satName, ...structuredClone(p.satellites[satName]),
          attitude: { yaw_deg: 0, pitch_deg: 0, roll_deg: 0 },
          maneuver: structuredClone(p.maneuvers[maneuver].defaults),
        },
        lab,
        satellite_controller: schemaDefaults({ $ref: "#/components/schemas/SatelliteControllerSettings" }, this.openapi),
      },
      duration_s: lab.flight_time_budget_s,
      physics_rate_hz: 1000,
      control_rate_hz: 100,
      seed: 0,
    };
  }

  /**
   * A controller's defaults as an emulation flies them: every feed-forward switch the registry names
   * on (the reference acceleration is the satellite's thrust), as the server completes them.
   */
  emulationDefaults(entry) {
    const settings = structuredClone(entry.defaults);
    for (const name of entry.feedforwardFields || []) settings[name] = true;
    return settings;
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
      label: "Preset", id: "satellite-preset", help: "Fills the fields below from the preset (sources in sim_core/satellite/presets.py)",
    });
    f.fields.get(`${SAT}.preset`).keepNull = true; // null means "no preset": it must reach the server
    f.number(sat, `${SAT}.mass_kg`, { label: "Mass M" });
    f.matrix3(sat, `${SAT}.inertia_kgm2`, { label: "Inertia (body axes)", unit: "kg·m²" });
    f.vector(sat, `${SAT}.thrust_max_n`, { label: "Max thrust per axis", names: ["body x", "body y", "body z"], unit: "N" });
    f.vector(sat, `${SAT}.torque_max_nm`, { label: "Max torque per axis", names: ["body x", "body y", "body z"], unit: "N·m" });
    f.number(sat, `${SAT}.altitude_km`, { label: "Orbit altitude", unit: "km" });
    f.number(sat, `${SAT}.duration_s`, { label: "Maneuver duration", nullable: true, placeholder: "one orbit", unit: "s" });
    f.number(sat, `${SAT}.isp_s`, { label: "Specific impulse", unit: "s", help: "For the propellant the flown Δv costs (rocket equation)" });
    const att = $("#attitude-fields");
    f.number(att, `${SAT}.attitude.yaw_deg`, { label: "Yaw (about radial)", unit: "deg" });
    f.number(att, `${SAT}.attitude.pitch_deg`, { label: "Pitch (about cross-track)", unit: "deg" });
    f.number(att, `${SAT}.attitude.roll_deg`, { label: "Roll (about along-track)", unit: "deg" });
    f.select($("#maneuver-type"), `${SAT}.maneuver.type`, Object.entries(p.maneuvers).map(([k, m]) => ({ value: k, label: k.replace(/_/g, " ") })), {
      label: "Maneuver", id: "maneuver-select",
    });
    this.buildManeuverFields(getPath(f.base, `${SAT}.maneuver.type`));

    // Satellite GNC (in-the-loop emulation)
    const GNC = "reference.satellite_controller";
    const gnc = this.section("#gnc-fields", GNC);
    f.checkbox(gnc, `${GNC}.feedback`, { label: "Feedback", help: "LQR on the CW model from the satellite's thrust limit (Bryson); off: the planned thrust open loop" });
    f.number(gnc, `${GNC}.position_error_max_m`, { label: "Bryson position error", nullable: true, placeholder: "tolerance × size", unit: "m", help: "Orbit metres" });
    f.number(gnc, `${GNC}.velocity_error_max_m_s`, { label: "Bryson velocity error", nullable: true, placeholder: "√(a_max x_max)", unit: "m/s" });
    f.checkbox(gnc, `${GNC}.attitude_control`, { label: "Heading with torque authority", help: "Slew the held heading with the satellite's τ_max/I (off: the quadrotor holds it directly)" });

    // Lab
    const lab = this.section("#lab-fields", LAB);
    f.select(lab, `${LAB}.emulation_mode`, [
      { value: "in_the_loop", label: "satellite in the loop" }, { value: "replay", label: "replay the scaled plan" },
    ], { label: "Emulation mode", id: "emulation-mode-select", help: "In the loop: the satellite's mass, thrust and torque limits act; replay: the quadrotor tracks the plan" });
    f.number(lab, `${LAB}.fidelity_tolerance_percent`, { label: "Fidelity tolerance", unit: "%", help: "Largest mapped-back error (of the maneuver size) called faithful" });
    f.vector(lab, `${LAB}.volume_min_m`, { label: "Flight volume, lower corner" });
    f.vector(lab, `${LAB}.volume_max_m`, { label: "Flight volume, upper corner" });
    f.vector(lab, `${LAB}.hover_centre_m`, { label: "Hover centre", nullable: true, help: "Empty: the centre of the flight volume" });
    f.number(lab, `${LAB}.flight_time_budget_s`, { label: "Flight-time budget" });
    f.number(lab, `${LAB}.emulation_tilt_limit_deg`, { label: "Emulation tilt limit", help: "Roll/pitch limit while emulating; also the controller's tilt limit" });
    f.number(lab, `${LAB}.max_speed_m_s`, { label: "Max lab speed" });
    const adv = $("#lab-advanced");
    f.number(adv, `${LAB}.capability_margin`, { label: "Capability margin", unit: "–" });
    f.number(adv, `${LAB}.fill_fraction`, { label: "Fill fraction", unit: "–" });
    f.number(adv, `${LAB}.length_scale`, { label: "λ_L fixed", nullable: true, placeholder: "auto", unit: "lab m/m" });
    f.number(adv, `${LAB}.time_scale`, { label: "λ_T fixed", nullable: true, placeholder: "auto", unit: "lab s/s" });
    f.select(adv, `${LAB}.anchor`, [{ value: "maneuver_centre", label: "maneuver centre" }, { value: "target", label: "target" }], { label: "At hover centre" });
    const axes = ["radial", "along_track", "cross_track"];
    f.selects(adv, `${LAB}.lab_axes`, ["lab x", "lab y", "lab z"], [...axes, ...axes.map((a) => `-${a}`)], { label: "LVLH axis along" });

    // Vehicle and controller
    const veh = this.section("#vehicle-fields", "vehicle");
    f.select(veh, "vehicle.preset", Object.keys(p.vehicles).map((k) => ({ value: k })), { label: "Quadrotor preset" });
    const ctrlTypes = this.controllers.filter((c) => c.emulates).map((c) => ({ value: c.type, label: c.label }));
    f.select($("#controller-type"), "controller.type", ctrlTypes, { label: "Controller", id: "controller-select" });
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
      this.scheduleValidation(0);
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
    const hint = el("p", { class: "facts muted", text: String(m.title).replace(/``/g, "") }); // reST code marks are no text
    box.append(hint);
    this.form.fromSchema(box, `${SAT}.maneuver`, m.json_schema, { labels: { "offset_m.names": ["x radial", "y along", "z cross"] } });
  }

  buildControllerFields(type) {
    const box = $("#controller-fields");
    box.replaceChildren();
    this.form.dropFields("controller", { keep: ["controller.type"] });
    const c = this.controllerEntry(type);
    if (!c || !c.json_schema) return;
    const fixed = c.feedforwardFields || [];
    box.append(el("p", { class: "facts muted", text: `${c.title} Tilt limit: the lab's emulation tilt limit.${fixed.length ? " Feed-forward: always on while emulating (the satellite's thrust reaches the quadrotor as the reference acceleration)." : ""}` }));
    this.form.fromSchema(box, "controller", c.json_schema, { exclude: ["type", "tilt_max_deg", "zeta_max", "u_max", "integral_max"] });
    // The emulation turns these on whatever the settings say (registry.emulation_settings): show what flies.
    for (const name of fixed) {
      const field = this.form.fields.get(`controller.${name}`);
      if (!field) continue;
      field.inputs[0].disabled = true;
      field.row.title = "On while emulating a satellite: the emulation feeds the reference's motion forward";
    }
    this.buildBrysonFields(box, c);
  }

  /**
   * The Bryson maxima of an LQR design (zeta_max per state, u_max per input, integral_max per
   * integrated axis) as optional numbers: empty keeps the design's default for that entry.
   */
  buildBrysonFields(box, c) {
    const props = (resolve(c.json_schema, this.openapi) || {}).properties || {};
    const groups = [
      ["zeta_max", "Bryson state maxima", [["q1", "q1 roll (quaternion)", "–"], ["q2", "q2 pitch (quaternion)", "–"], ["q3", "q3 yaw (quaternion)", "–"],
        ["P", "P roll rate", "rad/s"], ["Q", "Q pitch rate", "rad/s"], ["R", "R yaw rate", "rad/s"],
        ["x", "x position", "m"], ["y", "y position", "m"], ["z", "z position", "m"],
        ["U", "U velocity x", "m/s"], ["V", "V velocity y", "m/s"], ["W", "W velocity z", "m/s"]]],
      ["u_max", "Bryson input maxima", [["U1", "U1 thrust", "N"], ["U2", "U2 roll torque", "N·m"], ["U3", "U3 pitch torque", "N·m"], ["U4", "U4 yaw torque", "N·m"]]],
      ["integral_max", "Bryson integral maxima", [["x", "∫x", "m·s"], ["y", "∫y", "m·s"], ["z", "∫z", "m·s"], ["yaw", "∫yaw", "rad·s"]]],
    ];
    for (const [name, title, keys] of groups) {
      if (!(name in props)) continue;
      const details = el("details", { class: "bryson", "data-group": name }, el("summary", { text: `${title} (empty: the design's default)` }));
      const inner = el("div", { class: "fields" });
      details.append(inner);
      box.append(details);
      for (const [key, label, unit] of keys) {
        const field = this.form.number(inner, `controller.${name}.${key}`, { label, unit, nullable: true, placeholder: "default" });
        field.dropEmptyParent = `controller.${name}`;
      }
    }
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
      setPath(doc, "controller", c ? this.emulationDefaults(c) : { type });
      f.base = doc;
      this.buildControllerFields(type);
      f.load(doc);
    } else if (path === "vehicle.preset") {
      this.updateVehicleFacts();
    }
    // A formation flies around one reference orbit for one maneuver duration: what the fields set
    // for the member they edit, every member gets.
    if (this.isFormation && (path === `${SAT}.altitude_km` || path === `${SAT}.duration_s`)) {
      const value = getPath(f.read({ raw: true }), path);
      const key = path.split(".").pop();
      for (const m of this.members) if (m.satellite) m.satellite[key] = value;
    }
    if (path === `${SAT}.preset` || path === `${SAT}.maneuver.type` || path === "vehicle.preset") this.renderMembers();
    if (path.startsWith("reference.") || path.startsWith("vehicle.")) this.scheduleMapping();
    this.scheduleValidation();
  }

  // --- the formation's members ------------------------------------------------------------------------
  get isFormation() {
    return this.members.length > 1;
  }

  /** Keep the satellite the fields show as the active member's. */
  syncActive() {
    this.members[this.active].satellite = structuredClone(this.form.read().reference.satellite);
  }

  /** The members with the active one as the fields have it now (copies). */
  memberSatellites() {
    const current = this.form.read().reference.satellite;
    return this.members.map((m, k) => structuredClone(k === this.active ? current : m.satellite));
  }

  renderMembers() {
    const doc = this.form.read({ raw: true });
    const shown = this.members.map((m, k) => ({ ...m, satellite: k === this.active ? doc.reference.satellite : m.satellite }));
    this.memberList.render(shown, this.active, getPath(doc, "vehicle.preset"));
    if (this.batch) this.batch.showMode(); // the Monte Carlo tab says whether its draws fly a formation
  }

  /** Show member `k`'s satellite in the fields (the one shown so far is kept in the list). */
  selectMember(k) {
    if (k === this.active || k < 0 || k >= this.members.length) return;
    this.syncActive();
    this.active = k;
    const doc = this.form.read({ raw: true });
    doc.reference.satellite = structuredClone(this.members[k].satellite);
    this.loadDocument(doc, { keepMembers: true });
  }

  /** Add a satellite: the shown one's bus on the same orbit, holding station (the target) by default. */
  addMember() {
    if (this.members.length >= 8) return;
    this.syncActive();
    const sat = structuredClone(this.members[this.active].satellite);
    const type = this.presets.maneuvers.station_keeping ? "station_keeping" : sat.maneuver.type;
    sat.maneuver = structuredClone(this.presets.maneuvers[type].defaults);
    sat.name = sat.preset || "satellite"; // not the shown member's description of its own maneuver
    this.members.push({ satellite: sat, vehicle: null });
    this.selectMember(this.members.length - 1);
  }

  removeMember(k) {
    if (this.members.length < 2) return;
    this.syncActive();
    this.members.splice(k, 1);
    const next = k < this.active ? this.active - 1 : Math.min(this.active, this.members.length - 1);
    const reload = k === this.active;
    this.active = next;
    if (reload) {
      const doc = this.form.read({ raw: true });
      doc.reference.satellite = structuredClone(this.members[next].satellite);
      this.loadDocument(doc, { keepMembers: true });
    } else {
      this.renderMembers();
      this.scheduleMapping(0);
      this.scheduleValidation(0);
    }
  }

  /** A member's preset chosen in the list: the active member's through its field, another's in the list. */
  memberPreset(k, name) {
    if (k === this.active) {
      this.form.write(`${SAT}.preset`, name);
      this.onFieldChange(`${SAT}.preset`);
      return;
    }
    const m = this.members[k];
    const preset = name ? this.presets.satellites[name] : null;
    m.satellite = { ...m.satellite, ...(preset ? structuredClone(preset) : {}), preset: name };
    if (name) m.satellite.name = name;
    this.renderMembers();
    this.scheduleMapping(0);
  }

  memberManeuver(k, type) {
    if (k === this.active) {
      this.form.write(`${SAT}.maneuver.type`, type);
      this.onFieldChange(`${SAT}.maneuver.type`);
      return;
    }
    this.members[k].satellite.maneuver = structuredClone(this.presets.maneuvers[type].defaults);
    this.renderMembers();
    this.scheduleMapping(0);
  }

  memberVehicle(k, name) {
    const m = this.members[k];
    // A preset with overrides (from a file) keeps its overrides while its preset is still chosen.
    m.vehicle = name == null ? null : (m.vehicle && typeof m.vehicle === "object" && m.vehicle.preset === name ? m.vehicle : name);
    this.renderMembers();
    this.scheduleMapping(0);
  }

  /** The members as saved with the form (local storage) and as a file holds them. */
  formationState() {
    const plant = (k) => (this.members[k].plant != null ? { plant: this.members[k].plant } : {});
    return { members: this.memberSatellites().map((satellite, k) => ({ satellite, vehicle: this.members[k].vehicle, ...plant(k) })), active: this.active };
  }

  /**
   * The shared map of the formation's last preview as a member's lab carries it
   * (sim_core.satellite.formation.member_requests: λ_L, λ_T, anchor "target", the lab point of the
   * LVLH origin as hover centre, the formation's size and separation), or null without a current
   * formation preview. The shown member is validated (and compared, batched, tuned) as it flies
   * in the formation.
   */
  sharedLab() {
    const m = this.mapping;
    if (!m || !m.is_formation || this.mappingKey !== JSON.stringify(this.mappingRequest())) return null;
    const p = m.placement || {};
    const lab = { length_scale: m.length_scale, time_scale: m.time_scale, anchor: "target" };
    if (Array.isArray(p.origin_lab_m)) lab.hover_centre_m = p.origin_lab_m;
    if (Number.isFinite(p.size_m)) lab.formation_size_m = p.size_m;
    if (Number.isFinite(m.min_separation_m)) lab.min_separation_m = m.min_separation_m;
    return lab;
  }

  /**
   * The formation as a mapping request (`satellites` / `vehicles`, the fields' lab and quadrotor):
   * the request POST /api/mapping previews. `vehicles` only when a member has its own quadrotor
   * (each defaults to the request's `vehicle`).
   */
  formationRequest(doc = this.form.read()) {
    const request = { satellites: this.memberSatellites(), lab: doc.reference.lab, vehicle: doc.vehicle };
    if (this.members.some((m) => m.vehicle != null)) request.vehicles = this.members.map((m) => m.vehicle ?? doc.vehicle);
    if (this.members.some((m) => m.plant != null)) request.plants = this.members.map((m) => m.plant ?? doc.plant);
    return request;
  }

  // --- mapping preview ------------------------------------------------------------------------------
  mappingRequest() {
    const doc = this.form.read();
    if (this.isFormation) return this.formationRequest(doc);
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
    if (this.mappingAbort) this.mappingAbort.abort();
    const abort = new AbortController();
    this.mappingAbort = abort;
    this.preview.busy("mapping…");
    try {
      const result = await api.post("/api/mapping", request, { signal: abort.signal });
      if (abort.signal.aborted) return null;
      this.mapping = result;
      this.mappingKey = key;
      this.mappingErrors = null;
      if (!this.preview.updates) mark("mapping-answered");
      this.preview.show(result, request.lab);
      if (this.preview.updates === 1) mark("preview");
      return result;
    } catch (err) {
      if (err.name === "AbortError") return null;
      this.mapping = null;
      this.mappingKey = null;
      // A formation's own errors (another member's satellite, the members' common orbit) are no
      // single member's: the validation that follows shows them with its own.
      this.mappingErrors = this.isFormation && err instanceof ApiError && err.errors.length ? err.errors : null;
      if (err instanceof ApiError && err.errors.length) {
        // The same fields are marked by the validation of the whole scenario (scheduleValidation).
        this.preview.failed(`The server refused the mapping: ${err.errors.map((e) => `${e.field}: ${e.message}`).join("; ")}`);
      } else {
        this.preview.failed(`Mapping failed: ${err.message}`);
      }
      return null;
    }
  }

  // --- the server's verdict on the whole form -------------------------------------------------------
  /**
   * The document the server completes: the form's fields, without the parts the emulation derives
   * (the start on the scaled trajectory; the lab duration λ_T × maneuver duration unless typed).
   */
  requestDocument() {
    const doc = this.formDocument();
    const shared = this.isFormation ? this.sharedLab() : null;
    if (shared) doc.reference.lab = { ...doc.reference.lab, ...shared };
    if (!doc.name && this.isFormation) {
      const entry = this.controllerEntry(doc.controller.type);
      doc.name = `formation of ${this.members.length}: ${this.memberSatellites().map(memberTitle).join(" + ")} · ${entry ? entry.label : doc.controller.type}`;
    } else if (!doc.name) {
      const sat = doc.reference.satellite;
      const entry = this.controllerEntry(doc.controller.type);
      doc.name = `${sat.preset || sat.name || "satellite"} ${String(sat.maneuver && sat.maneuver.type).replace(/_/g, " ")} · ${entry ? entry.label : doc.controller.type}`;
    }
    return doc;
  }

  /** The form's fields without what the emulation derives (its start; the duration unless typed). */
  formDocument() {
    const doc = this.form.read();
    delete doc.initial_state;
    if (this.autoDuration) delete doc.duration_s;
    return doc;
  }

  scheduleValidation(delay = MAPPING_DEBOUNCE_MS) {
    clearTimeout(this.validationTimer);
    this.validationTimer = setTimeout(() => this.validateNow(), delay);
  }

  /**
   * POST the form to /api/scenarios/validate (once per distinct document) and show the server's
   * errors next to their fields. Resolves to the completed scenario, or null when the server refused it.
   */
  validateNow() {
    clearTimeout(this.validationTimer);
    // A formation's member is checked as the formation flies it, on the shared map: mapping first.
    if (this.isFormation) return this.mappingNow().then(() => this.validateDocument());
    return this.validateDocument();
  }

  /** validateNow for the document as it is now (see there). */
  validateDocument() {
    const doc = this.requestDocument();
    const key = JSON.stringify(doc);
    if (this.validation && this.validation.key === key) return Promise.resolve(this.validation.scenario);
    if (this.validationPending && this.validationPending.key === key) return this.validationPending.promise;
    if (this.validationAbort) this.validationAbort.abort();
    const abort = new AbortController();
    this.validationAbort = abort;
    $("#scenario-form").dataset.validation = "busy";
    const promise = (async () => {
      let scenario = null;
      let errors = [];
      try {
        scenario = (await api.post("/api/scenarios/validate", doc, { signal: abort.signal })).scenario;
      } catch (err) {
        if (err.name === "AbortError") return null;
        if (err instanceof ApiError && err.status === 0) {
          // Not the form's fault: nothing is marked, and the next check asks again.
          if (abort.signal.aborted) return null;
          this.validationPending = null;
          this.validation = null;
          $("#scenario-form").dataset.validation = "unreachable";
          this.unreachable = err.message;
          return null;
        }
        errors = err instanceof ApiError && err.errors.length ? err.errors : [{ field: "(form)", message: err.message }];
      }
      this.unreachable = null;
      if (abort.signal.aborted) return null;
      this.validation = { key, scenario, errors };
      this.validationPending = null;
      this.saveForm(this.formDocument());
      this.clearServerErrors();
      if (errors.length) this.showErrors(errors);
      else if (this.autoDuration) this.form.write("duration_s", Number(scenario.duration_s.toPrecision(10)));
      if (this.isFormation && this.mappingErrors) this.showErrors(this.mappingErrors);
      $("#scenario-form").dataset.validation = errors.length ? "invalid" : "valid";
      $("#scenario-form").dataset.validations = String(Number($("#scenario-form").dataset.validations || 0) + 1);
      return scenario;
    })();
    this.validationPending = { key, promise };
    return promise;
  }

  /** The completed scenario for the current form (the pending check flushed), or null with its errors shown. */
  async validatedScenario() {
    return this.validateNow();
  }

  /** `controller` as the emulation of the current form flies it (the server's completion). */
  async completeController(controller) {
    const doc = { ...this.requestDocument(), controller };
    const result = await api.post("/api/scenarios/validate", doc);
    return result.scenario.controller;
  }

  clearServerErrors() {
    for (const fl of this.form.fields.values()) if (fl.err.dataset.source) this.form.setError(fl, null);
    for (const sec of this.form.sections.values()) sec.box.replaceChildren();
    $("#form-errors").replaceChildren();
  }

  /** Show the server's errors next to their fields; those no field claims go in the form's box. */
  showErrors(errors) {
    const box = $("#form-errors");
    let unplaced = 0;
    for (const e of errors) {
      const field = this.isFormation ? this.formationField(e.field) : e.field;
      if (!this.form.showError(field, e.message, "server")) {
        // Another member's field names the member: "member 2: altitude_km: …".
        const where = String(e.field).replace(/^(body\.)?(formation\.)?satellites(?:\.|\[)(\d+)\]?\.?/, (m, a, b, i) => `member ${Number(i) + 1}: `);
        box.append(el("div", { text: `${where}: ${e.message}`.replace(/: : /, ": ") }));
        unplaced += 1;
      }
    }
    return errors.length - unplaced;
  }

  /**
   * A formation request's error path in the form's terms: the shown member's satellite and the
   * lab are fields (reference.satellite…, reference.lab…); another member's stays as it is
   * (listed under the form, naming `satellites[i]`).
   */
  formationField(path) {
    const p = String(path || "").replace(/^(body\.)?formation\./, "").replace(/\[(\d+)\]/g, ".$1");
    const own = new RegExp(`^satellites\\.${this.active}(\\.|$)`);
    if (own.test(p)) return p.replace(own, `${SAT}$1`);
    if (/^(lab|satellite_controller)(\.|$)/.test(p)) return `reference.${p}`;
    if (/^(vehicle|plant|controller|disturbances)(\.|$)/.test(p)) return p;
    return path;
  }

  async runEmulation() {
    const button = $("#run-button");
    pageError("");
    button.disabled = true;
    this.selectTab("results");
    this.results.busy("checking the form…");
    try {
      const scenario = await this.validatedScenario();
      if (!scenario && this.unreachable) {
        this.results.failed(`Not sent: ${this.unreachable}. Nothing in the form is wrong; press Run again once the server is back.`);
        return;
      }
      if (!scenario) {
        const n = this.validation ? this.validation.errors.length : 0;
        this.results.failed(`Not sent: the server found ${n} error${n === 1 ? "" : "s"} in the form (marked in red next to ${n === 1 ? "its field" : "their fields"}).`);
        return;
      }
      if (this.isFormation) {
        await this.runFormation(scenario);
        return;
      }
      const mapping = await this.mappingNow();
      this.results.busy("simulating…");
      // An auto-named run also says when it was flown, so stored runs and the live view's list differ.
      const named = this.form.read().name ? scenario : { ...scenario, name: `${scenario.name} · ${new Date().toTimeString().slice(0, 8)}` };
      const run = await api.post("/api/runs", named);
      this.results.busy("loading the series…");
      const series = await api.get(`/api/runs/${run.id}/series`);
      this.results.show(run, series, mapping, this.presets.vehicles[scenario.vehicle.preset]);
      window.history.replaceState(null, "", `#run=${run.id}`);
      this.revealResults();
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
   * Fly the formation (POST /api/runs with a `formation` body: every member flown as one batch and
   * stored) and show it: the formation's verdict, pairs and every member's track.
   */
  async runFormation(scenario) {
    const doc = this.form.read();
    const mapping = await this.mappingNow();
    const formation = { ...this.formationRequest(doc), plant: doc.plant, satellite_controller: doc.reference.satellite_controller };
    if (doc.disturbances !== undefined) formation.disturbances = doc.disturbances;
    const name = doc.name || `${scenario.name} · ${new Date().toTimeString().slice(0, 8)}`;
    const body = { formation, controller: doc.controller, name, physics_rate_hz: doc.physics_rate_hz };
    this.results.busy(`simulating ${this.members.length} quadrotors in one batch…`);
    const run = await api.post("/api/runs", body);
    await this.showFormationRun(run, mapping && mapping.is_formation ? mapping : null);
    this.revealResults();
  }

  /**
   * The formation Monte Carlo's body but its `monte_carlo` (POST /api/batches, FormationBatchSpec):
   * the formation as runFormation flies it, every member's controller and physics rate.
   */
  formationBatchBody(doc = this.form.read()) {
    const formation = { ...this.formationRequest(doc), plant: doc.plant, satellite_controller: doc.reference.satellite_controller };
    if (doc.disturbances !== undefined) formation.disturbances = doc.disturbances;
    const body = { formation, controller: doc.controller };
    if (doc.physics_rate_hz != null) body.physics_rate_hz = doc.physics_rate_hz;
    return body;
  }

  /** Show a stored formation (its answer from POST or GET /api/runs): every member's series fetched. */
  async showFormationRun(run, mapping) {
    this.results.busy("loading the members' series…");
    const members = run.members || (run.member_run_ids || []).map((id, k) => ({ index: k, run_id: id }));
    const series = await Promise.all(members.map((m) => api.get(m.series_url || `/api/runs/${m.run_id}/series`)));
    let preview = mapping;
    if (!preview && run.request) preview = await api.post("/api/mapping", run.request).catch(() => null);
    this.results.showFormation(run, members, series, preview, this.presets.vehicles);
    window.history.replaceState(null, "", `#run=${run.id}`);
  }

  /**
   * The form's document for a loaded file: a scenario whose reference is a satellite, or a mapping
   * request ({satellite, lab, vehicle}: the format of examples/satellite/*.json). Fields the file
   * leaves out come from the satellite preset it names, the maneuver's and controller's defaults
   * and the form's defaults, so every field shows a value.
   */
  documentFromFile(data) {
    if (!data || typeof data !== "object" || Array.isArray(data)) throw new Error("the file must hold a JSON object");
    const mappingFormat = !("reference" in data) && ("satellite" in data || "lab" in data || "satellites" in data);
    let doc = data;
    if (mappingFormat && "satellites" in data) {
      // A formation (MappingRequest with `satellites`): the first member in the fields, every member in the list.
      const { satellites, vehicles, plants, ...single } = data;
      if ("satellite" in single) throw new Error("a formation gives `satellites`, not `satellite` as well");
      if (!Array.isArray(satellites) || satellites.length < 1) throw new Error("`satellites` must be a list of satellites");
      if (vehicles != null && (!Array.isArray(vehicles) || vehicles.length !== satellites.length)) throw new Error("`vehicles` must have one entry per satellite");
      if (plants != null && (!Array.isArray(plants) || plants.length !== satellites.length)) throw new Error("`plants` must have one entry per satellite");
      const docs = satellites.map((sat) => this.documentFromFile({ ...single, satellite: sat }));
      const first = docs[0];
      first.formation = {
        members: docs.map((d, k) => ({ satellite: d.reference.satellite, vehicle: vehicles ? vehicles[k] : null, plant: plants ? plants[k] : null })),
        active: 0,
      };
      return first;
    }
    if (mappingFormat) {
      // The format of `quadsat map FILE --emulate` (sim_core.satellite.specification.MappingRequest).
      const { satellite = {}, lab = {}, vehicle, satellite_controller: gnc, disturbances, ...rest } = data;
      const extra = Object.keys(rest);
      if (extra.length) throw new Error(`a mapping request has only satellite, lab, vehicle, satellite_controller and disturbances; not ${extra.join(", ")}`);
      doc = { reference: { type: "satellite", satellite, lab } };
      if (gnc !== undefined) doc.reference.satellite_controller = gnc;
      if (vehicle !== undefined) doc.vehicle = vehicle;
      if (disturbances !== undefined) doc.disturbances = disturbances;
    } else if (getPath(data, "reference.type") !== "satellite") {
      const type = getPath(data, "reference.type") || "(none)";
      const error = new Error(`this form edits satellite emulations; this scenario's reference is "${type}"`);
      error.asWritten = data; // it can still be flown exactly as written (POST /api/runs)
      throw error;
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
      ...baseSat, ...(preset ? structuredClone(preset) : {}), ...sat,
      attitude: { ...baseSat.attitude, ...(sat.attitude || {}) },
      maneuver: { ...structuredClone(maneuver.defaults || {}), ...(sat.maneuver || {}) },
    };
    // A file without a satellite name gets the server's default, as `quadsat map FILE` does.
    if (sat.name === undefined) delete satellite.name;
    const vehicle = typeof doc.vehicle === "string" ? { preset: doc.vehicle } : { ...base.vehicle, ...(doc.vehicle || {}) };
    const controllerType = (doc.controller && doc.controller.type) || base.controller.type;
    const entry = this.controllerEntry(controllerType);
    if (!entry) throw new Error(`unknown controller "${controllerType}"`);
    const controller = { ...this.emulationDefaults(entry), ...(doc.controller || {}) };
    // Every part the file leaves out keeps the form's default, the satellite's GNC included
    // (feedback and heading control on, as `quadsat map FILE --emulate` flies it).
    return {
      ...base, ...doc, vehicle, controller,
      plant: { ...base.plant, ...(doc.plant || {}) },
      reference: {
        ...base.reference, ...ref, type: "satellite", satellite,
        lab: { ...base.reference.lab, ...(ref.lab || {}) },
        satellite_controller: { ...base.reference.satellite_controller, ...(ref.satellite_controller || {}) },
      },
    };
  }

  /** Put `doc` in the form: rebuild the maneuver's and controller's fields for its types, then fill them. */
  loadDocument(doc, { keepMembers = false } = {}) {
    doc = structuredClone(doc);
    // The members of a formation live in the list, not in the form's document.
    const { formation } = doc;
    delete doc.formation;
    if (!keepMembers) {
      const members = formation && Array.isArray(formation.members) && formation.members.length ? formation.members : null;
      this.members = members
        ? members.map((m) => ({ satellite: structuredClone(m.satellite), vehicle: m.vehicle ?? null, ...(m.plant != null ? { plant: m.plant } : {}) }))
        : [{ satellite: null, vehicle: null }];
      this.active = members ? Math.min(Math.max(0, formation.active || 0), members.length - 1) : 0;
      if (members) doc.reference.satellite = structuredClone(this.members[this.active].satellite);
    }
    // The emulation flies these switches on whatever a file or an older saved form says: show that.
    const entry = this.controllerEntry(getPath(doc, "controller.type"));
    for (const name of (entry && entry.feedforwardFields) || []) doc.controller[name] = true;
    this.form.base = structuredClone(doc);
    this.buildManeuverFields(getPath(doc, `${SAT}.maneuver.type`));
    this.buildControllerFields(getPath(doc, "controller.type"));
    this.form.load(doc);
    this.form.clearErrors();
    this.updateVehicleFacts();
    if (this.memberList) this.renderMembers();
    this.scheduleMapping(0);
    this.scheduleValidation(0);
  }

  async loadFile(file) {
    if (!file) return;
    try {
      const doc = this.documentFromFile(JSON.parse(await file.text()));
      this.loadDocument(doc);
      pageError("");
    } catch (err) {
      if (err.asWritten) this.offerAsWritten(file.name, err.asWritten, err.message);
      else pageError(`Cannot load ${file.name}: ${err.message}`);
    } finally {
      $("#load-scenario").value = "";
    }
  }

  /** Scroll the results' verdict into view when it opened below the fold. */
  revealResults() {
    const tabs = document.querySelector(".tabs");
    const box = tabs.getBoundingClientRect();
    const header = document.querySelector("header.top").getBoundingClientRect().bottom; // sticky: keep the tabs below it
    if (box.top < header || box.top > window.innerHeight - 120) window.scrollBy({ top: box.top - header - 8 });
  }

  /** A scenario the form cannot edit (not a satellite emulation): fly it exactly as written, as `quadsat simulate FILE` does. */
  offerAsWritten(fileName, data, why) {
    const box = $("#page-error");
    box.classList.remove("hidden");
    const button = el("button", { type: "button", id: "run-as-written", text: "Run it as written" });
    box.replaceChildren(el("span", { text: `${fileName}: ${why}, so the form cannot show it. ` }), button,
      el("span", { class: "muted", text: " (POST /api/runs, the same scenario `quadsat simulate` flies)" }));
    button.addEventListener("click", () => {
      pageError("");
      this.runDocument(data);
    });
  }

  /** Fly a scenario document as it is and show its results. */
  async runDocument(doc) {
    this.selectTab("results");
    this.results.busy("simulating…");
    try {
      const run = await api.post("/api/runs", doc);
      const series = await api.get(`/api/runs/${run.id}/series`);
      this.results.show(run, series, null, this.presets.vehicles[run.scenario.vehicle.preset]);
      window.history.replaceState(null, "", `#run=${run.id}`);
    } catch (err) {
      const detail = err instanceof ApiError && err.errors.length ? `: ${err.errors.map((e) => `${e.field}: ${e.message}`).join("; ")}` : "";
      this.results.failed(`The server refused the file (${err.message})${detail}`);
    }
  }

  selectTab(name) {
    if (name === "history") this.history.refresh();
    if (name === "tuning") this.tuning.buildParameters(); // what the form's controller settings make tunable
    if (name === "batch") this.batch.showMode(); // one satellite's batch, or the formation's draws
    for (const b of document.querySelectorAll(".tabs [role=tab]")) {
      b.setAttribute("aria-selected", String(b.dataset.tab === name));
      b.tabIndex = b.dataset.tab === name ? 0 : -1;
    }
    for (const t of document.querySelectorAll(".tab")) t.classList.toggle("hidden", t.id !== `tab-${name}`);
  }
}

/** A named point of the page's start-up (bench/bench_page.py reads them). */
function mark(name) {
  try {
    performance.mark(`quadsat:${name}`);
  } catch (_) {
    /* no performance API: nothing to measure */
  }
}

async function boot() {
  mark("boot");
  const status = $("#server-status");
  let health;
  // The presets and the schema are asked for at once with the health (not after it).
  const documents = Promise.all([api.get("/api/presets"), api.get("/openapi.json")]);
  documents.catch(() => null); // handled below, after the health answer
  try {
    health = await api.get("/api/health");
  } catch (err) {
    status.textContent = "server unreachable";
    status.className = "badge bad";
    pageError(`Cannot reach the quadsat server: ${err.message}`);
    return;
  }
  const healthy = `server ${health.version} · ${health.executor} executor · ${health.database}`;
  status.textContent = healthy;
  status.className = "badge ok";
  // The badge follows every request: red while the server cannot be reached, green again after.
  onReachability((ok, message) => {
    status.textContent = ok ? healthy : "server unreachable";
    status.className = `badge ${ok ? "ok" : "bad"}`;
    status.title = ok ? "" : message;
    if (!ok) pageError("The quadsat server stopped answering; the page keeps your form and asks again on the next action.");
    else if ($("#page-error").textContent.startsWith("The quadsat server stopped answering")) pageError("");
  });
  try {
    mark("health");
    const [presets, openapi] = await documents;
    mark("fetched");
    window.quadsat = new App(health, presets, openapi);
    mark("built");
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
