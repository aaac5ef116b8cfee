"""Candidate effects of the gap diagnosis (:mod:`eval.gap.candidates.base`); one module each,
imported here (each registers itself)."""

from . import (  # noqa: F401
    added_mass,
    anemometer_gain_offset,
    baro_offset_lag,
    clock_offset,
    com_offset,
    ground_flow,
    imu_scale_bias,
    overhead_downwash,
    payload_pendulum,
    rotor_imbalance,
    rotor_thrust_loss,
    wind,
)
from .base import CANDIDATES, Candidate, ParamSpec, register_candidate

__all__ = ["CANDIDATES", "Candidate", "ParamSpec", "register_candidate"]
