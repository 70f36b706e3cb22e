// The satellite-emulation scenario the page sends: the form's fields plus what follows from the
// mapping (lab flight duration λ_T × maneuver duration, the start on the scaled trajectory), as
// sim_core.satellite.emulation.emulation_scenario builds it on the Python side.

export const GRAVITY_M_S2 = 9.81;

function norm(v) {
  return Math.hypot(...v);
}

function quatMultiply(a, b) {
  return [
    a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
    a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
    a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
    a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
  ];
}

/**
 * Attitude (scalar-first quaternion) whose thrust axis gives `acceleration` at heading `yaw`:
 * body z along a + g e3, q = q_yaw ⊗ q_tilt (the construction of the controllers' attitude_from_force).
 */
export function attitudeForAcceleration(acceleration, yaw) {
  const f = [acceleration[0], acceleration[1], acceleration[2] + GRAVITY_M_S2];
  const c = Math.cos(yaw);
  const s = Math.sin(yaw);
  let b = [c * f[0] + s * f[1], -s * f[0] + c * f[1], f[2]];
  const nb = norm(b);
  b = b.map((x) => x / nb);
  let tilt = [1 + b[2], -b[1], b[0], 0];
  const nt = norm(tilt);
  tilt = tilt.map((x) => x / nt);
  const q = quatMultiply([Math.cos(yaw / 2), 0, 0, Math.sin(yaw / 2)], tilt);
  const n = norm(q);
  return q.map((x) => (q[0] < 0 ? -x : x) / n);
}

/**
 * Fill the parts of `scenario` that follow from `mapping` (a MappingResult): duration (when
 * `autoDuration`), the initial state on the trajectory, and the controller's tilt limit (the lab's
 * emulation tilt limit). `vehicle` is the preset's parameters (mass, thrust coefficient, Ω_max).
 */
export function completeScenario(scenario, mapping, vehicle, { autoDuration = true } = {}) {
  const lab = scenario.reference && scenario.reference.lab;
  if (lab && scenario.controller && "tilt_max_deg" in scenario.controller) {
    scenario.controller.tilt_max_deg = lab.emulation_tilt_limit_deg;
  }
  if (!mapping) return scenario;
  if (autoDuration) scenario.duration_s = Number(mapping.lab.duration_s.toPrecision(12));
  const traj = mapping.trajectory;
  const a0 = traj.acceleration_m_s2[0];
  const state = {
    position_m: traj.position_m[0],
    velocity_m_s: traj.velocity_m_s[0],
    quaternion: attitudeForAcceleration(a0, traj.yaw_rad),
  };
  if (vehicle) {
    const m = scenario.vehicle.mass_kg ?? vehicle.mass_kg;
    const b = scenario.vehicle.thrust_coefficient ?? vehicle.thrust_coefficient;
    const maxSpeed = scenario.vehicle.rotor_speed_max_rad_s ?? vehicle.rotor_speed_max_rad_s;
    const thrust = m * norm([a0[0], a0[1], a0[2] + GRAVITY_M_S2]);
    const rotor = Math.min(Math.sqrt(thrust / (4 * b)), maxSpeed);
    state.rotor_speeds_rad_s = [rotor, rotor, rotor, rotor];
  }
  scenario.initial_state = { ...(scenario.initial_state || {}), ...state };
  return scenario;
}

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
