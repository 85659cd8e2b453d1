"""The twin's state as an estimate: an unscented Kalman filter whose process model is the live
stepper (docs/model.md, "The estimator").

The model predicts, the IMU corrects: every sample of the accelerometer (x, y: specific force
at the IMU's lever arm) and the gyro (z) updates the body's surge, sway, yaw rate, heading and
position and the three sensor biases, each with its standard deviation; a position fix (a video
track) updates X and Y. The process model is :class:`model.stepper.Stepper` itself: the same
schedule of gaits and holds (``servos.lag_s`` included), the same phase lock to the phase the
robot reports, the same kernels; its 2n + 1 sigma points are stepped together, one SIMD lane
each (``model._sigma``), not one Python call each.

Usage by the live predictor (``app/predictor.py``), once per ``$IMU`` line::

    from model.estimator import Estimator, EstimatorNoise, FaultDetector

    est = Estimator(params, EstimatorNoise())       # or noise from the profile
    faults = FaultDetector()
    # an acked gait / hold: the same call as the stepper's
    est.schedule(gait, t_effective_s)               # est.schedule(Hold(angles), t_s)
    # every IMU line (robot time, the phase it reports or None, SI units, body axes):
    inn = est.update_imu(imu.t_s, imu.ax, imu.ay, imu.gz, phase=imu.phase)
    e = est.state                                   # Estimate: u, v, r, psi, X, Y, biases, speed, each +- std
    for event in faults.consume(inn):               # FaultEvent: a channel's innovation beyond 4 sigma
        ...                                         # for 2 s, and again when it clears
    # the stream: e.speed_m_s, e.speed_std_m_s, e.u_m_s, e.u_std_m_s, ... and per channel
    # inn.value (innovation), inn.std (its predicted std), inn.nis; the header's verdict over the
    # fidelity window: nis_windows(times, nis_values, window_s)[-1].verdict
    # a profile switch keeps the body's state (and takes the profile's fitted biases if it has them):
    est.set_params(new_params, biases=(bax, bay, bgz), biases_std=(sax, say, sgz))
    # a reboot (the robot's clock ran backwards) restarts the filter by itself; a link change:
    est.reset(t_s)
    # while the predictor does not know what the fins do (``known`` False: a gait the host did not
    # send), do not feed update_imu: the model would be wrong by construction; est.reset(t_s) when a
    # known motion begins.

The sensor constants ``ACCEL_LSB_M_S2`` and ``GYRO_LSB_RAD_S`` (and the noise defaults in
:class:`EstimatorNoise`) are the simulated robot's parts' (``app/link/sim/truth.py`` has the same
numbers: it may import them from here).

The open-loop prediction stays the stepper's: the estimator does not replace it.
Offline, ``Estimator(..., record=True)`` fed a session's samples (and its track through
:meth:`Estimator.update_position`) gives :meth:`Estimator.smooth`, the unscented
Rauch-Tung-Striebel smoother's path.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from model import _layout as L
from model import _sigma as S
from model._typing import FloatArray
from model.backend import Backend
from model.params import FishParams
from model.simulate import State, new_accumulator
from model.stepper import Motion, Prediction, Stepper

ACCEL_LSB_M_S2 = 3.3 / 1023 / 0.330 * 9.80665  # ADXL335 (330 mV/g at 3.3 V) on a 10-bit ADC, ~0.0959
GYRO_LSB_RAD_S = 8.75e-3 * math.pi / 180  # L3G4200D at 250 dps full scale
STATE_NAMES = (
    "u_m_s",
    "v_m_s",
    "r_rad_s",
    "x_m",
    "y_m",
    "psi_rad",
    "accel_bias_x_m_s2",
    "accel_bias_y_m_s2",
    "gyro_bias_z_rad_s",
    "force_scale",
)
DISTURBANCE_NAMES = (
    "surge_force_m_s2",
    "sway_force_m_s2",
    "yaw_moment_rad_s2",  # fast: Gauss-Markov
    "surge_offset_m_s2",
    "yaw_offset_rad_s2",
)  # slow: random walks


def state_names(estimate_force_scale: bool, disturbances: bool = True) -> tuple[str, ...]:
    """The state vector's names: the body, the biases, the force scale if estimated, then the
    unmodelled accelerations (``DISTURBANCE_NAMES``) unless told the model is the robot."""
    return (*STATE_NAMES[: 10 if estimate_force_scale else 9], *(DISTURBANCE_NAMES if disturbances else ()))


CHANNELS = ("accel_x", "accel_y", "gyro_z")
FOUR_SIGMA = 4.0


@dataclass(frozen=True)
class EstimatorNoise:
    """The filter's noise model (SI; a profile may carry its own, a fit's residuals give it).

    Measurement: each channel's white noise (one standard deviation per sample) and its
    quantisation step; the variance is noise^2 + lsb^2 / 12 (a quantiser's error, uniform over a
    step, when the signal moves through several steps or the noise dithers it).

    Process (continuous-time spectral densities, so that the filter means the same at 100 Hz and
    1 kHz; over an interval dt each adds density * dt to the variance): unmodelled forces on the
    body (white accelerations of surge, sway and yaw: a hand, a wall, a tether, a model that is
    not quite the fish), small ones on the pose (the kinematics are exact), the biases' and the
    force scale's random walks.

    Unmodelled accelerations (docs/model.md, "Unmodelled forces"): what the model's form gets
    wrong. Fast ones of surge, sway and yaw, each a first-order Gauss-Markov process of
    stationary standard deviation ``*_force_*`` and correlation time ``disturbance_time_s``
    (the stroke-phase shape of a fin's force that the blade elements miss: they let the
    innovations stay white, and a real push, a force, is followed at once); slow ones of surge
    and yaw, random walks from an initial spread (a mean thrust or turning moment the model does
    not have: what a profile fitted on another day, or on no robot at all, leaves). The accelerometer
    reads them; so they are how the estimate follows a robot the model does not represent,
    and why the speed's spread stays honest where the IMU cannot see it (a steady swim's mean
    thrust is not measured by any accelerometer: docs/model.md, "What it cannot observe").
    Defaults: what the default ``sim://`` robot (the MuJoCo fish) leaves of a fitted profile.

    Initial: one standard deviation of the state at a start or a reset (the body starts at rest
    where the stepper starts, the biases at zero).
    """

    accel_noise_m_s2: float = 0.03
    accel_lsb_m_s2: float = ACCEL_LSB_M_S2
    gyro_noise_rad_s: float = 0.0015
    gyro_lsb_rad_s: float = GYRO_LSB_RAD_S
    surge_accel_m2_s3: float = 1e-4  # (m/s^2)^2 / Hz: u wanders sqrt(this) m/s in 1 s
    sway_accel_m2_s3: float = 1e-7  # small: sway feeds the yaw rate (the Munk moment)
    yaw_accel_rad2_s3: float = 1e-7
    pose_m2_s: float = 1e-8  # X and Y
    heading_rad2_s: float = 1e-8
    accel_bias_walk_m2_s5: float = 1e-4  # (m/s^2)^2 / s: 0.01 m/s^2 per sqrt(s) (the levelled offset moves)
    gyro_bias_walk_rad2_s3: float = 1e-8  # (rad/s)^2 / s: 1e-4 rad/s per sqrt(s)
    force_scale_walk_per_s: float = 1e-4  # (1)^2 / s: 0.01 per sqrt(s), when estimated
    surge_force_m_s2: float = 0.12  # fast unmodelled accelerations: stationary std
    sway_force_m_s2: float = 0.05
    yaw_moment_rad_s2: float = 0.45
    disturbance_time_s: float = 0.07  # their correlation time
    surge_offset_walk_m2_s5: float = 1e-6  # slow ones: (m/s^2)^2 / s
    yaw_offset_walk_rad2_s5: float = 1e-5  # (rad/s^2)^2 / s
    initial_surge_offset_m_s2: float = 0.01
    initial_yaw_offset_rad_s2: float = 0.05
    initial_speed_m_s: float = 0.05
    initial_sway_m_s: float = 0.005
    initial_yaw_rate_rad_s: float = 0.01
    initial_position_m: float = 0.01
    initial_heading_rad: float = 0.02
    initial_accel_bias_m_s2: float = 0.1
    initial_gyro_bias_rad_s: float = 0.01
    initial_force_scale: float = 0.2
    reopen_speed_m_s: float = 0.3  # after a model switch: surge and sway as uncertain as a fish's range

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"EstimatorNoise.{name} must be a number >= 0, not {value!r}")
        for name in ("accel_noise_m_s2", "gyro_noise_rad_s"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"EstimatorNoise.{name} must be > 0")

    @property
    def measurement_variance(self) -> FloatArray:
        """Variance of accel x, accel y, gyro z per sample, as a signal that moves through
        several steps sees it: noise^2 + lsb^2 / 12."""
        return self.white_variance + self.lsb**2 / 12.0

    @property
    def white_variance(self) -> FloatArray:
        """The white noise's variance of accel x, accel y, gyro z (before the quantiser)."""
        return np.array([self.accel_noise_m_s2**2, self.accel_noise_m_s2**2, self.gyro_noise_rad_s**2])

    @property
    def lsb(self) -> FloatArray:
        """The quantisation steps of accel x, accel y, gyro z."""
        return np.array([self.accel_lsb_m_s2, self.accel_lsb_m_s2, self.gyro_lsb_rad_s])

    def process_density(self, n: int, disturbances: bool = True) -> np.ndarray:
        """The diagonal of the process noise's spectral density for a state of ``n`` (the force
        scale in it when ``n`` counts it): a Gauss-Markov process of std s and time tau has the
        density 2 s^2 / tau."""
        q = [
            self.surge_accel_m2_s3,
            self.sway_accel_m2_s3,
            self.yaw_accel_rad2_s3,
            self.pose_m2_s,
            self.pose_m2_s,
            self.heading_rad2_s,
            self.accel_bias_walk_m2_s5,
            self.accel_bias_walk_m2_s5,
            self.gyro_bias_walk_rad2_s3,
            self.force_scale_walk_per_s,
        ]
        tau = max(self.disturbance_time_s, 1e-6)
        d = [
            2 * self.surge_force_m_s2**2 / tau,
            2 * self.sway_force_m_s2**2 / tau,
            2 * self.yaw_moment_rad_s2**2 / tau,
            self.surge_offset_walk_m2_s5,
            self.yaw_offset_walk_rad2_s5,
        ]
        return np.array(q[: n - S.N_DIST] + d) if disturbances else np.array(q[:n])

    def initial_std(self, n: int, disturbances: bool = True) -> np.ndarray:
        s = [
            self.initial_speed_m_s,
            self.initial_sway_m_s,
            self.initial_yaw_rate_rad_s,
            self.initial_position_m,
            self.initial_position_m,
            self.initial_heading_rad,
            self.initial_accel_bias_m_s2,
            self.initial_accel_bias_m_s2,
            self.initial_gyro_bias_rad_s,
            self.initial_force_scale,
        ]
        d = [
            self.surge_force_m_s2,
            self.sway_force_m_s2,
            self.yaw_moment_rad_s2,
            self.initial_surge_offset_m_s2,
            self.initial_yaw_offset_rad_s2,
        ]
        return np.array(s[: n - S.N_DIST] + d) if disturbances else np.array(s[:n])


@dataclass(frozen=True)
class Unscented:
    """The sigma points' spread (the scaled unscented transform: lambda = alpha^2 (n + kappa) - n,
    points at the mean +- sqrt(n + lambda) times the covariance's Cholesky columns; weights
    lambda / (n + lambda) for the mean, 1 / (2 (n + lambda)) for the others, plus
    1 - alpha^2 + beta on the mean's covariance weight). The defaults put every weight above 0
    (so every propagated covariance stays positive semi-definite): alpha 1, beta 0, kappa 1."""

    alpha: float = 1.0
    beta: float = 0.0
    kappa: float = 1.0

    def weights(self, n: int) -> tuple[float, np.ndarray, np.ndarray]:
        lam = self.alpha**2 * (n + self.kappa) - n
        c = n + lam
        if c <= 0:
            raise ValueError("Unscented: n + lambda must be > 0")
        wm = np.full(2 * n + 1, 0.5 / c)
        wc = wm.copy()
        wm[0] = lam / c
        wc[0] = lam / c + 1.0 - self.alpha**2 + self.beta
        return math.sqrt(c), wm, wc


@dataclass(frozen=True)
class Estimate:
    """The estimated state at ``t_s``, each value with one standard deviation (``*_std``)."""

    t_s: float
    u_m_s: float
    u_std_m_s: float
    v_m_s: float
    v_std_m_s: float
    r_rad_s: float
    r_std_rad_s: float
    psi_rad: float
    psi_std_rad: float
    x_m: float
    x_std_m: float
    y_m: float
    y_std_m: float
    accel_bias_x_m_s2: float
    accel_bias_x_std_m_s2: float
    accel_bias_y_m_s2: float
    accel_bias_y_std_m_s2: float
    gyro_bias_z_rad_s: float
    gyro_bias_z_std_rad_s: float
    speed_m_s: float
    speed_std_m_s: float
    force_scale: float | None = None  # the multiplier on the profile's, when estimated
    force_scale_std: float | None = None

    @property
    def body(self) -> State:
        """The body's state as the stepper holds it (for a Stepper started from the estimate)."""
        return State(self.u_m_s, self.v_m_s, self.r_rad_s, self.x_m, self.y_m, self.psi_rad)


@dataclass(frozen=True)
class Innovation:
    """One measurement update: per channel the measured value, the predicted one, their
    difference (the innovation), its predicted standard deviation and normalised square; and
    the normalised innovation squared of the whole measurement (chi-square with ``dof``
    degrees of freedom when the filter is consistent)."""

    t_s: float
    channels: tuple[str, ...]
    measured: tuple[float, ...]
    predicted: tuple[float, ...]
    value: tuple[float, ...]
    std: tuple[float, ...]
    nis_channels: tuple[float, ...]
    nis: float

    @property
    def dof(self) -> int:
        return len(self.channels)

    @property
    def normalised(self) -> tuple[float, ...]:
        """Each innovation over its predicted standard deviation."""
        return tuple(v / s for v, s in zip(self.value, self.std, strict=True))


@dataclass(frozen=True)
class Smoothed:
    """A recorded run smoothed (unscented RTS): per instant ``t_s[k]`` the state's mean and
    one standard deviation (columns as ``names``), and the speed with its std."""

    t_s: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    names: tuple[str, ...]
    speed_m_s: np.ndarray
    speed_std_m_s: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        return self.mean[:, self.names.index(name)]


@dataclass
class _Step:
    """One propagation, kept for the smoother: the posterior (x0, P0) at t0, the process noise
    Q, the cross-covariance D of the points before and after, the prediction at t1."""

    t0: float
    t1: float
    x0: np.ndarray
    P0: np.ndarray
    Q: np.ndarray
    D: np.ndarray
    xbar: np.ndarray
    Pbar: np.ndarray


class _Lanes(Stepper):
    """The stepper's schedule and phase lock (inherited, unchanged), its integration done on
    every sigma point at once: ``_integrate`` advances the lanes, not the stepper's own state."""

    def __init__(self, params: FishParams, backend: Backend | None, size: int) -> None:
        self.size = size
        self._ready = False
        super().__init__(params, backend=backend)
        numba = self._backend == "numba"
        self.advance_lanes, self.force_scales = S.for_backend(self._backend)
        self.per, self.counts = S.lane_layout(size)
        blocks = len(self.counts)
        self.states = np.zeros((size, L.N_STATE))
        self.phases = np.zeros(size)
        self.out = np.zeros((size, 2, L.N_OUT))
        acc1 = new_accumulator(1)[0]
        if numba:
            self.Z = np.zeros(L.N_Z * L.LANES)
            self.acc = np.ascontiguousarray(np.tile(np.repeat(acc1, L.LANES), (blocks, 1)))
        else:
            self.Z = np.zeros((L.N_Z, size))
            self.acc = np.ascontiguousarray(np.repeat(acc1[:, None], size, axis=1))
        self.col = 0
        self.stale = False  # a motion began where the lanes last sampled: their sample is the old one's
        self._ready = True
        self._lane_params()

    def _set_params(self, params: FishParams) -> None:
        super()._set_params(params)
        if self._ready:
            self._lane_params()

    def _lane_params(self) -> None:
        if self._backend == "numba":
            self.Pl = np.ascontiguousarray(np.tile(self._P, (len(self.counts), 1)))
        else:
            self.Pl = np.ascontiguousarray(np.repeat(self._P[:, None], self.size, axis=1))

    def _apply_due(self, t: float) -> None:
        pending = len(self._pending)
        super()._apply_due(t)
        if len(self._pending) != pending:
            self.stale = True

    def _integrate(self, t_end: float) -> None:
        duration = t_end - self.t_s
        if duration <= 0.0:
            return
        self.stale = False
        self.phases[:] = self.phase  # a motion that began sets it (at 0), the phase lock too
        n = max(1, int(math.ceil(duration / self._dt - 1e-9)))
        self.phase = float(
            self.advance_lanes(
                self.Pl,
                self._G,
                self._E,
                self._method,
                self.counts,
                self.per,
                self.Z,
                self.acc,
                self.states,
                self.phases,
                duration,
                n,
                self.out,
            )
        )
        self.col = 1
        self.t_s = t_end

    def sample_only(self) -> None:
        """The lanes' samples where they are (no step): for a second update at one instant."""
        self.phases[:] = self.phase
        self.advance_lanes(
            self.Pl,
            self._G,
            self._E,
            self._method,
            self.counts,
            self.per,
            self.Z,
            self.acc,
            self.states,
            self.phases,
            0.0,
            0,
            self.out,
        )
        self.col = 0

    def predict(self) -> Prediction:
        """The mean sigma point's sample (every channel) where the lanes last sampled."""
        return Prediction(self.out[0, self.col])


class Estimator:
    """An unscented Kalman filter on the live stepper. Not thread-safe: one owner calls it.

    ``params``: the model (a profile's); ``noise``: :class:`EstimatorNoise`; ``t_s``, ``initial``:
    where it starts (at rest by default); ``estimate_force_scale``: add a multiplier on the fins'
    force to the state, a slow random walk (a fin that loosens, a battery that sags);
    ``record``: keep every propagation for :meth:`smooth`; ``disturbances``: the unmodelled
    accelerations in the state (the default: a model is never quite its robot; False for a
    robot known to be the model itself, where they would only widen the estimate).
    """

    def __init__(
        self,
        params: FishParams | None = None,
        noise: EstimatorNoise | None = None,
        *,
        t_s: float = 0.0,
        initial: State | None = None,
        estimate_force_scale: bool = False,
        unscented: Unscented | None = None,
        backend: Backend | None = None,
        record: bool = False,
        disturbances: bool = True,
    ) -> None:
        self.noise = noise or EstimatorNoise()
        self.disturbances = disturbances
        self.names = state_names(estimate_force_scale, disturbances)
        self.n = len(self.names)
        self._i_d = self.n - S.N_DIST if disturbances else -1
        self.estimates_force_scale = estimate_force_scale
        self.unscented = unscented or Unscented()
        self._gamma, self._wm, self._wc = self.unscented.weights(self.n)
        m = 2 * self.n + 1
        self._run_of, self._lane_of = S.lanes_needed(self.n, estimate_force_scale)
        self._lanes = _Lanes(params or FishParams(), backend, len(self._run_of))
        self._lever()
        n = self.n
        self._sig = np.zeros((m, n))
        self._sigf = np.zeros((m, n))
        self._zs = np.zeros((m, S.N_MEAS))
        self._chol = np.zeros((n, n))
        self._work = np.zeros((n, n))
        self._zbar = np.zeros(S.N_MEAS)
        self._Szz = np.zeros((S.N_MEAS, S.N_MEAS))
        self._Pxz = np.zeros((n, S.N_MEAS))
        self._D = np.zeros((n, n))
        self._S = np.zeros((S.N_MEAS, S.N_MEAS))
        self._Sinv = np.zeros((S.N_MEAS, S.N_MEAS))
        self._gain = np.zeros((n, S.N_MEAS))
        self._innov = np.zeros(10)
        self._zin = np.zeros(S.N_MEAS)
        self._R = self.noise.white_variance
        self._lsb = self.noise.lsb
        self._q = self.noise.process_density(n, disturbances)
        self.record = record
        self.history: list[_Step] = []
        self.diverged = 0  # restarts after a non-finite update
        self.x: np.ndarray = np.zeros(n)
        self.P: FloatArray = np.zeros((n, n))
        self.reset(t_s, initial)

    # --- configuration ------------------------------------------------------------------
    @property
    def params(self) -> FishParams:
        return self._lanes.params

    def set_params(
        self,
        params: FishParams,
        *,
        reopen: bool = True,
        biases: tuple[float, float, float] | None = None,
        biases_std: tuple[float, float, float] | None = None,
    ) -> None:
        """Change the model (a profile switch) and keep the body's state and the motion (a
        force-scale state is a multiplier on the new profile's). What the old model made the
        filter sure of is not kept: with ``reopen`` (the default) the velocities', the biases'
        and the force scale's variances are raised back to at least their initial ones (the
        pose's are kept), so that a wrong model's biases (a wrong model is explained by wrong
        biases) are unlearnt in seconds, not over the random walk's minutes. The unmodelled
        accelerations are the old model's errors, not the robot's: they start again from zero
        with their initial spread. ``biases``: the new profile's (accel x, accel y: m/s^2; gyro
        z: rad/s), a fit's, as the biases' means (with ``biases_std``, or the initial spread)."""
        self._lanes.set_params(params)
        self._lever()
        if reopen:
            self._reopen()
        if self.disturbances:
            idx = list(range(self._i_d, self.n))
            x, P = self.x.copy(), self.P.copy()
            x[idx] = 0.0
            P[idx, :] = 0.0
            P[:, idx] = 0.0
            P[idx, idx] = self.noise.initial_std(self.n)[idx] ** 2
            self.x, self.P = x, P
        if biases is not None:
            self.set_biases(*biases, std=biases_std)
        self._fresh = False

    def _lever(self) -> None:
        pos = self.params.body.imu_position_m
        self._imu_x, self._imu_y = float(pos[0]), float(pos[1])

    def _linear(self, dt: float) -> tuple[float, float]:
        """(tau (1 - exp(-dt / tau)), exp(-dt / tau)): what a fast unmodelled acceleration adds
        to its velocity over ``dt``, and its decay."""
        tau = max(self.noise.disturbance_time_s, 1e-6)
        decay = math.exp(-dt / tau)
        return tau * (1.0 - decay), decay

    def set_biases(
        self,
        accel_x_m_s2: float,
        accel_y_m_s2: float,
        gyro_z_rad_s: float,
        std: tuple[float, float, float] | None = None,
    ) -> None:
        """Take these as the biases' means (a profile's, a fit's) with standard deviations ``std``
        (default: the initial ones), uncorrelated with the rest."""
        idx = [S.I_BAX, S.I_BAY, S.I_BGZ]
        x = self.x.copy()
        x[idx] = (accel_x_m_s2, accel_y_m_s2, gyro_z_rad_s)
        P = self.P.copy()
        P[idx, :] = 0.0
        P[:, idx] = 0.0
        spread = np.asarray(std) if std is not None else self.noise.initial_std(self.n, self.disturbances)[idx]
        P[idx, idx] = spread**2
        self.x, self.P = x, P
        self._fresh = False

    def _reopen(self) -> None:
        floor = self.noise.initial_std(self.n, self.disturbances) ** 2
        floor[0] = floor[1] = max(floor[0], self.noise.reopen_speed_m_s**2)
        keep = np.array([i in (3, 4, 5) or 0 <= self._i_d <= i < self._i_d + 3 for i in range(self.n)])
        var = np.diag(self.P)
        scale = np.where(keep, 1.0, np.sqrt(np.maximum(floor, var) / np.maximum(var, 1e-300)))
        self.P = self.P * np.outer(scale, scale)  # the correlations kept, the spread widened

    def set_noise(self, noise: EstimatorNoise) -> None:
        """Change the noise model and keep the state."""
        self.noise = noise
        self._R = noise.white_variance
        self._lsb = noise.lsb
        self._q = noise.process_density(self.n, self.disturbances)
        self._fresh = False

    def reset(self, t_s: float = 0.0, state: State | None = None) -> None:
        """Start again at robot time ``t_s`` at rest (or at ``state``) with the initial
        covariance and zero biases; keep the motion (as the stepper does)."""
        self._lanes.reset(t_s)
        self.t_s = float(t_s)
        self.x = np.zeros(self.n)
        self.x[: S.N_BODY] = (state or State()).as_array()
        if self.estimates_force_scale:
            self.x[S.I_K] = 1.0
        self.P = np.diag(self.noise.initial_std(self.n, self.disturbances) ** 2)
        self._spare = (np.zeros(self.n), np.zeros((self.n, self.n)))
        self._fresh = False  # the lanes' moments are those of the current (x, P) at t_s
        self.resets = getattr(self, "resets", -1) + 1
        self.history = []

    # --- the schedule: the stepper's ------------------------------------------------------
    def schedule(self, motion: Motion, t_effective_s: float) -> None:
        """As :meth:`model.stepper.Stepper.schedule`: the robot commands ``motion`` at robot time
        ``t_effective_s``; the fins begin it ``servos.lag_s`` later."""
        self._lanes.schedule(motion, t_effective_s)
        self._fresh = False

    @property
    def motion(self) -> Motion:
        return self._lanes.motion

    @property
    def phase(self) -> float:
        return self._lanes.phase

    @property
    def upcoming(self) -> list[tuple[float, Motion]]:
        return self._lanes.upcoming

    # --- prediction ---------------------------------------------------------------------
    def predict_to(self, t_s: float, phase: float | None = None) -> None:
        """Propagate the estimate to robot time ``t_s`` through the model (the sigma points in
        lanes), with the phase the robot reported there (as :meth:`Stepper.advance`). A clock
        that runs backwards (a reboot) restarts the filter at rest."""
        t_s = float(t_s)
        lanes = self._lanes
        if t_s < self.t_s - 1e-9:
            self.reset(t_s)
        dt = t_s - self.t_s
        if dt <= 0.0:
            if phase is not None:
                lanes.advance(self.t_s, phase)  # the phase lock alone
            return
        qdt = self._q * dt
        x0, P0 = self.x, self.P
        S.sigma_points(
            x0,
            P0,
            qdt,
            self._gamma,
            self._sig,
            self._chol,
            self._work,
            lanes.states,
            lanes.phases,
            lanes.phase,
            self._run_of,
        )
        if self.estimates_force_scale:
            lanes.force_scales(self._sig, lanes.Pl, self.params.fin.force_scale, lanes.per)
        lanes.advance(t_s, phase)
        if lanes.stale:  # a motion began at t_s: the measurement is the new one's (as the stepper's)
            lanes.sample_only()
        x, P = self._spare  # two buffers in turn: no allocation per sample
        gain, decay = self._linear(dt)
        S.moments(
            self._sig,
            x0,
            lanes.states,
            lanes.out,
            lanes.col,
            self._lane_of,
            self._wm,
            self._wc,
            self._sigf,
            self._zs,
            x,
            P,
            self._zbar,
            self._Szz,
            self._Pxz,
            self._D,
            self._i_d,
            gain,
            decay,
            dt,
            self._imu_x,
            self._imu_y,
        )
        if self.record:
            self.history.append(
                _Step(self.t_s, t_s, x0.copy(), P0.copy(), np.diag(qdt), self._D.copy(), x.copy(), P.copy())
            )
        self._spare = (x0, P0)
        self.x, self.P = x, P
        self.t_s = t_s
        self._fresh = True

    def _measurement_moments(self) -> None:
        """The predicted measurement's moments at the current (x, P), without a step."""
        lanes = self._lanes
        zero = np.zeros(self.n)
        S.sigma_points(
            self.x,
            self.P,
            zero,
            self._gamma,
            self._sig,
            self._chol,
            self._work,
            lanes.states,
            lanes.phases,
            lanes.phase,
            self._run_of,
        )
        if self.estimates_force_scale:
            lanes.force_scales(self._sig, lanes.Pl, self.params.fin.force_scale, lanes.per)
        lanes.sample_only()
        x, P = self._spare
        S.moments(
            self._sig,
            self.x,
            lanes.states,
            lanes.out,
            lanes.col,
            self._lane_of,
            self._wm,
            self._wc,
            self._sigf,
            self._zs,
            x,
            P,
            self._zbar,
            self._Szz,
            self._Pxz,
            self._D,
            self._i_d,
            0.0,
            1.0,
            0.0,
            self._imu_x,
            self._imu_y,
        )
        self._fresh = True

    # --- updates ------------------------------------------------------------------------
    def update_imu(
        self, t_s: float, ax_m_s2: float, ay_m_s2: float, gz_rad_s: float, phase: float | None = None
    ) -> Innovation:
        """One IMU sample at robot time ``t_s`` (specific force x, y at the IMU, m/s^2; yaw rate,
        rad/s; body axes): propagate to it and correct. Returns the innovation."""
        t_s = float(t_s)
        if t_s != self.t_s:
            self.predict_to(t_s, phase)
        elif phase is not None:
            self._lanes.advance(self.t_s, phase)
        if not self._fresh:
            self._measurement_moments()
        z = self._zin
        z[0] = ax_m_s2
        z[1] = ay_m_s2
        z[2] = gz_rad_s
        x, P = self._spare
        S.update(
            self.x,
            self.P,
            self._zbar,
            self._Szz,
            self._Pxz,
            self._R,
            self._lsb,
            z,
            x,
            P,
            self._S,
            self._Sinv,
            self._gain,
            self._innov,
        )
        self._spare = (self.x, self.P)
        self.x, self.P = x, P
        self._fresh = False
        v = self._innov.tolist()
        if not math.isfinite(v[9]):  # the filter diverged (a sample it could not explain at all)
            self.diverged += 1
            self.reset(self.t_s)
        return Innovation(
            self.t_s,
            CHANNELS,
            (float(ax_m_s2), float(ay_m_s2), float(gz_rad_s)),
            tuple(self._zbar.tolist()),
            (v[0], v[1], v[2]),
            (v[3], v[4], v[5]),
            (v[6], v[7], v[8]),
            v[9],
        )

    def update_position(self, x_m: float, y_m: float, sigma_m: float, t_s: float | None = None) -> Innovation:
        """A position fix (tank X, Y; one standard deviation ``sigma_m`` each) at robot time
        ``t_s`` (default: now). The measurement is linear, so the update is Kalman's own."""
        if t_s is not None and float(t_s) != self.t_s:
            self.predict_to(t_s)
        if not sigma_m > 0.0:
            raise ValueError("sigma_m must be > 0")
        x, P = self._spare
        v = self._innov
        S.update_xy(self.x, self.P, 3, 4, float(x_m), float(y_m), float(sigma_m) ** 2, x, P, v)
        self._spare = (self.x, self.P)
        self.x, self.P = x, P
        self._fresh = False
        w = v[:7].tolist()
        return Innovation(
            self.t_s,
            ("x", "y"),
            (float(x_m), float(y_m)),
            (float(x_m) - w[0], float(y_m) - w[1]),
            (w[0], w[1]),
            (w[2], w[3]),
            (w[4], w[5]),
            w[6],
        )

    # --- the estimate -------------------------------------------------------------------
    @property
    def mean(self) -> np.ndarray:
        """The state vector (``names``)."""
        return self.x.copy()

    @property
    def covariance(self) -> np.ndarray:
        return self.P.copy()

    @property
    def std(self) -> FloatArray:
        """One standard deviation of each state (``names``)."""
        return np.sqrt(np.maximum(np.diag(self.P), 0.0))

    @property
    def state(self) -> Estimate:
        return estimate_of(self.t_s, self.x, self.P, self.estimates_force_scale)

    # --- offline ------------------------------------------------------------------------
    def smooth(self) -> Smoothed:
        """The recorded run (``record=True``) smoothed backwards from the current estimate: the
        unscented Rauch-Tung-Striebel smoother. Instant k is the start of propagation k, then
        the current time."""
        return rts_smooth(self.history, self.x, self.P, self.names)


def speed_of(x: np.ndarray, P: np.ndarray) -> tuple[float, float]:
    """Speed hypot(u, v) and its std, to first order (about the mean; at rest, the root of the
    mean of u^2 + v^2's variance terms)."""
    u, v = float(x[0]), float(x[1])
    s = math.hypot(u, v)
    if s < 1e-9:
        return s, math.sqrt(max(P[0, 0] + P[1, 1], 0.0) / 2.0)
    j0, j1 = u / s, v / s
    var = j0 * j0 * P[0, 0] + 2 * j0 * j1 * P[0, 1] + j1 * j1 * P[1, 1]
    return s, math.sqrt(max(var, 0.0))


def estimate_of(t_s: float, x: np.ndarray, P: np.ndarray, k: bool = False) -> Estimate:
    sd = np.sqrt(np.maximum(np.diag(P), 0.0))
    speed, speed_std = speed_of(x, P)
    return Estimate(
        t_s=float(t_s),
        u_m_s=float(x[0]),
        u_std_m_s=float(sd[0]),
        v_m_s=float(x[1]),
        v_std_m_s=float(sd[1]),
        r_rad_s=float(x[2]),
        r_std_rad_s=float(sd[2]),
        psi_rad=float(x[5]),
        psi_std_rad=float(sd[5]),
        x_m=float(x[3]),
        x_std_m=float(sd[3]),
        y_m=float(x[4]),
        y_std_m=float(sd[4]),
        accel_bias_x_m_s2=float(x[6]),
        accel_bias_x_std_m_s2=float(sd[6]),
        accel_bias_y_m_s2=float(x[7]),
        accel_bias_y_std_m_s2=float(sd[7]),
        gyro_bias_z_rad_s=float(x[8]),
        gyro_bias_z_std_rad_s=float(sd[8]),
        speed_m_s=speed,
        speed_std_m_s=speed_std,
        force_scale=float(x[S.I_K]) if k else None,
        force_scale_std=float(sd[S.I_K]) if k else None,
    )


def rts_smooth(
    steps: Sequence[_Step], x_end: np.ndarray, P_end: np.ndarray, names: Sequence[str] = STATE_NAMES
) -> Smoothed:
    """The unscented RTS smoother over recorded propagations (Sarkka 2008, with the process
    noise entering at each interval's start: the points of step k are drawn from
    N(x0, P0 + Q), so cov(x_k, x_k+1) = P0 (P0 + Q)^-1 D):

        G_k = P0 (P0 + Q)^-1 D Pbar^-1,  x_s,k = x0 + G_k (x_s,k+1 - xbar),
        P_s,k = P0 + G_k (P_s,k+1 - Pbar) G_k^T.

    Updates between propagations are already in the next step's (x0, P0); the last posterior
    is ``(x_end, P_end)``."""
    n = len(steps)
    dim = x_end.shape[0]
    means = np.zeros((n + 1, dim))
    covs_diag = np.zeros((n + 1, dim))
    t = np.zeros(n + 1)
    xs, Ps = x_end.copy(), P_end.copy()
    means[n], covs_diag[n] = xs, np.diag(Ps)
    t[n] = steps[-1].t1 if n else 0.0
    speeds = np.zeros(n + 1)
    speed_std = np.zeros(n + 1)
    speeds[n], speed_std[n] = speed_of(xs, Ps)
    for k in range(n - 1, -1, -1):
        st = steps[k]
        A = np.linalg.solve((st.P0 + st.Q).T, st.P0.T).T  # P0 (P0 + Q)^-1
        C = A @ st.D
        G = np.linalg.solve(st.Pbar.T, C.T).T  # C Pbar^-1
        xs = st.x0 + G @ (xs - st.xbar)
        Ps = st.P0 + G @ (Ps - st.Pbar) @ G.T
        Ps = 0.5 * (Ps + Ps.T)
        means[k], covs_diag[k], t[k] = xs, np.diag(Ps), st.t0
        speeds[k], speed_std[k] = speed_of(xs, Ps)
    return Smoothed(t, means, np.sqrt(np.maximum(covs_diag, 0.0)), tuple(names[:dim]), speeds, speed_std)


# ------------------------------------------------------------------------------------------
# Consistency: the normalised innovation squared against its chi-square band
# ------------------------------------------------------------------------------------------
def nis_band(samples: int, dof: int = 3, confidence: float = 0.95) -> tuple[float, float]:
    """The band the mean NIS of ``samples`` updates of ``dof`` channels each falls in with
    probability ``confidence`` when the filter is consistent: chi-square(samples * dof) /
    samples, its two-sided quantiles."""
    k = samples * dof
    lo = stats.chi2.ppf((1 - confidence) / 2, k) / samples
    hi = stats.chi2.ppf(1 - (1 - confidence) / 2, k) / samples
    return float(lo), float(hi)


@dataclass(frozen=True)
class NisWindow:
    t_start_s: float
    samples: int
    mean_nis: float
    lo: float
    hi: float

    @property
    def verdict(self) -> str:
        """'consistent'; 'model mismatch' (the innovations too large for their predicted
        spread); 'overconfident noise' (too small: the noise model is too pessimistic)."""
        if self.mean_nis > self.hi:
            return "model mismatch"
        if self.mean_nis < self.lo:
            return "overconfident noise"
        return "consistent"

    @property
    def inside(self) -> bool:
        return self.lo <= self.mean_nis <= self.hi


def nis_windows(
    t_s: Iterable[float], nis: Iterable[float], window_s: float = 10.0, dof: int = 3, confidence: float = 0.95
) -> list[NisWindow]:
    """Consecutive windows of ``window_s`` of robot time: each one's mean NIS and band."""
    t = np.asarray(list(t_s), dtype=float)
    v = np.asarray(list(nis), dtype=float)
    out: list[NisWindow] = []
    if t.size == 0:
        return out
    start = t[0]
    while start + window_s <= t[-1] + 1e-9:
        sel = (t >= start) & (t < start + window_s)
        k = int(sel.sum())
        if k:
            lo, hi = nis_band(k, dof, confidence)
            out.append(NisWindow(float(start), k, float(v[sel].mean()), lo, hi))
        start += window_s
    return out


# ------------------------------------------------------------------------------------------
# Faults: a channel's innovation that stays beyond 4 sigma
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FaultEvent:
    """A channel's innovation went beyond ``sigma`` standard deviations and stayed there for
    the hold time (``kind`` "fault", at ``t_s`` when the hold ended), or came back
    (``kind`` "clear"). ``level``: the channel's windowed RMS normalised innovation then."""

    t_s: float
    channel: str
    kind: str
    level: float
    causes: str = ""
    test: str = "innovation"  # or "change": ChangeDetector's (level: the force's RMS over its baseline)


LIKELY_CAUSES = {
    "accel_x": "the fins do not push as the model says (a fin or servo not doing what was commanded, "
    "a loose fin, a sagging battery), or a push, a wall, a tether",
    "accel_y": "one fin pushes differently from the other (a servo, a fin), or a side force (a wall, a tether)",
    "gyro_z": "a turning moment the model does not know: one fin or servo not doing what was commanded",
}


@dataclass
class _Held:
    """A verdict that changes only once its new value has held for ``hold_s`` of robot time
    (so that it does not chatter): :meth:`update` says whether it changed."""

    hold_s: float
    active: bool = False
    since: float | None = None

    def update(self, t_s: float, beyond: bool) -> bool:
        if beyond == self.active:
            self.since = None
            return False
        if self.since is None:
            self.since = t_s
        if t_s - self.since >= self.hold_s - 1e-9:
            self.active, self.since = beyond, None
            return True
        return False


@dataclass
class FaultDetector:
    """Consumes innovations (in robot time), returns events: one when a channel's innovation
    has stayed beyond ``sigma`` (4) standard deviations for ``hold_s`` (2 s) of robot time,
    one when it clears (below that for ``hold_s`` again, so that it does not chatter).

    "Beyond 4 sigma" is judged on the root mean square of the channel's normalised innovation
    over the last ``window_s`` (default 1 s: a fin-beat cycle at 1 Hz): with ``test`` "rms"
    (the default) that RMS must exceed ``sigma``, whatever the sample rate; ``window_s`` 0 is
    the literal test, each sample's |innovation| beyond 4 sigma (one sample inside restarts the
    hold). The window counts a periodic residual (a fin that pushes half as hard is wrong in the
    strokes and right in the idles) that a single sample would miss. With ``test`` "chi2" the
    window's mean square is compared with chi-square's quantile, over that many samples, of a
    single sample's 4 sigma (probability 6.3e-5): a significance test, far more sensitive (at
    1 kHz an RMS of 1.08 sustained is a fault), so that a model that is only a little off (a
    profile, not the robot) raises faults: for a model known to be close.
    """

    sigma: float = FOUR_SIGMA
    hold_s: float = 2.0
    window_s: float = 1.0
    channels: tuple[str, ...] = CHANNELS
    test: str = "rms"
    _windows: dict[str, collections.deque[tuple[float, float]]] = field(default_factory=dict, repr=False)
    _sums: dict[str, float] = field(default_factory=dict, repr=False)
    _held: dict[str, _Held] = field(default_factory=dict, repr=False)
    _thresholds: dict[int, float] = field(default_factory=dict, repr=False)
    _last_t: float | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.test not in ("rms", "chi2"):
            raise ValueError(f"FaultDetector.test must be 'rms' or 'chi2', not {self.test!r}")
        self._p = float(stats.chi2.cdf(self.sigma**2, 1))
        self.reset()

    def reset(self) -> None:
        for c in self.channels:
            self._windows[c] = collections.deque()
            self._sums[c] = 0.0
            self._held[c] = _Held(self.hold_s)
        self._last_t = None

    @property
    def active(self) -> tuple[str, ...]:
        """The channels in fault now."""
        return tuple(c for c in self.channels if self._held[c].active)

    def _threshold(self, k: int) -> float:
        """The mean square of ``k`` normalised innovations beyond which the channel is off."""
        if self.test == "rms":
            return self.sigma**2
        th = self._thresholds.get(k)
        if th is None:
            th = float(stats.chi2.ppf(self._p, k)) / k
            self._thresholds[k] = th
        return th

    def level(self, channel: str) -> float:
        """The channel's windowed RMS normalised innovation now."""
        w = self._windows[channel]
        return math.sqrt(self._sums[channel] / len(w)) if w else 0.0

    def consume(self, innovation: Innovation) -> list[FaultEvent]:
        return self.consume_values(innovation.t_s, dict(zip(innovation.channels, innovation.normalised, strict=True)))

    def consume_values(self, t_s: float, normalised: dict[str, float]) -> list[FaultEvent]:
        """``normalised``: each channel's innovation over its predicted std at robot time ``t_s``.
        A clock that runs backwards (a reboot) starts the detector again."""
        if self._last_t is not None and t_s < self._last_t - 1e-9:
            self.reset()
        self._last_t = t_s
        events: list[FaultEvent] = []
        for c in self.channels:
            if c not in normalised:
                continue
            z2 = float(normalised[c]) ** 2
            w = self._windows[c]
            w.append((t_s, z2))
            self._sums[c] += z2
            while len(w) > 1 and w[0][0] <= t_s - self.window_s:
                self._sums[c] -= w.popleft()[1]
            k = len(w)
            if k == 0:
                continue
            mean = max(self._sums[c], 0.0) / k
            beyond = mean > self._threshold(k)
            if self._held[c].update(t_s, beyond):
                events.append(
                    FaultEvent(
                        t_s,
                        c,
                        "fault" if beyond else "clear",
                        math.sqrt(mean),
                        LIKELY_CAUSES.get(c, "") if beyond else "",
                    )
                )
        return events


# ------------------------------------------------------------------------------------------
# Faults the model cannot explain: a change in the unmodelled accelerations within one motion
# ------------------------------------------------------------------------------------------
DISTURBANCE_CHANNELS = {"surge_force_m_s2": "accel_x", "sway_force_m_s2": "accel_y", "yaw_moment_rad_s2": "gyro_z"}


@dataclass
class ChangeDetector:
    """Faults as a change in what the model cannot explain (docs/model.md, "Faults").

    With the unmodelled accelerations in the state, the innovations stay white even when a fin
    loses half its force: the filter explains the loss as an unmodelled force at once (that is
    what makes it follow a robot the model does not represent). A fault is then a *change* of
    those forces within one motion: each fast one's RMS over the last ``window_s`` (1 s: a
    stroke or more) against its RMS over the motion so far (the baseline, learnt from
    ``settle_s`` (5 s) after the motion began: what this model gets wrong on this gait, once its
    speed has settled; judged once it has ``baseline_s`` (5 s) of it), beyond
    ``ratio`` (3) times it and beyond ``floor`` times the prior spread, for ``hold_s`` (2 s) of
    robot time; one event when it begins, one when it clears (below again for ``hold_s``). A new
    motion (a gait, a hold, a profile) starts a new baseline (:meth:`restart`): a fault that
    begins with a new gait is the new gait's model error and is not told apart.

    ``consume(t_s, values)``: ``values`` the fast unmodelled accelerations (surge m/s^2, sway
    m/s^2, yaw rad/s^2, as :data:`DISTURBANCE_NAMES` [:3]); ``spread`` their prior standard
    deviations (``EstimatorNoise``). Returns :class:`FaultEvent` s named by the channel that
    sees them (``DISTURBANCE_CHANNELS``)."""

    spread: tuple[float, float, float] = (0.12, 0.05, 0.45)
    ratio: float = 3.0
    floor: float = 1.0
    window_s: float = 1.0
    settle_s: float = 5.0
    baseline_s: float = 5.0
    hold_s: float = 2.0
    _win: list[collections.deque[tuple[float, float]]] = field(default_factory=list, repr=False)
    _sums: list[float] = field(default_factory=list, repr=False)
    _base: list[float] = field(default_factory=list, repr=False)
    _base_n: int = field(default=0, repr=False)
    _delay: collections.deque[tuple[float, list[float]]] = field(default_factory=collections.deque, repr=False)
    _t0: float | None = field(default=None, repr=False)
    _held: list[_Held] = field(default_factory=list, repr=False)
    _last_t: float | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.channels = tuple(DISTURBANCE_CHANNELS.values())
        self.restart()
        self._held = [_Held(self.hold_s) for _ in range(3)]

    def restart(self, t_s: float | None = None) -> None:
        """A new motion: a new baseline from ``t_s`` (default: the next sample). Active faults
        stay until they clear."""
        self._win = [collections.deque() for _ in range(3)]
        self._sums = [0.0] * 3
        self._base = [0.0] * 3
        self._base_n = 0
        self._delay = collections.deque()
        self._t0 = t_s

    def reset(self) -> None:
        self.restart()
        self._held = [_Held(self.hold_s) for _ in range(3)]
        self._last_t = None

    @property
    def active(self) -> tuple[str, ...]:
        return tuple(c for c, h in zip(self.channels, self._held, strict=True) if h.active)

    def consume(self, t_s: float, values: Sequence[float]) -> list[FaultEvent]:
        if self._last_t is not None and t_s < self._last_t - 1e-9:
            self.reset()
        self._last_t = t_s
        if self._t0 is None:
            self._t0 = t_s
        # the baseline learns each sample once it is window_s + hold_s old (a fault in progress is
        # never learnt), from settle_s after the motion began, and not while a fault is raised
        self._delay.append((t_s, [float(v) ** 2 for v in values[:3]]))
        while self._delay and self._delay[0][0] <= t_s - self.window_s - self.hold_s:
            t_old, old = self._delay.popleft()
            if t_old - self._t0 >= self.settle_s and not any(h.active for h in self._held):
                for c in range(3):
                    self._base[c] += old[c]
                self._base_n += 1
        events: list[FaultEvent] = []
        for c in range(3):
            z2 = float(values[c]) ** 2
            w = self._win[c]
            w.append((t_s, z2))
            self._sums[c] += z2
            while len(w) > 1 and w[0][0] <= t_s - self.window_s:
                self._sums[c] -= w.popleft()[1]
            now = math.sqrt(max(self._sums[c], 0.0) / len(w))
            judging = t_s - self._t0 >= self.settle_s + self.baseline_s
            base = math.sqrt(self._base[c] / self._base_n) if self._base_n and judging else math.inf
            beyond = now > self.ratio * base and now > self.floor * self.spread[c]
            if self._held[c].update(t_s, beyond):
                channel = self.channels[c]
                events.append(
                    FaultEvent(
                        t_s,
                        channel,
                        "fault" if beyond else "clear",
                        round(now / base, 2) if math.isfinite(base) and base > 0 else 0.0,
                        LIKELY_CAUSES.get(channel, "") if beyond else "",
                        test="change",
                    )
                )
        return events
