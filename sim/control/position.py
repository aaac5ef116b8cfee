r"""Position and velocity control, and the hover-thrust estimator, in the manner of PX4's mc_pos_control.

Frames: NED; thrust is normalised (1 = every rotor at full command) and points where the rotors push
(up is -z); ``g`` = 9.80665 m/s^2.

Position P -> velocity PID -> thrust vector (PX4 ``PositionControl::_positionControl``,
``_velocityControl``, ``_accelerationControl``)
------------------------------------------------------------------------------------------------
``v_sp = v_ff + K_p (p_sp - p)`` per axis (a NaN setpoint drops its term; an axis with neither position
nor velocity setpoint holds zero velocity). Horizontal: ``|v_sp,xy| <= MPC_XY_VEL_MAX``, the position
part having priority over the feed-forward (PX4 ``ControlMath::constrainXY``); vertical:
``-MPC_Z_VEL_MAX_UP <= v_sp,z <= MPC_Z_VEL_MAX_DN``.

``a_sp = a_ff + K_v (v_sp - v) + I_v - K_d dv/dt`` (the derivative on the measured acceleration, no
setpoint kick), then, with hover thrust ``h``::

    z_B   = (-a_x, -a_y, g) / |.|, tilted at most MPC_TILTMAX_AIR from vertical
    T_z   = (a_z h / g - h) / z_B,z,   T_z <= -MPC_THR_MIN
    T     = z_B T_z                    (thrust vector, pointing up for a hover)

Thrust saturation keeps vertical priority with a horizontal margin MPC_THR_XY_MARG:
``|T_z| <= sqrt(T_max^2 - min(|T_xy|, margin)^2)``, then ``|T_xy| <= sqrt(T_max^2 - T_z^2)``.
Anti-windup: the vertical integrator stops while the thrust saturates in the direction of the error;
the horizontal one uses tracking anti-windup (Rundqwist 1990, as PX4):
``e_xy <- e_xy - (2 / K_v,xy)(a_sp,xy - a_produced,xy)`` when the produced acceleration
``T_xy g / h`` is smaller than the demand; ``|I_v,z| <= g``.

Hover thrust estimator (PX4 ``ZeroOrderHoverThrustEkf``, mc_hover_thrust_estimator)
-----------------------------------------------------------------------------------
A one-state Kalman filter on ``h`` with the measurement model of the vertical acceleration (up
positive) ``a_up = g T_up / h - g`` (``T_up`` the vertical thrust). ``H = -g T_up / h^2``, prediction
``P += sigma^2 dt^2`` (HTE_HT_NOISE = 0.0036 /s), innovation gate HTE_ACC_GATE = 3 sigma,
measurement variance learned from the residuals (time constant 2 s, clipped to [1, 400] (m/s^2)^2),
estimate clipped to MPC_THR_HOVER +- HTE_THR_RANGE (0.2). When ``h`` changes the vertical integrator
is shifted so that the thrust stays continuous (PX4 ``PositionControl::updateHoverThrust``):
``I_z += (a_z - g) h / h' + g - a_z``.

Defaults are PX4's (v1.14, multicopter_position_control_gain_params / _limits_params /
mc_pos_control_params): MPC_XY_P 0.95, MPC_Z_P 1.0, MPC_XY_VEL_P/I/D_ACC 1.8/0.4/0.2,
MPC_Z_VEL_P/I/D_ACC 4.0/2.0/0.0, MPC_XY_VEL_MAX 12 m/s, MPC_Z_VEL_MAX_UP 3 m/s, MPC_Z_VEL_MAX_DN
1.5 m/s, MPC_TILTMAX_AIR 45 deg, MPC_TILTMAX_LND 12 deg, MPC_THR_MIN 0.12, MPC_THR_MAX 1.0,
MPC_THR_XY_MARG 0.3, MPC_THR_HOVER 0.5, MPC_VELD_LP 5 Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightlog.errors import ValidationError

from . import core

__all__ = [
    "G",
    "HoverThrustEstimator",
    "HoverThrustParams",
    "PositionControlParams",
    "PositionController",
    "constrain_xy",
    "limit_tilt",
    "pack_hte",
    "pack_position",
]

G = core.G  # CONSTANTS_ONE_G, 9.80665 m/s^2
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class PositionControlParams:
    """Position/velocity loop gains and limits (PX4 defaults, module docstring)."""

    xy_p: float = 0.95  # MPC_XY_P, 1/s
    z_p: float = 1.0  # MPC_Z_P, 1/s
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC, 1/s
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC, 1/s^2
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC, -
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC
    z_vel_d: float = 0.0  # MPC_Z_VEL_D_ACC
    xy_vel_max: float = 12.0  # MPC_XY_VEL_MAX, m/s
    z_vel_max_up: float = 3.0  # MPC_Z_VEL_MAX_UP, m/s
    z_vel_max_dn: float = 1.5  # MPC_Z_VEL_MAX_DN, m/s
    tilt_max_air: float = 45.0 * _DEG  # MPC_TILTMAX_AIR, rad
    tilt_max_land: float = 12.0 * _DEG  # MPC_TILTMAX_LND, rad (takeoff ramp)
    thr_min: float = 0.12  # MPC_THR_MIN
    thr_max: float = 1.0  # MPC_THR_MAX
    thr_xy_margin: float = 0.3  # MPC_THR_XY_MARG
    hover_thrust: float = 0.5  # MPC_THR_HOVER (initial value of the estimator)
    vel_deriv_cutoff_hz: float = 5.0  # MPC_VELD_LP

    def __post_init__(self) -> None:
        for f in self.__dataclass_fields__:
            v = getattr(self, f)
            if not (math.isfinite(v) and v >= 0):
                raise ValidationError(f"PositionControlParams.{f}: must be finite and >= 0, got {v!r}")
        if not (0.0 < self.hover_thrust < 1.0):
            raise ValidationError(
                f"PositionControlParams.hover_thrust: must be in (0, 1), got {self.hover_thrust!r}"
            )
        if not (self.thr_min < self.thr_max <= 1.0):
            raise ValidationError(
                f"PositionControlParams: need thr_min < thr_max <= 1, got {self.thr_min!r}, {self.thr_max!r}"
            )


def constrain_xy(v0: np.ndarray, v1: np.ndarray, max_norm: float) -> np.ndarray:
    """``v0 + s v1`` with the largest s in [0, 1] keeping the norm at most ``max_norm`` (v0 has priority)."""
    x, y = core._constrain_xy(float(v0[0]), float(v0[1]), float(v1[0]), float(v1[1]), float(max_norm))
    return np.array([x, y])


def pack_position(params: PositionControlParams) -> np.ndarray:
    """Parameter blob of the position section (:mod:`sim.control.core`, ``PB_*`` offsets)."""
    blob = np.zeros(core.PB_N)
    core.pack_position_into(blob, 0, params)
    return blob


def limit_tilt(body_unit: np.ndarray, world_unit: np.ndarray, max_angle: float) -> np.ndarray:
    """Tilt ``body_unit`` back towards ``world_unit`` so the angle between them is at most ``max_angle``."""
    b = [float(x) for x in body_unit[:3]]
    w = [float(x) for x in world_unit[:3]]
    return np.array(core.limit_tilt_core(*b, *w, float(max_angle)))


class PositionController:
    """PX4-like position P + velocity PID to a normalised thrust vector (module docstring).

    Fed by estimates (position, velocity, and the velocity derivative the caller or the flight
    controller supplies), not by truth. Wraps :func:`sim.control.core.position_core`;
    ``vel_int``, ``vel_sp``, ``acc_sp`` and ``thrust_sp`` are views of the state (``PS_*``).
    """

    def __init__(
        self,
        params: PositionControlParams,
        _section: tuple[np.ndarray, int, np.ndarray, int] | None = None,
    ) -> None:
        self.params = params
        if _section is None:
            self._blob, self._bo = pack_position(params), 0
            self._state, self._so = np.zeros(core.PS_N), 0
            core.position_init(self._blob, 0, self._state, 0, params.hover_thrust)
        else:  # a view of a section of the flight controller's blob and state
            self._blob, self._bo, self._state, self._so = _section
        so = self._so
        self.vel_int = self._state[so + core.PS_INT : so + core.PS_INT + 3]
        self.vel_sp = self._state[so + core.PS_VSP : so + core.PS_VSP + 3]
        self.acc_sp = self._state[so + core.PS_ASP : so + core.PS_ASP + 3]
        self.thrust_sp = self._state[so + core.PS_THR : so + core.PS_THR + 3]

    @property
    def hover_thrust(self) -> float:
        return float(self._state[self._so + core.PS_HOVER])

    @hover_thrust.setter
    def hover_thrust(self, value: float) -> None:
        self._state[self._so + core.PS_HOVER] = float(value)

    @property
    def tilt_max(self) -> float:
        """Current tilt limit (rad): MPC_TILTMAX_AIR, or MPC_TILTMAX_LND during the takeoff ramp."""
        return float(self._state[self._so + core.PS_TILT])

    @tilt_max.setter
    def tilt_max(self, value: float) -> None:
        self._state[self._so + core.PS_TILT] = float(value)

    def reset_integral(self) -> None:
        self.vel_int[:] = 0.0

    def update_hover_thrust(self, new_hover_thrust: float) -> None:
        """Change h while keeping the vertical thrust continuous (integrator shift, module docstring)."""
        core.update_hover_thrust_core(self._state, self._so, float(new_hover_thrust))

    def update(
        self,
        position: np.ndarray,
        velocity: np.ndarray,
        vel_dot: np.ndarray,
        position_sp: np.ndarray,
        velocity_sp: np.ndarray,
        acceleration_sp: np.ndarray,
        dt: float,
        freeze_integral: bool = False,
        vel_limits: tuple[float, float, float] | None = None,
        thr_min: float | None = None,
    ) -> np.ndarray:
        """Thrust vector (3,) NED, normalised. NaN setpoint components are not controlled.

        ``vel_limits`` = (horizontal, up, down) overrides the parameter limits (takeoff, landing);
        ``thr_min`` overrides MPC_THR_MIN (PX4 allows 0 during the takeoff ramp and on ground contact).
        """
        p = self.params
        t_min = p.thr_min if thr_min is None else thr_min
        lim_xy, lim_up, lim_dn = (
            vel_limits if vel_limits is not None else (p.xy_vel_max, p.z_vel_max_up, p.z_vel_max_dn)
        )
        args = [
            float(v)
            for a in (position, velocity, vel_dot, position_sp, velocity_sp, acceleration_sp)
            for v in a[:3]
        ]
        core.position_core(
            self._blob,
            self._bo,
            self._state,
            self._so,
            *args,
            float(dt),
            bool(freeze_integral),
            float(lim_xy),
            float(lim_up),
            float(lim_dn),
            float(t_min),
        )
        return self.thrust_sp.copy()


@dataclass(frozen=True)
class HoverThrustParams:
    """Hover thrust estimator parameters (PX4 mc_hover_thrust_estimator defaults)."""

    process_noise: float = 0.0036  # HTE_HT_NOISE, normalised thrust / s
    acc_gate: float = 3.0  # HTE_ACC_GATE, standard deviations
    initial_error: float = 0.1  # HTE_HT_ERR_INIT, normalised thrust (1 sigma)
    thrust_range: float = 0.2  # HTE_THR_RANGE, around the initial hover thrust
    initial_acc_var: float = 5.0  # (m/s^2)^2, PX4's initial measurement variance
    noise_time_constant: float = 2.0  # s, measurement-noise learning
    lpf_time_constant: float = 1.0  # s, residual / test-ratio low-pass
    enabled: bool = True  # MPC_USE_HTE


def pack_hte(params: HoverThrustParams, hover_thrust: float) -> np.ndarray:
    """Parameter blob of the hover-thrust-estimator section (:mod:`sim.control.core`, ``HB_*``)."""
    blob = np.zeros(core.HB_N)
    core.pack_hte_into(blob, 0, params, float(hover_thrust))
    return blob


class HoverThrustEstimator:
    """Zero-order hover thrust EKF (module docstring). Wraps :func:`sim.control.core.hte_core`."""

    def __init__(
        self,
        params: HoverThrustParams,
        hover_thrust: float,
        _section: tuple[np.ndarray, int, np.ndarray, int] | None = None,
    ) -> None:
        self.params = params
        if _section is None:
            self._blob, self._bo = pack_hte(params, hover_thrust), 0
            self._state, self._so = np.zeros(core.HS_N), 0
            core.hte_init(self._blob, 0, self._state, 0)
        else:  # a view of a section of the flight controller's blob and state
            self._blob, self._bo, self._state, self._so = _section
        self.lower = float(self._blob[self._bo + core.HB_LOWER])
        self.upper = float(self._blob[self._bo + core.HB_UPPER])

    @property
    def hover_thrust(self) -> float:
        return float(self._state[self._so + core.HS_H])

    @property
    def state_var(self) -> float:
        return float(self._state[self._so + core.HS_VAR])

    @property
    def acc_var(self) -> float:
        return float(self._state[self._so + core.HS_ACCVAR])

    def update(self, acc_up: float, thrust_up: float, dt: float) -> float:
        """Predict over dt and fuse one vertical acceleration (m/s^2, up positive); returns h."""
        return float(
            core.hte_core(
                self._blob, self._bo, self._state, self._so, float(acc_up), float(thrust_up), float(dt)
            )
        )
