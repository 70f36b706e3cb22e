// The controllers the server knows, read from GET /api/presets → "controllers": the controller
// registry's describe() rows ({type, label, kind, capabilities, default_settings, json_schema,
// compared_by_default, ...}). A row without its own JSON schema takes the settings model's schema
// from the OpenAPI document (the scenario's controller union), so the form can always build the
// controller's fields.

import { resolve, variants } from "./schema.js";

function prettyType(type) {
  return String(type).replace(/_/g, " ");
}

function tagOf(variant) {
  const p = variant && variant.properties && variant.properties.type;
  if (!p) return undefined;
  if (p.const !== undefined) return p.const;
  if (p.enum && p.enum.length === 1) return p.enum[0];
  return p.default;
}

/** The scenario schema's controller variants by type tag (from /openapi.json). */
function schemaVariants(openapi) {
  const out = {};
  const runs = openapi && openapi.paths && openapi.paths["/api/runs"];
  const body = runs && runs.post && runs.post.requestBody;
  const scenario = body && resolve(body.content["application/json"].schema, openapi);
  const controller = scenario && scenario.properties && scenario.properties.controller;
  if (!controller) return out;
  for (const v of variants(controller, openapi)) {
    const tag = tagOf(v);
    if (tag !== undefined) out[tag] = v;
  }
  return out;
}

/**
 * Normalised controller rows: {type, label, title, defaults, json_schema, capabilities, emulates,
 * comparedByDefault, feedforwardFields}. `emulates` is the registry's `satellite_emulation`
 * capability when published, else whether the settings have a tilt limit (what the emulation sets
 * from the lab); `comparedByDefault` its `compared_by_default` (the comparison's preselected
 * controllers).
 */
export function controllerEntries(presets, openapi) {
  const fromSchema = schemaVariants(openapi);
  return (presets.controllers || []).map((c) => {
    const schema = c.json_schema || fromSchema[c.type] || null;
    const defaults = structuredClone(c.default_settings || { type: c.type });
    if (defaults.type === undefined) defaults.type = c.type;
    const caps = c.capabilities || {};
    const props = (schema && (resolve(schema, openapi) || {}).properties) || {};
    const emulates = typeof caps.satellite_emulation === "boolean" ? caps.satellite_emulation : "tilt_max_deg" in props || "tilt_max_deg" in defaults;
    return {
      type: c.type,
      label: c.label || prettyType(c.type),
      title: c.title || c.label || prettyType(c.type),
      defaults,
      json_schema: schema,
      capabilities: caps,
      emulates,
      comparedByDefault: c.compared_by_default === true,
      // The switches satellite emulation turns on (the registry's feedforward_fields).
      feedforwardFields: Array.isArray(c.feedforward_fields) ? c.feedforward_fields : [],
    };
  });
}
