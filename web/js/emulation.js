// The inverse of the similarity map, for plotting a run's lab track in orbit units (LVLH metres and
// seconds). The scenario itself is completed by the server (POST /api/scenarios/validate).

const AXES = { radial: 0, along_track: 1, cross_track: 2 };

/** lab_from_lvlh (3×3 signed permutation) from lab_axes names, e.g. ["along_track", "cross_track", "radial"]. */
export function labFromLvlh(labAxes) {
  return labAxes.map((name) => {
    const row = [0, 0, 0];
    const sign = name.startsWith("-") ? -1 : 1;
    row[AXES[name.replace(/^[+-]/, "")]] = sign;
    return row;
  });
}

/**
 * Map lab positions back to LVLH (orbit metres): r = r_anchor + Mᵀ (p − c) / λ_L, the inverse of the
 * mapping's p = c + λ_L M (r − r_anchor).
 */
export function toOrbit(mapping, positions) {
  const M = labFromLvlh(mapping.lab.lab_axes);
  const c = mapping.lab.hover_centre_m;
  const anchor = mapping.maneuver.anchor_lvlh_m;
  const k = 1 / mapping.length_scale;
  return positions.map((p) => {
    const d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
    return [0, 1, 2].map((j) => anchor[j] + k * (M[0][j] * d[0] + M[1][j] * d[1] + M[2][j] * d[2]));
  });
}

/** Linear interpolation of the columns of `rows` (samples at times `ts`) at times `t`. */
export function interpolateRows(ts, rows, t) {
  const out = new Array(t.length);
  let i = 0;
  for (let k = 0; k < t.length; k++) {
    const x = t[k];
    while (i < ts.length - 2 && ts[i + 1] < x) i++;
    const j = Math.min(i + 1, ts.length - 1);
    const span = ts[j] - ts[i];
    const f = span > 0 ? Math.min(1, Math.max(0, (x - ts[i]) / span)) : 0;
    out[k] = rows[i].map((v, c) => v + f * (rows[j][c] - v));
  }
  return out;
}
