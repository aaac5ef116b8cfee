"""PX4-style multicopter flight control: position, attitude and rate loops, mixer, land detector.

The controller consumes estimates (gyro, flight-controller attitude, a position/velocity estimate),
never truth, and returns ESC commands 0..1 per rotor plus its flight mode per step. See
:mod:`sim.control.px4` for the structure and :mod:`sim.pilots` for setpoint generators. Every control
law is compiled once in :mod:`sim.control.core` (``@njit`` cores on flat float64 parameter blobs and
state rows, callable from compiled simulation loops); the classes and functions here wrap them.
"""

from .attitude import (
    AttitudeControlParams,
    RateController,
    RateControlParams,
    attitude_control,
    euler_from_q,
    q_from_euler,
    thrust_to_attitude,
    yaw_from_q,
)
from .land_detector import LandDetector, LandDetectorParams
from .mixer import (
    MixerParams,
    RotorGeometry,
    allocation_matrix,
    command_from_thrust,
    effectiveness_matrix,
    fit_thrust_model_factor,
    mix,
    thrust_from_command,
)
from .position import (
    HoverThrustEstimator,
    HoverThrustParams,
    PositionController,
    PositionControlParams,
)
from .px4 import (
    ControllerParams,
    ControllerStatus,
    FlightMode,
    LoopRates,
    PX4Controller,
    Setpoint,
    TakeoffLandParams,
    controller_params_for_vehicle,
    hover_thrust_from_commands,
    static_thrust_curve,
)

__all__ = [
    "AttitudeControlParams",
    "ControllerParams",
    "ControllerStatus",
    "FlightMode",
    "HoverThrustEstimator",
    "HoverThrustParams",
    "LandDetector",
    "LandDetectorParams",
    "LoopRates",
    "MixerParams",
    "PX4Controller",
    "PositionControlParams",
    "PositionController",
    "RateControlParams",
    "RateController",
    "RotorGeometry",
    "Setpoint",
    "TakeoffLandParams",
    "allocation_matrix",
    "attitude_control",
    "command_from_thrust",
    "controller_params_for_vehicle",
    "effectiveness_matrix",
    "euler_from_q",
    "fit_thrust_model_factor",
    "hover_thrust_from_commands",
    "mix",
    "q_from_euler",
    "static_thrust_curve",
    "thrust_from_command",
    "thrust_to_attitude",
    "yaw_from_q",
]
