"""The simulated robot's body and sensors: a "truth" fish that differs from the model.

By default the truth is the ``extended`` model with fins that push only 75% of what the blade
elements say, servos that lag 40 ms behind their commands, and a body drag the paper lacks;
its sensors add a bias, white noise and the quantisation of the real parts (ADXL335 on a
10-bit ADC, L3G4200D at 8.75 mdps per count). ``truth=model`` makes the robot the default
model itself (no lag, same parameters), which with ``noise=0`` lets tests compare the
prediction and the measurement exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from model import Body, FishParams, Fin, Options
from model.stepper import Motion, Stepper

ACCEL_LSB_M_S2 = 3.3 / 1023 / 0.330 * 9.80665     # ADXL335 (330 mV/g at 3.3 V) on a 10-bit ADC
GYRO_LSB_RAD_S = 8.75e-3 * np.pi / 180            # L3G4200D at 250 dps full scale
ACCEL_NOISE_M_S2 = 0.03
GYRO_NOISE_RAD_S = 0.0015
ACCEL_BIAS_M_S2 = 0.04
GYRO_BIAS_RAD_S = 0.003


def truth_params(kind: str) -> tuple[FishParams, float]:
    """(parameters, servo lag in s) of the truth fish."""
    if kind == "model":
        return FishParams(), 0.0
    return FishParams(options=Options.extended(), fin=Fin(force_scale=0.75),
                      body=Body(drag_coefficient=0.6)), 0.04


class TruthFish:
    def __init__(self, kind: str, seed: int, noise: bool) -> None:
        self.params, self.lag_s = truth_params(kind)
        self.stepper = Stepper(self.params)
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        if noise:
            self.accel_bias = self.rng.normal(0.0, ACCEL_BIAS_M_S2, 3)
            self.gyro_bias = self.rng.normal(0.0, GYRO_BIAS_RAD_S, 3)
        else:
            self.accel_bias = np.zeros(3)
            self.gyro_bias = np.zeros(3)

    def schedule(self, motion: Motion, t_s: float) -> None:
        """The firmware commands ``motion`` at ``t_s``; the servos follow ``lag_s`` later."""
        self.stepper.schedule(motion, t_s + self.lag_s)

    def sense(self, t_s: float) -> tuple[float, float, float, float, float, float]:
        """What the accelerometer and gyro read at ``t_s`` (SI, body axes)."""
        p = self.stepper.advance(t_s)
        accel = np.array(p.accel_m_s2)
        gyro = np.array(p.gyro_rad_s)
        if self.noise:
            accel = accel + self.accel_bias + self.rng.normal(0.0, ACCEL_NOISE_M_S2, 3)
            gyro = gyro + self.gyro_bias + self.rng.normal(0.0, GYRO_NOISE_RAD_S, 3)
            accel = np.round(accel / ACCEL_LSB_M_S2) * ACCEL_LSB_M_S2
            gyro = np.round(gyro / GYRO_LSB_RAD_S) * GYRO_LSB_RAD_S
        return (*map(float, accel), *map(float, gyro))

    def describe(self) -> dict[str, object]:
        return {"variant": self.params.variant_name, "flags": self.params.options.flags(),
                "thrust_efficiency": self.params.fin.force_scale, "servo_lag_s": self.lag_s,
                "noise": self.noise, "params": dataclasses.asdict(self.params)}
