// JSON Schema helpers: the form's fields are built from the server's own pydantic schemas (the
// OpenAPI document and the presets' json_schema); checking values is the server's job.

/** Resolve a local $ref ("#/components/schemas/X" or "#/$defs/X") against the document `root`. */
export function resolve(node, root) {
  let guard = 0;
  while (node && node.$ref && guard++ < 32) {
    const parts = node.$ref.replace(/^#\//, "").split("/");
    let target = root;
    for (const p of parts) target = target ? target[decodeURIComponent(p)] : undefined;
    if (!target && node.$ref.includes("$defs") && root.components) {
      target = root.components.schemas[parts[parts.length - 1]];
    }
    node = target ? { ...target, ...withoutRef(node) } : null;
  }
  return node;
}

function withoutRef(node) {
  const { $ref, ...rest } = node;
  return rest;
}

/** The variants of a union node (anyOf / oneOf), resolved; a plain node is its own single variant. */
export function variants(node, root) {
  node = resolve(node, root);
  if (!node) return [];
  const list = node.anyOf || node.oneOf;
  if (!list) return [node];
  return list.map((v) => resolve(v, root)).filter(Boolean);
}

/** The non-null variant of an optional field (anyOf [X, null]); `nullable` says whether null is allowed. */
export function unwrapOptional(node, root) {
  const all = variants(node, root);
  const nonNull = all.filter((v) => v.type !== "null");
  const nullable = nonNull.length < all.length;
  const base = resolve(node, root) || {};
  const chosen = nonNull.length === 1 ? nonNull[0] : { anyOf: nonNull };
  return { node: { ...chosen, description: chosen.description || base.description, default: base.default }, nullable };
}

function discriminatorValue(variant, key) {
  const prop = variant.properties && variant.properties[key];
  if (!prop) return undefined;
  if (prop.const !== undefined) return prop.const;
  if (prop.enum && prop.enum.length === 1) return prop.enum[0];
  return prop.default;
}

/**
 * Schema node of the dotted `path` inside `schema`, following $ref, optionals and tagged unions.
 * `value` is the current document: it picks the variant of a union by its "type" tag.
 */
export function schemaAt(schema, root, path, value) {
  let node = resolve(schema, root);
  let current = value;
  const parts = path ? path.split(".") : [];
  for (const key of parts) {
    node = pickVariant(node, root, current);
    if (!node) return null;
    if (node.properties && key in node.properties) {
      node = resolve(node.properties[key], root);
    } else if (/^\d+$/.test(key) && (node.prefixItems || node.items)) {
      const i = Number(key);
      node = resolve(node.prefixItems ? node.prefixItems[i] || node.items : node.items, root);
    } else {
      return null;
    }
    current = current == null ? undefined : current[key];
  }
  return pickVariant(node, root, current, true);
}

function pickVariant(node, root, current, keepOptional = false) {
  node = resolve(node, root);
  if (!node || !(node.anyOf || node.oneOf)) return node;
  const list = variants(node, root);
  const nonNull = list.filter((v) => v.type !== "null");
  if (current && typeof current === "object" && !Array.isArray(current)) {
    const tag = current.type;
    const hit = nonNull.find((v) => discriminatorValue(v, "type") === tag);
    if (hit) return hit;
    const objects = nonNull.filter((v) => v.type === "object" || v.properties);
    if (objects.length === 1) return objects[0];
  }
  if (keepOptional) return node;
  if (nonNull.length === 1) return nonNull[0];
  return nonNull.find((v) => v.properties) || nonNull[0];
}

const UNIT_SUFFIXES = [
  ["_kgm2", "kg·m²"], ["_n_s_m", "N·s/m"], ["_rad_s2", "rad/s²"], ["_rad_s", "rad/s"], ["_m_s2", "m/s²"],
  ["_m_s", "m/s"], ["_1_s2", "1/s²"], ["_1_s", "1/s"], ["_deg_s", "deg/s"], ["_kg", "kg"], ["_km", "km"],
  ["_nm", "N·m"], ["_n", "N"], ["_hz", "Hz"], ["_deg", "deg"], ["_rad", "rad"], ["_s", "s"], ["_m", "m"],
  ["_j", "J"], ["_w", "W"], ["_scale", "×"], ["_fraction", "–"],
];

/**
 * Unit of a field: the first parenthesised group of its description that looks like a unit
 * ("(kg)", "(kg·m²)", "(1/s²)"; no spaces, short), else the unit its name's suffix says, else "–".
 */
export function unitOf(name, node) {
  const text = (node && node.description) || "";
  for (const m of text.matchAll(/\(([^()]*)\)/g)) {
    const group = m[1].trim();
    if (group && group.length <= 12 && !/\s/.test(group) && !/^[0-9.]+$/.test(group)) return group;
  }
  const lower = String(name || "").toLowerCase();
  for (const [suffix, unit] of UNIT_SUFFIXES) if (lower.endsWith(suffix)) return unit;
  return "–";
}
