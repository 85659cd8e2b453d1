"""The prediction, in step with the robot: the model's live stepper fed with what the robot
reports (the acked gait and the phase in every ``$IMU`` line).

A gait the robot acked begins in the model at the robot time the ACK names (the next cycle
boundary), as it does on the robot; every IMU line advances the model to its robot time and
re-aligns the model's phase with the robot's. When the robot reports no gait (STOP,
FAILSAFE) the model's fins go still; when the robot runs a gait the host did not send (it was
swimming before fintwin connected) there is no prediction until a gait is sent.
"""

from __future__ import annotations

from app.link.messages import Imu
from app.stream import Pred
from model import FishParams, Gait
from model.params import DEG
from model.stepper import Hold, Prediction, Stepper


class Predictor:
    def __init__(self, params: FishParams) -> None:
        self.stepper = Stepper(params)
        self.known = True          # the model knows what the fins do
        self.gait: Gait | None = None

    @property
    def params(self) -> FishParams:
        return self.stepper.params

    def set_params(self, params: FishParams) -> None:
        self.stepper.set_params(params)

    def warm_up(self) -> None:
        """Run a throwaway stepper of the same model through what ``on_imu`` runs, so that the
        compiled code is loaded (from numba's cache: about 0.15 s) before the first IMU line,
        not while it waits."""
        s = Stepper(self.params)
        s.schedule(Gait(), 0.0)
        s.advance(0.05, 0.02)
        s.schedule(Hold.neutral(), 0.06)
        s.advance(0.08)

    def gait_acked(self, gait: Gait, t_effective_s: float) -> None:
        self.stepper.schedule(gait, t_effective_s)
        self.gait = gait
        self.known = True

    def hold_acked(self, joint_angles_rad: tuple[float, ...], t_s: float) -> None:
        self.stepper.schedule(Hold(tuple(joint_angles_rad)), t_s)
        self.gait = None
        self.known = True

    def on_imu(self, imu: Imu) -> Pred | None:
        """The prediction at this IMU line's time, or None when the model cannot know."""
        st = self.stepper
        upcoming = st.upcoming
        running = isinstance(st.motion, Gait) or any(isinstance(m, Gait) for _, m in upcoming)
        if imu.phase is None:
            if isinstance(st.motion, Gait) and not upcoming:
                st.schedule(Hold.neutral(), max(imu.t_s, st.t_s))    # the robot stopped its gait
                self.gait = None
            self.known = True
        elif not running:
            self.known = False
        if not self.known:
            if imu.t_s < st.t_s:
                st.reset(imu.t_s)
            else:
                st.advance(imu.t_s)
            return None
        return prediction(st.advance(imu.t_s, imu.phase))


def prediction(p: Prediction) -> Pred:
    """The ``pred`` part of a ``sample`` message (``app.stream.Pred``)."""
    g = p.__getitem__
    return Pred(
        accel_m_s2=p.accel_m_s2, gyro_rad_s=p.gyro_rad_s, thrust_N=g("X_N"), speed_m_s=p.speed_m_s,
        u_m_s=g("u_m_s"), v_m_s=g("v_m_s"), r_rad_s=g("r_rad_s"), x_m=g("x_m"), y_m=g("y_m"),
        heading_rad=g("psi_rad"), phase=g("phase"), quasi_static_accel_m_s2=g("quasi_static_accel_m_s2"),
        fins_deg=[g(n) / DEG for n in ("theta_l1_rad", "theta_l2_rad", "theta_l3_rad",
                                       "theta_r1_rad", "theta_r2_rad", "theta_r3_rad")],
        fin_force_N=[[g("Fx_left_N"), g("Fy_left_N")], [g("Fx_right_N"), g("Fy_right_N")]],
    )

