"""fintwin's fish model: the paper's pectoral-fin dynamics (docs/model.md), pure numpy/scipy.

No I/O, no threads, no clocks. Values are frozen dataclasses in SI units.
"""

from model.errors import ParameterError
from model.params import (
    DEG,
    Body,
    Fin,
    FishParams,
    Fluid,
    Gait,
    Numerics,
    Options,
    Servo,
    Servos,
)
from model.simulate import Batch, State, Summary, Trajectory, simulate, simulate_batch

__all__ = [
    "DEG",
    "Batch",
    "Body",
    "FishParams",
    "Fin",
    "Fluid",
    "Gait",
    "Numerics",
    "Options",
    "ParameterError",
    "Servo",
    "Servos",
    "State",
    "Summary",
    "Trajectory",
    "simulate",
    "simulate_batch",
]
