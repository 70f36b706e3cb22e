// The scenario form: fields bound to dotted paths of the scenario document, built from the server's
// JSON schema, and the server's error messages (its 422 lists) shown next to the field they name.
// The form checks nothing itself: what is wrong is the server's word (POST /api/scenarios/validate).

import { resolve, schemaAt, unitOf, unwrapOptional } from "./schema.js";

const NUMBER_RE = /^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$/;

export function getPath(obj, path) {
  let node = obj;
  for (const key of path.split(".")) {
    if (node == null) return undefined;
    node = node[key];
  }
  return node;
}

export function setPath(obj, path, value) {
  const keys = path.split(".");
  let node = obj;
  keys.slice(0, -1).forEach((key, i) => {
    if (node[key] == null || typeof node[key] !== "object") node[key] = /^\d+$/.test(keys[i + 1]) ? [] : {};
    node = node[key];
  });
  const last = keys[keys.length - 1];
  if (value === undefined) delete node[last];
  else node[last] = value;
}

/** "reference.lab.volume_min_m[2]" -> ["reference", "lab", "volume_min_m", "2"] */
export function splitPath(field) {
  return String(field || "").replace(/\[(\d+)\]/g, ".$1").split(".").filter((p) => p !== "" && p !== "body");
}

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v == null || v === false) continue;
    if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else if (k === "html") e.innerHTML = v;
    else e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children) if (c != null) e.append(c);
  return e;
}
export { el };

function parseNumber(text) {
  const t = String(text).trim().replace(/\u2212/g, "-");
  if (t === "") return { empty: true };
  if (!NUMBER_RE.test(t)) return { raw: t };
  return { value: Number(t) };
}

function fmtInput(v) {
  if (v == null) return "";
  if (typeof v !== "number") return String(v);
  if (v !== 0 && (Math.abs(v) < 1e-4 || Math.abs(v) >= 1e7)) return Number(v.toPrecision(10)).toExponential();
  return String(Number(v.toPrecision(10)));
}

/**
 * Show number `v` in `input` readably (10 significant digits) while keeping it exact: reading an
 * input the user has not changed gives back `v` itself, so a default or a loaded file's value
 * reaches the server unchanged (π stays π, an inertia 0.04198008333333334 stays that).
 */
function showNumber(input, v) {
  input.value = fmtInput(v);
  input._exact = typeof v === "number" ? { shown: input.value, value: v } : null;
}

/** The number in `input`: the exact value it was given when the text is still the one shown. */
function readNumber(input) {
  const e = input._exact;
  if (e && input.value === e.shown) return { value: e.value };
  return parseNumber(input.value);
}

let uid = 0;

/**
 * A form over one JSON document (the scenario). `schema` is the document's JSON schema node and
 * `root` the document holding its $defs / components.
 */
export class ScenarioForm {
  constructor({ schema, root, base }) {
    this.schema = schema;
    this.root = root;
    this.base = structuredClone(base || {});
    this.fields = new Map(); // path -> field
    this.sections = new Map(); // path prefix -> {el, errorBox}
    this.listeners = [];
  }

  onChange(fn) {
    this.listeners.push(fn);
  }

  changed(path) {
    for (const fn of this.listeners) fn(path);
  }

  /** Register a section element for errors at `path` that match no field (e.g. "reference.lab"). */
  section(path, sectionEl) {
    const box = el("div", { class: "section-errors", role: "alert" });
    sectionEl.append(box);
    this.sections.set(path, { el: sectionEl, box });
  }

  nodeFor(path) {
    // The base document carries the type tags that pick a union's variant; reading every field
    // for each new field made building the form quadratic in its fields.
    const node = schemaAt(this.schema, this.root, path, this.base);
    return node ? unwrapOptional(node, this.root) : { node: null, nullable: true };
  }

  // --- field builders -------------------------------------------------------------------------
  _row(path, label, unit, control, opts = {}) {
    const id = opts.id || `f${++uid}`; // the label's `for` always names the control's final id
    const err = el("div", { class: "field-error", id: `${id}-err`, role: "alert" });
    const labelEl = el("label", { for: id, text: label });
    const unitEl = el("span", { class: "unit", text: unit || "" });
    const row = el("div", { class: `field${opts.wide ? " wide" : ""}`, "data-path": path }, labelEl, control, unitEl, err);
    if (opts.help) row.title = opts.help;
    return { row, err, id };
  }

  /** Number input bound to `path`. Options: label, unit, nullable, placeholder, help. */
  number(container, path, opts = {}) {
    const { node } = this.nodeFor(path);
    const unit = opts.unit ?? unitOf(path.split(".").pop(), node);
    const input = el("input", { type: "text", inputmode: "decimal", class: "num", placeholder: opts.placeholder || "" });
    const { row, err, id } = this._row(path, opts.label || path, unit, input, opts);
    input.id = id;
    input.setAttribute("aria-describedby", `${id}-err`);
    input.name = path;
    const field = {
      path, row, err, inputs: [input], kind: "number", nullable: !!opts.nullable,
      read: () => {
        const p = readNumber(input);
        if (p.empty) return null;
        return p.raw !== undefined ? p.raw : p.value;
      },
      write: (v) => {
        showNumber(input, v);
      },
    };
    input.addEventListener("input", () => this._edited(field));
    this.fields.set(path, field);
    container.append(row);
    return field;
  }

  /** A row of numbers bound to an array at `path` (e.g. x, y, z). */
  vector(container, path, opts = {}) {
    const { node } = this.nodeFor(path);
    const names = opts.names || ["x", "y", "z"];
    const unit = opts.unit ?? unitOf(path.split(".").pop(), node);
    const inputs = names.map((n) => el("input", { type: "text", inputmode: "decimal", class: "num", placeholder: n, "aria-label": `${opts.label || path} ${n}`, title: n }));
    const group = el("div", { class: "vector" }, ...inputs.map((i, k) => el("span", { class: "component" }, el("small", { text: names[k] }), i)));
    const { row, err, id } = this._row(path, opts.label || path, unit, group, opts);
    inputs[0].id = id;
    inputs.forEach((input, k) => {
      input.name = `${path}.${k}`;
      input.setAttribute("aria-describedby", `${id}-err`);
    });
    const field = {
      path, row, err, inputs, kind: "vector", nullable: !!opts.nullable,
      read: () => {
        const parts = inputs.map((i) => readNumber(i));
        if (parts.every((p) => p.empty)) return null;
        return parts.map((p) => (p.empty ? null : p.raw !== undefined ? p.raw : p.value));
      },
      write: (v) => {
        inputs.forEach((input, k) => {
          showNumber(input, v == null ? null : Array.isArray(v) ? v[k] : v);
        });
      },
    };
    inputs.forEach((i) => i.addEventListener("input", () => this._edited(field)));
    this.fields.set(path, field);
    container.append(row);
    return field;
  }

  /** A symmetric 3×3 matrix at `path` (editing one off-diagonal entry mirrors it). */
  matrix3(container, path, opts = {}) {
    const unit = opts.unit ?? "kg·m²";
    const inputs = [];
    const grid = el("div", { class: "matrix" });
    for (let i = 0; i < 3; i++) {
      for (let j = 0; j < 3; j++) {
        const input = el("input", { type: "text", inputmode: "decimal", class: "num", "aria-label": `${opts.label || path} ${i + 1},${j + 1}`, title: `row ${i + 1}, column ${j + 1}` });
        input.name = `${path}.${i}.${j}`;
        inputs.push(input);
        grid.append(input);
      }
    }
    const { row, err, id } = this._row(path, opts.label || path, unit, grid, { ...opts, wide: true });
    inputs[0].id = id;
    const field = {
      path, row, err, inputs, kind: "matrix",
      read: () => {
        const m = [];
        for (let i = 0; i < 3; i++) {
          m.push([0, 1, 2].map((j) => {
            const p = readNumber(inputs[3 * i + j]);
            return p.empty ? null : p.raw !== undefined ? p.raw : p.value;
          }));
        }
        return m;
      },
      write: (v) => {
        const m = Array.isArray(v) && !Array.isArray(v[0]) ? [[v[0], 0, 0], [0, v[1], 0], [0, 0, v[2]]] : v;
        for (let i = 0; i < 3; i++) for (let j = 0; j < 3; j++) showNumber(inputs[3 * i + j], m ? m[i][j] : null);
      },
    };
    inputs.forEach((input, k) => {
      input.addEventListener("input", () => {
        const i = Math.floor(k / 3);
        const j = k % 3;
        if (i !== j) inputs[3 * j + i].value = input.value;
        this._edited(field);
      });
    });
    this.fields.set(path, field);
    container.append(row);
    return field;
  }

  /** A select bound to `path`; options [{value, label}]. `value` null stands for JSON null. */
  select(container, path, options, opts = {}) {
    const select = el("select");
    for (const o of options) select.append(el("option", { value: o.value == null ? "" : String(o.value), text: o.label ?? String(o.value) }));
    const { row, err, id } = this._row(path, opts.label || path, opts.unit || "", select, opts);
    select.id = id;
    select.name = path;
    const field = {
      path, row, err, inputs: [select], kind: "select", nullable: options.some((o) => o.value == null),
      read: () => {
        const o = options.find((x) => (x.value == null ? "" : String(x.value)) === select.value);
        return o ? o.value : select.value;
      },
      write: (v) => {
        select.value = v == null ? "" : String(v);
      },
    };
    select.addEventListener("change", () => this._edited(field));
    this.fields.set(path, field);
    container.append(row);
    return field;
  }

  /** A fixed-length list of choices at `path` (e.g. the LVLH axis along each lab axis). */
  selects(container, path, names, options, opts = {}) {
    const inputs = names.map((n) => {
      const s = el("select", { "aria-label": `${opts.label || path} ${n}`, title: n });
      for (const o of options) s.append(el("option", { value: o, text: o.replace(/_/g, "-") }));
      return s;
    });
    const group = el("div", { class: "vector" }, ...inputs.map((i, k) => el("span", { class: "component" }, el("small", { text: names[k] }), i)));
    const { row, err, id } = this._row(path, opts.label || path, opts.unit || "", group, opts);
    inputs[0].id = id;
    inputs.forEach((s, k) => {
      s.name = `${path}.${k}`;
    });
    const field = {
      path, row, err, inputs, kind: "selects",
      read: () => inputs.map((s) => s.value),
      write: (v) => {
        if (Array.isArray(v)) inputs.forEach((s, k) => { s.value = v[k]; });
      },
    };
    inputs.forEach((s) => s.addEventListener("change", () => this._edited(field)));
    this.fields.set(path, field);
    container.append(row);
    return field;
  }

  /** A set of choices (a list of enum values) as check boxes. */
  multi(container, path, values, opts = {}) {
    const boxes = values.map((v) => el("input", { type: "checkbox", value: v, "aria-label": `${opts.label || path} ${v}` }));
    const group = el("div", { class: "choices" }, ...boxes.map((b) => el("label", { class: "check" }, b, ` ${b.value}`)));
    const { row, err, id } = this._row(path, opts.label || path, "", group, opts);
    boxes[0].id = id;
    boxes.forEach((b) => {
      b.name = `${path}.${b.value}`;
    });
    const field = {
      path, row, err, inputs: boxes, kind: "multi",
      read: () => boxes.filter((b) => b.checked).map((b) => b.value),
      write: (v) => {
        boxes.forEach((b) => { b.checked = Array.isArray(v) && v.includes(b.value); });
      },
    };
    boxes.forEach((b) => b.addEventListener("change", () => this._edited(field)));
    this.fields.set(path, field);
    container.append(row);
    return field;
  }

  checkbox(container, path, opts = {}) {
    const input = el("input", { type: "checkbox" });
    const { row, err, id } = this._row(path, opts.label || path, "", input, opts);
    input.id = id;
    input.name = path;
    const field = {
      path, row, err, inputs: [input], kind: "checkbox",
      read: () => input.checked,
      write: (v) => {
        input.checked = !!v;
      },
    };
    input.addEventListener("change", () => this._edited(field));
    this.fields.set(path, field);
    container.append(row);
    return field;
  }

  text(container, path, opts = {}) {
    const input = el("input", { type: "text" });
    const { row, err, id } = this._row(path, opts.label || path, "", input, opts);
    input.id = id;
    input.name = path;
    const field = {
      path, row, err, inputs: [input], kind: "text", nullable: !!opts.nullable,
      read: () => (input.value === "" && opts.nullable ? null : input.value),
      write: (v) => {
        input.value = v ?? "";
      },
    };
    input.addEventListener("input", () => this._edited(field));
    this.fields.set(path, field);
    container.append(row);
    return field;
  }

  /**
   * Fields generated from a model's JSON schema (a controller's or a maneuver's settings): numbers,
   * booleans, enums and short number lists; nested models are left to the JSON download/upload.
   */
  fromSchema(container, prefix, modelNode, { exclude = ["type"], labels = {} } = {}) {
    const node = resolve(modelNode, this.root);
    const made = [];
    if (!node || !node.properties) return made;
    for (const [name, raw] of Object.entries(node.properties)) {
      if (exclude.includes(name)) continue;
      const { node: prop, nullable } = unwrapOptional(raw, this.root);
      const path = `${prefix}.${name}`;
      const label = labels[name] || prettyName(name, prop);
      const help = prop.description || "";
      const type = prop.type;
      if (type === "number" || type === "integer") {
        made.push(this.number(container, path, { label, nullable, help }));
      } else if (type === "boolean") {
        made.push(this.checkbox(container, path, { label, help }));
      } else if (prop.enum || prop.const !== undefined) {
        const values = prop.enum || [prop.const];
        made.push(this.select(container, path, [...(nullable ? [{ value: null, label: "(default)" }] : []), ...values.map((v) => ({ value: v }))], { label, help }));
      } else if (type === "array" && (prop.prefixItems || prop.items)) {
        const n = prop.prefixItems ? prop.prefixItems.length : prop.maxItems;
        const itemNode = resolve(prop.prefixItems ? prop.prefixItems[0] : prop.items, this.root) || {};
        if (n && n <= 4 && (itemNode.type === "number" || itemNode.type === "integer")) {
          const names = n === 3 ? (/_deg|rate/.test(name) ? ["roll", "pitch", "yaw"] : ["x", "y", "z"]) : Array.from({ length: n }, (_, k) => String(k + 1));
          made.push(this.vector(container, path, { label, nullable, help, names: labels[`${name}.names`] || names }));
        } else if (itemNode.type === "number" || itemNode.type === "integer") {
          made.push(this.list(container, path, { label, nullable, help }));
        } else if (itemNode.enum) {
          made.push(this.multi(container, path, itemNode.enum, { label, help }));
        }
      } else if (prop.anyOf) {
        // number-or-vector (e.g. a per-axis scale that may be one number): edit as a number
        const kinds = prop.anyOf.map((v) => resolve(v, this.root)?.type);
        if (kinds.includes("number")) made.push(this.number(container, path, { label, nullable, help }));
      }
    }
    return made;
  }

  /** Comma-separated numbers bound to a list at `path`. */
  list(container, path, opts = {}) {
    const { node } = this.nodeFor(path);
    const input = el("input", { type: "text", class: "list" });
    const unit = opts.unit ?? unitOf(path.split(".").pop(), node);
    const { row, err, id } = this._row(path, opts.label || path, unit, input, opts);
    input.id = id;
    input.name = path;
    const field = {
      path, row, err, inputs: [input], kind: "list", nullable: !!opts.nullable,
      read: () => {
        if (input.value.trim() === "") return null;
        return input.value.split(/[,\s]+/).filter(Boolean).map((t) => {
          const p = parseNumber(t);
          return p.raw !== undefined ? p.raw : p.value;
        });
      },
      write: (v) => {
        input.value = Array.isArray(v) ? v.map((x) => (typeof x === "number" ? String(x) : fmtInput(x))).join(", ") : ""; // exact
      },
    };
    input.addEventListener("input", () => this._edited(field));
    this.fields.set(path, field);
    container.append(row);
    return field;
  }

  /**
   * Forget the fields under `prefix` (their rows were removed with a dynamic sub-form), except
   * those in `keep` (the sub-form's own type selector lives outside the rebuilt box).
   */
  dropFields(prefix, { keep = [] } = {}) {
    for (const path of [...this.fields.keys()]) if (path.startsWith(`${prefix}.`) && !keep.includes(path)) this.fields.delete(path);
  }

  _edited(field) {
    this.setError(field, null); // the server's next answer says whether it is still wrong
    this.changed(field.path);
  }

  // --- document <-> fields -----------------------------------------------------------------------
  /** The document: the base with every field's value written over it (null/empty optional fields removed). */
  read({ raw = false } = {}) {
    const doc = structuredClone(this.base);
    for (const f of this.fields.values()) {
      if (!f.row.isConnected && !raw) continue;
      const v = f.read();
      if (v === null && f.nullable && !f.keepNull) {
        if (getPath(doc, f.dropEmptyParent || f.path.split(".").slice(0, -1).join(".")) != null) setPath(doc, f.path, undefined);
      } else {
        setPath(doc, f.path, v);
      }
    }
    // An optional block (e.g. Bryson maxima) whose every entry is empty is the default: null.
    for (const f of this.fields.values()) {
      if (!f.dropEmptyParent) continue;
      const block = getPath(doc, f.dropEmptyParent);
      if (block && typeof block === "object" && !Object.keys(block).length) setPath(doc, f.dropEmptyParent, null);
    }
    return doc;
  }

  /** Fill the fields from `doc` (missing values leave the field empty); the doc becomes the base. */
  load(doc, { keepBase = false } = {}) {
    if (!keepBase) this.base = structuredClone(doc);
    for (const f of this.fields.values()) f.write(getPath(doc, f.path));
  }

  write(path, value) {
    const f = this.fields.get(path);
    if (f) f.write(value);
    setPath(this.base, path, value);
  }

  // --- errors -------------------------------------------------------------------------------------
  setError(field, message, source = "server") {
    field.err.textContent = message ? message : "";
    field.err.dataset.source = message ? source : "";
    field.row.classList.toggle("invalid", !!message);
    for (const i of field.inputs) i.setAttribute("aria-invalid", message ? "true" : "false");
  }

  clearErrors() {
    for (const f of this.fields.values()) this.setError(f, null);
    for (const s of this.sections.values()) s.box.replaceChildren();
  }

  /**
   * Show one error by its dotted path. Union tags in the path (e.g. "controller.lqr.x") and list
   * indices are tolerated; the longest registered field that prefixes the path gets it, else the
   * section that does, else null is returned (the caller shows it in the page's error box).
   */
  showError(fieldPath, message, source = "server") {
    const doc = this.read({ raw: true });
    const candidates = tagVariants(doc, splitPath(fieldPath));
    // 1. the registered field with the longest prefix in any reading of the path
    let best = null;
    for (const cand of candidates) {
      for (let n = cand.length; n > 0; n--) {
        const field = this.fields.get(cand.slice(0, n).join("."));
        if (field && field.row.isConnected) {
          if (!best || n > best.n) best = { field, n, rest: cand.slice(n) };
          break;
        }
      }
    }
    if (best) {
      const { field, rest } = best;
      let text = message;
      if (rest.length) text = field.kind === "vector" || field.kind === "matrix" ? `[${rest.join(", ")}] ${message}` : `${rest.join(".")}: ${message}`;
      this.setError(field, text, source);
      return field;
    }
    // 2. the section with the longest prefix; a message naming one of its fields goes to that field
    for (const cand of candidates) {
      for (let n = cand.length; n > 0; n--) {
        const prefix = cand.slice(0, n).join(".");
        const section = this.sections.get(prefix);
        if (!section) continue;
        for (const f of this.fields.values()) {
          if (!f.path.startsWith(`${prefix}.`) || !f.row.isConnected) continue;
          const name = f.path.slice(prefix.length + 1);
          if (!name.includes(".") && new RegExp(`\\b${name}\\b`).test(message)) {
            this.setError(f, message, source);
            return f;
          }
        }
        section.box.append(el("div", { class: "field-error", "data-source": source, text: message }));
        return section;
      }
    }
    return null;
  }
}

/**
 * Readings of an error path with union tags dropped: pydantic puts the tag of a tagged union in
 * the location ("controller.lqr.tilt_max_deg", "reference.satellite.satellite.mass_kg"); a segment
 * equal to the "type" of the object it stands in may be such a tag, or a key of the same name.
 */
export function tagVariants(doc, parts) {
  const out = [];
  const walk = (node, i, acc) => {
    if (out.length > 16) return;
    if (i === parts.length) {
      out.push(acc);
      return;
    }
    const p = parts[i];
    const isObject = node && typeof node === "object" && !Array.isArray(node);
    if (isObject && node.type === p) walk(node, i + 1, acc);
    walk(node && typeof node === "object" ? node[p] : undefined, i + 1, [...acc, p]);
  };
  walk(doc, 0, []);
  return out;
}

export function prettyName(name, node) {
  if (node && node.title && !/_/.test(node.title) && node.title.toLowerCase() !== name.replace(/_/g, " ")) return node.title;
  const words = name.replace(/_(kg|km|m|s|deg|rad|hz|n|nm|kgm2|1|s2|m_s|rad_s|n_s_m)(?=_|$)/g, "").split("_").filter(Boolean);
  const text = words.join(" ");
  return text.charAt(0).toUpperCase() + text.slice(1);
}
