"""Index layout of the packed arrays the kernels read (written once, used by packer and kernels).

P: model parameters (``model.pack.pack_params``); G: a gait or held pose
(``model.pack.pack_gait``); OUT: the channels of one output sample; SUM: per-run summary.
"""

# --- P: model parameters ------------------------------------------------------------------
RHO = 0  # water density, kg/m^3
CHORD = 1  # fin chord c, m
FORCE_SCALE = 2  # multiplier on the fins' hydrodynamic force
XP = 3  # pivot x, m
DP = 4  # pivot lateral offset d, m
MX = 5  # m_b + m_ax, kg
MY = 6  # m_b + m_ay, kg
IZ = 7  # I_z + I_az, kg m^2
MAX_ADDED = 8  # m_ax, kg (Munk moment)
MAY_ADDED = 9  # m_ay, kg (Munk moment)
DRAG_X = 10  # 1/2 rho Cd A_frontal (0 when body drag is off), kg/m
DRAG_Y = 11  # 1/2 rho Cd_lat l d, kg/m
DRAG_N = 12  # 1/2 rho Cd_lat d (x1^4 + x2^4)/4, kg m^2
IMU_X = 13
IMU_Y = 14
IMU_Z = 15
GRAVITY = 16
FIN_AM = 17  # rho pi c^2 / 4 when fin added mass is on, else 0, kg/m
FACES = 18  # 1 (paper) or 2 faces for skin friction
MUNK = 19  # 1.0 when the Munk moment is on
SMOOTH_STROKE = 20
IDLE_BLADES = 21
SMOOTH_CN = 22
MASS = 23  # m_b alone (eq 28)
FIN_S1 = 24  # int s_bar ds over the plate, m^2 (the fin's added mass: its impulse's moments)
FIN_S2 = 25  # int s_bar^2 ds over the plate, m^3
LAG = 26  # servos.lag_s: the fins follow their commands this much later, s
N_P = 27

# --- G: gait (MODE_ROW) or held pose (MODE_HOLD) ---------------------------------------------
MODE = 0
FREQ = 1
B1 = 2  # phase where idle 1 starts (tr_pwr)
B2 = 3  # phase where the recovery starts
B3 = 4  # phase where idle 2 starts
GAMMA0 = 5
GAMMA1 = 6
BETA_PWR = 7
BETA_REC = 8
SCALE_L = 9
SCALE_R = 10
PLANE = 11
HOLD_L1 = 12  # held joint angles theta_1..3 of the left fin, then the right
HOLD_L2 = 13
HOLD_L3 = 14
HOLD_R1 = 15
HOLD_R2 = 16
HOLD_R3 = 17
RATE_L2 = 18  # MODE_DIRECT: the joint rates (and theta2's acceleration) with the angles above
ACC_L2 = 19
RATE_L3 = 20
RATE_R2 = 21
ACC_R2 = 22
RATE_R3 = 23
DIRECT_BLADES = 24  # MODE_DIRECT: 1 the fins stroke (blade elements on), 0 an idle
COS1_L = 25  # cos and sin of each fin's theta1 (the stroke plane, or the held angle): packed once,
SIN1_L = 26  # not computed at every evaluation
COS1_R = 27
SIN1_R = 28
N_G = 29

MODE_ROW = 0.0
MODE_HOLD = 1.0
MODE_DIRECT = 2.0  # the fins driven angle by angle (a simulated servo's own response), blades on

# --- methods ------------------------------------------------------------------------------
METHODS = {"euler": 0, "rk2": 1, "rk4": 2}

# --- OUT: channels of one output sample ----------------------------------------------------
OUT_NAMES = (
    "t_s",
    "phase",
    "gamma_left_rad",
    "gamma_right_rad",
    "beta_left_rad",
    "beta_right_rad",
    "theta_l1_rad",
    "theta_l2_rad",
    "theta_l3_rad",
    "theta_r1_rad",
    "theta_r2_rad",
    "theta_r3_rad",
    "X_N",
    "Y_N",
    "Z_N",
    "K_Nm",
    "M_Nm",
    "N_Nm",
    "Fn_left_N",
    "Fs_left_N",
    "Fc_left_N",
    "Fa_left_N",
    "Fn_right_N",
    "Fs_right_N",
    "Fc_right_N",
    "Fa_right_N",
    "du_dt_m_s2",
    "dv_dt_m_s2",
    "dr_dt_rad_s2",
    "quasi_static_accel_m_s2",
    "u_m_s",
    "v_m_s",
    "r_rad_s",
    "x_m",
    "y_m",
    "psi_rad",
    "imu_ax_m_s2",
    "imu_ay_m_s2",
    "imu_az_m_s2",
    "imu_gx_rad_s",
    "imu_gy_rad_s",
    "imu_gz_rad_s",
    "Fx_left_N",
    "Fy_left_N",
    "Fx_right_N",
    "Fy_right_N",
    "P_fins_W",
)
N_OUT = len(OUT_NAMES)
OUT = {name: i for i, name in enumerate(OUT_NAMES)}
O_IMU_AX = OUT["imu_ax_m_s2"]  # the channels a schedule replay keeps (calibration)
O_IMU_AY = OUT["imu_ay_m_s2"]
O_IMU_GZ = OUT["imu_gz_rad_s"]

# --- SUM: per-run summary, accumulated at every sub-step --------------------------------------
SUM_PEAK_THRUST = 0  # max X over every force evaluation at a sub-step start, N
SUM_PEAK_ACCEL = 1  # max du/dt at the same points, m/s^2
SUM_CYCLE_DIST = 2  # integral of speed over the cycle in progress, m
SUM_CYCLE_TIME = 3  # time into the cycle in progress, s
SUM_LAST_MEAN = 4  # mean speed over the last complete cycle, m/s (NaN until one ends)
SUM_CYCLES = 5  # complete cycles so far
SUM_CYCLE_U = 6  # integrals over the cycle in progress: of u (m), r (rad) and the fins' power (J)
SUM_CYCLE_R = 7
SUM_CYCLE_E = 8
SUM_LAST_U = 9  # means over the last complete cycle: u (m/s), r (rad/s), power (W)
SUM_LAST_R = 10
SUM_LAST_POWER = 11
SUM_PREV_MEAN = 12  # mean speed of the cycle before the last one, m/s (NaN until two ended)
SUM_TIME = 13  # time integrated so far, s
SUM_LAST_END = 14  # SUM_TIME when the last complete cycle ended, s
SUM_EDGE_U = 15  # the state (u, v, r) at the end of the last complete cycle
SUM_EDGE_V = 16
SUM_EDGE_R = 17
N_SUM = 18

# --- S: state ------------------------------------------------------------------------------
STATE_NAMES = ("u_m_s", "v_m_s", "r_rad_s", "x_m", "y_m", "psi_rad")
N_STATE = 6

# --- Lanes: how the compiled kernels lay out a block of members ------------------------------
# Every array the numba kernels read holds LANES members side by side: slot ``s`` of lane ``l``
# is element ``s * LANES + l`` (``model.backend`` injects ``at``). A loop over the lanes of a
# block is then a loop over consecutive doubles, which the compiler turns into SIMD.
LANES = 8

# Z: the scratch rows of one block: body states, a rate row per Runge-Kutta stage (du, dv, dr,
# dx, dy, dpsi, then the force X and the fins' power), the sub-step's plan, both fins' poses
# and summed element loads, the steady-state driver's rows. Every kernel addresses them by
# these constants only, so the compiler sees that the lanes of a loop never overlap.
N_RATE = 8
N_POSE = 28  # see model._kernels_physics.fin_pose
N_LOADS = 5  # see model._kernels_physics.fin_loads
Z_STATE = 0  # u v r x y psi
Z_NEW = 6  # the state at the step's end
Z_TMP = 12  # a stage's state (lane_rates reads its body state here)
Z_RATE = 18  # lane_rates writes here
Z_K1 = Z_RATE + N_RATE
Z_K2 = Z_K1 + N_RATE
Z_K3 = Z_K2 + N_RATE
Z_K4 = Z_K3 + N_RATE
Z_PHASE = Z_K4 + N_RATE
Z_LEFT = Z_PHASE + 1  # time left of the step
Z_SEG = Z_PHASE + 2  # the sub-step's segment
Z_H = Z_PHASE + 3  # its length
Z_REACH = Z_PHASE + 4  # 1.0 if it ends on the segment's end
Z_END = Z_PHASE + 5  # the segment's end (phase)
Z_EVAL = Z_PHASE + 6  # the phase at which lane_rates evaluates
Z_POSE_L = Z_PHASE + 7
Z_POSE_R = Z_POSE_L + N_POSE
Z_LOADS_L = Z_POSE_R + N_POSE
Z_LOADS_R = Z_LOADS_L + N_LOADS
Z_STEADY = Z_LOADS_R + N_LOADS  # N_STEADY rows: see model._kernels_drivers.steady_check
N_STEADY = 12
Z_KIN = Z_STEADY + N_STEADY  # 1.0: the poses' time-only rows hold the phase the lane is at
N_Z = Z_KIN + 1
