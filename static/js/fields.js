// @ts-check
// The fields a chart may plot: every number a Sample carries (stream-types.js: the measurement,
// the prediction, the estimate), by a short id, with its label, unit and where it is in the
// message. The field picker (layouts.js) lists them; the board (board.js) keeps each in a column
// of its ring. tests/test_browser_layouts.py checks that every number of Meas, Pred and Est is here.

/** @typedef {import('./stream-types.js').Sample} Sample */

/**
 * @typedef {Object} Field
 * @property {string} id - the ring's column (also what a saved layout names)
 * @property {string} path - where the number is in a Sample: "pred.u_m_s", "meas.accel_m_s2[0]"
 * @property {string} label - short, for the legend
 * @property {string} unit
 * @property {string} group - measured, predicted, estimate, robot
 * @property {((m: Sample) => number) | null} get - its value in a Sample (NaN: none); null for the
 *   columns the board fills itself (the headings: unwrapped, in degrees)
 */

const GROUPS = { meas: "measured (IMU)", pred: "predicted (open loop)", est: "estimate", phase: "robot" };

/** [id, path, label, unit] */
const TABLE = [
  ["ax", "meas.accel_m_s2[0]", "IMU a_x", "m/s²"], ["ay", "meas.accel_m_s2[1]", "IMU a_y", "m/s²"],
  ["az", "meas.accel_m_s2[2]", "IMU a_z", "m/s²"],
  ["gx", "meas.gyro_rad_s[0]", "IMU ω_x", "rad/s"], ["gy", "meas.gyro_rad_s[1]", "IMU ω_y", "rad/s"],
  ["gz", "meas.gyro_rad_s[2]", "IMU ω_z", "rad/s"],
  ["phase", "phase", "robot phase", "cycle"],
  ["p_ax", "pred.accel_m_s2[0]", "model a_x", "m/s²"], ["p_ay", "pred.accel_m_s2[1]", "model a_y", "m/s²"],
  ["p_az", "pred.accel_m_s2[2]", "model a_z", "m/s²"],
  ["p_gx", "pred.gyro_rad_s[0]", "model ω_x", "rad/s"], ["p_gy", "pred.gyro_rad_s[1]", "model ω_y", "rad/s"],
  ["p_gz", "pred.gyro_rad_s[2]", "model ω_z", "rad/s"],
  ["thrust", "pred.thrust_N", "model thrust", "N"], ["speed", "pred.speed_m_s", "model speed", "m/s"],
  ["p_u", "pred.u_m_s", "model u", "m/s"], ["p_v", "pred.v_m_s", "model v", "m/s"], ["p_r", "pred.r_rad_s", "model r", "rad/s"],
  ["p_x", "pred.x_m", "model X", "m"], ["p_y", "pred.y_m", "model Y", "m"],
  ["p_head", "pred.heading_rad", "model heading", "°"], ["p_phase", "pred.phase", "model phase", "cycle"],
  ["p_qs", "pred.quasi_static_accel_m_s2", "model X/m_b", "m/s²"], ["power", "pred.power_W", "model power", "W"],
  ["p_l1", "pred.fins_deg[0]", "model L1", "°"], ["p_l2", "pred.fins_deg[1]", "model L2", "°"],
  ["p_l3", "pred.fins_deg[2]", "model L3", "°"], ["p_r1", "pred.fins_deg[3]", "model R1", "°"],
  ["p_r2", "pred.fins_deg[4]", "model R2", "°"], ["p_r3", "pred.fins_deg[5]", "model R3", "°"],
  ["p_flx", "pred.fin_force_N[0][0]", "left fin F_x", "N"], ["p_fly", "pred.fin_force_N[0][1]", "left fin F_y", "N"],
  ["p_frx", "pred.fin_force_N[1][0]", "right fin F_x", "N"], ["p_fry", "pred.fin_force_N[1][1]", "right fin F_y", "N"],
  ["e_speed", "est.speed_m_s", "est. speed", "m/s"], ["e_speed_sd", "est.speed_std_m_s", "σ speed", "m/s"],
  ["e_u", "est.u_m_s", "est. u", "m/s"], ["e_u_sd", "est.u_std_m_s", "σ u", "m/s"],
  ["e_v", "est.v_m_s", "est. v", "m/s"], ["e_v_sd", "est.v_std_m_s", "σ v", "m/s"],
  ["e_r", "est.r_rad_s", "est. r", "rad/s"], ["e_r_sd", "est.r_std_rad_s", "σ r", "rad/s"],
  ["e_head", "est.heading_rad", "est. heading", "°"], ["e_head_sd", "est.heading_std_rad", "σ heading", "°"],
  ["e_x", "est.x_m", "est. X", "m"], ["e_x_sd", "est.x_std_m", "σ X", "m"],
  ["e_y", "est.y_m", "est. Y", "m"], ["e_y_sd", "est.y_std_m", "σ Y", "m"],
  ["e_bax", "est.accel_bias_m_s2[0]", "bias a_x", "m/s²"], ["e_bay", "est.accel_bias_m_s2[1]", "bias a_y", "m/s²"],
  ["e_bax_sd", "est.accel_bias_std_m_s2[0]", "σ bias a_x", "m/s²"],
  ["e_bay_sd", "est.accel_bias_std_m_s2[1]", "σ bias a_y", "m/s²"],
  ["e_bgz", "est.gyro_bias_z_rad_s", "bias ω_z", "rad/s"], ["e_bgz_sd", "est.gyro_bias_z_std_rad_s", "σ bias ω_z", "rad/s"],
  ["e_iax", "est.innovation[0]", "innov. a_x", "m/s²"], ["e_iay", "est.innovation[1]", "innov. a_y", "m/s²"],
  ["e_igz", "est.innovation[2]", "innov. ω_z", "rad/s"],
  ["e_iax_sd", "est.innovation_std[0]", "σ innov. a_x", "m/s²"], ["e_iay_sd", "est.innovation_std[1]", "σ innov. a_y", "m/s²"],
  ["e_igz_sd", "est.innovation_std[2]", "σ innov. ω_z", "rad/s"],
  ["e_nis", "est.nis", "NIS", ""],
];

/** The board fills these itself (unwrapped headings in degrees). */
const OWN = new Set(["p_head", "e_head", "e_head_sd"]);

/** @param {string} path */
function getter(path) {
  const m = /^(\w+)(?:\.(\w+))?((?:\[\d\])*)$/.exec(path);
  if (!m) throw new Error(`bad field path ${path}`);
  const [, a, b, idx] = m;
  const at = [...idx.matchAll(/\[(\d)\]/g)].map(x => +x[1]);
  return /** @param {Sample} s */ s => {
    /** @type {*} */
    let v = /** @type {*} */ (s)[a];
    if (b !== undefined) v = v === null || v === undefined ? undefined : v[b];
    for (const i of at) v = Array.isArray(v) ? v[i] : undefined;
    return typeof v === "number" ? v : NaN;
  };
}

/** @type {Field[]} */
export const FIELDS = TABLE.map(([id, path, label, unit]) => ({
  id, path, label, unit, group: GROUPS[path.split(".")[0].replace(/\[.*/, "")] || "robot",
  get: OWN.has(id) ? null : getter(path),
}));

/** @type {Map<string, Field>} */
export const FIELD_BY_ID = new Map(FIELDS.map(f => [f.id, f]));

/** The groups in the order the picker lists them. */
export const FIELD_GROUPS = [...new Set(FIELDS.map(f => f.group))];
