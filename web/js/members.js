// The formation's member list: one row per satellite (its preset, maneuver and quadrotor), add and
// remove a satellite, and which member the satellite fields below edit. One satellite is the form
// as it always was: the list then shows only "Add a satellite".

import { el } from "./form.js";

/** The label of a member's satellite in the list and in run names: its preset (or name) and maneuver. */
export function memberTitle(satellite) {
  const who = (satellite && (satellite.preset || satellite.name)) || "custom satellite";
  const what = satellite && satellite.maneuver ? String(satellite.maneuver.type).replace(/_/g, " ") : "";
  return `${String(who).replace(/_/g, " ")}${what ? ` · ${what}` : ""}`;
}

/** A vehicle as the list's select shows it: a preset name (a preset plus overrides shows its preset). */
export function vehicleName(vehicle) {
  if (vehicle == null) return "";
  return typeof vehicle === "string" ? vehicle : vehicle.preset || "";
}

export class MemberList {
  /**
   * @param {HTMLElement} root  the list's box (emptied and filled by render)
   * @param {HTMLElement} heading  where "member i of N" is said
   * @param {object} opts  {presets, onSelect(k), onAdd(), onRemove(k), onPreset(k, name), onManeuver(k, type), onVehicle(k, name|null)}
   */
  constructor(root, heading, opts) {
    this.root = root;
    this.heading = heading;
    this.opts = opts;
  }

  /**
   * Draw the list. `members`: [{satellite, vehicle}] (the active member's satellite as the form
   * has it now); `active`: the index the fields edit; `formVehicle`: the form's quadrotor preset
   * (every member's default).
   */
  render(members, active, formVehicle) {
    const { presets } = this.opts;
    const n = members.length;
    this.root.dataset.members = String(n);
    this.heading.textContent = n > 1 ? `— member ${active + 1} of ${n} (the fields below edit it)` : "";
    const add = el("button", { type: "button", id: "member-add", text: n > 1 ? "+ Add a satellite" : "+ Add a satellite (formation: one quadrotor each, one shared lab)" });
    add.addEventListener("click", () => this.opts.onAdd());
    if (n < 2) {
      this.root.replaceChildren(add);
      this.root.classList.remove("formation");
      return;
    }
    this.root.classList.add("formation");
    const rows = members.map((m, k) => {
      const sat = m.satellite || {};
      const edit = el("button", { type: "button", class: "member-edit", text: `member ${k + 1}`, "aria-pressed": String(k === active),
        title: k === active ? "The satellite fields below edit this member" : "Edit this member's satellite in the fields below" });
      edit.addEventListener("click", () => this.opts.onSelect(k));
      const preset = el("select", { class: "member-preset", "aria-label": `member ${k + 1} satellite preset` });
      for (const name of Object.keys(presets.satellites)) preset.append(el("option", { value: name, text: name.replace(/_/g, " ") }));
      preset.append(el("option", { value: "", text: "custom" }));
      preset.value = sat.preset || "";
      preset.addEventListener("change", () => this.opts.onPreset(k, preset.value || null));
      const maneuver = el("select", { class: "member-maneuver", "aria-label": `member ${k + 1} maneuver` });
      for (const name of Object.keys(presets.maneuvers)) maneuver.append(el("option", { value: name, text: name.replace(/_/g, " ") }));
      maneuver.value = sat.maneuver ? sat.maneuver.type : "";
      maneuver.addEventListener("change", () => this.opts.onManeuver(k, maneuver.value));
      const vehicle = el("select", { class: "member-vehicle", "aria-label": `member ${k + 1} quadrotor`, title: "The quadrotor that flies this member (default: the form's quadrotor preset)" });
      vehicle.append(el("option", { value: "", text: `form's (${formVehicle})` }));
      for (const name of Object.keys(presets.vehicles)) vehicle.append(el("option", { value: name, text: name }));
      vehicle.value = vehicleName(m.vehicle);
      vehicle.addEventListener("change", () => this.opts.onVehicle(k, vehicle.value || null));
      const remove = el("button", { type: "button", class: "member-remove", text: "×", title: `Remove member ${k + 1}`, "aria-label": `remove member ${k + 1}` });
      remove.addEventListener("click", () => this.opts.onRemove(k));
      return el("div", { class: `member${k === active ? " active" : ""}`, "data-member": String(k) }, edit, preset, maneuver, vehicle, remove);
    });
    this.root.replaceChildren(
      el("p", { class: "facts muted", text: "A formation: each satellite flown by its own quadrotor, all in one lab on one similarity map (one λ_L, one λ_T, the target at the lab point of the LVLH origin). Members share the orbit altitude and the maneuver duration." }),
      ...rows, add);
  }
}
