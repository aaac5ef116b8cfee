r"""Motor, ESC and rotor spin dynamics: the ``esc_mapping`` and ``motor_lag`` effects.

Model (one brushless motor + ESC per rotor, seen from the DC bus as a DC motor)
-----------------------------------------------------------------------------
ESC mapping (``esc_mapping``). The flight controller sends a normalised command ``c`` in 0..1
(PX4 actuator output). The ESC turns it into a PWM duty cycle of the bus voltage::

    d(c) = 0                                                 if c < c_idle  (stopped / disarmed)
    d(c) = d_max * clip((c - c_db) / (1 - c_db), 0, 1)       otherwise

``c_db`` is the input deadband at the bottom of the range and ``c_idle`` the lowest command at
which the sensorless ESC keeps the motor commutating (what PX4 sends when armed at zero throttle);
``d_max`` < 1 is the ESC's saturation (dead time, FET drops). The applied voltage is
``u = d * V_bat``.

DC-motor equations (k_e = k_t in SI, V s/rad = N m/A; k_e = 60 / (2 pi KV) with KV in rpm/V)::

    I_w   = (u - k_e * Omega) / R                       winding current
    tau_m = k_t * (I_w - I_0)                           shaft torque net of the no-load losses
    J dOmega/dt = tau_m - Q,   Q = k_q * Omega^2        rotor load (k_q from the rotor model)

Steady state (``commanded_speed``): ``k_q Omega^2 + (k_t k_e / R) Omega - (k_t / R)(u - R I_0) = 0``,
solved in closed form with the cancellation-free root ``Omega = 2 C / (B + sqrt(B^2 + 4 A C))``
(A = k_q, B = k_t k_e / R, C = (k_t / R)(u - R I_0)), which also covers A = 0
(``Omega = (u - R I_0) / k_e``: the no-load speed KV * V less the no-load-current drop) and a
negative A (windmilling inflow; no steady state -> the speed limit). The result is clipped to
``[0, max_speed]``. Switched off, ``Omega_c = c * nominal_max_speed`` (linear in the command and
blind to the battery voltage).

Rotor lag (``motor_lag``): the paper's ``dOmega/dt = (Omega_c - Omega) / tau`` (its section on the
acceleration estimator), with ``tau_up`` while speeding up and ``tau_down`` while slowing down,
discretised exactly over a step ``dt`` held constant::

    Omega(t + dt) = Omega_c + (Omega(t) - Omega_c) * exp(-dt / tau)

which never overshoots. Switched off, ``Omega = Omega_c`` at once.

Battery side: the ESC is a buck converter, so the current drawn from the battery by one motor is
``I_bat = d * max(I_w, 0)`` (no regeneration into the pack: the ESC is assumed not to return
braking energy), and the electrical power is ``P = V_bat * I_bat``.

Reaction torque on the body (yaw), per rotor, about body +z FLU (up)::

    tau_yaw = -s * (Q + J * dOmega/dt)

``s = +1`` for a rotor spinning counter-clockwise seen from above (angular velocity along +z FLU),
``-1`` clockwise. The motor drives the rotor with ``s (Q + J dOmega/dt)`` about +z; the body feels
the opposite. So a CCW rotor pushes the body clockwise (negative yaw torque about +z FLU, which is
positive about +z FRD).

Sources and defaults
--------------------
* DC-motor model of a BLDC + ESC: e.g. Mahony, Kumar & Corke, "Multirotor aerial vehicles",
  IEEE RAM 2012; Bangura & Mahony, "Real-time model predictive control for quadrotors", IFAC 2014.
* 22xx, ~2300 KV class motor with 5-inch two-blade props on 3S (EMAX RS2205-2300 class). KV from
  the model name. Winding resistance 70 mOhm and no-load current 0.8 A are assumptions typical of
  22xx, 23xx-KV motors (for scale: the T-Motor F40-III 2306-2400KV, a larger stator, is specified
  at 42 mOhm, as quoted by the cameracopter.es review of that motor); fit them to logs.
* Rotor inertia 7.5e-6 kg m^2: a ~4 g 5-inch two-blade prop as two rods of length R = 0.0635 m
  (m R^2 / 3 = 5.4e-6) plus a ~12 g bell as a ring of radius 13.5 mm (2.2e-6). Estimate.
* tau_up = 30 ms: the paper writes the first-order model without a value; Eschmann, Albani &
  Loianno, "Data-driven system identification of quadrotors subject to motor delays"
  (arXiv:2404.07837, 2024) identify the same first-order delay from flight data. The value here is
  the linearised electromechanical time constant of these defaults near hover, rounded up,
  ``J / (k_t k_e / R + 2 k_q Omega_h) = 7.5e-6 / (2.46e-4 + 2.7e-5) = 27 ms`` with
  ``k_q ~ 1.1e-8 N m s^2`` (5x4.5 two-blade prop, C_P ~ 0.07) and ``Omega_h ~ 1250 rad/s``
  (1.23 N per rotor for 0.50 kg). tau_down = 40 ms assumes active braking (BLHeli "damped light",
  the multirotor default); without it the rotor coasts on aerodynamic drag alone (~0.3 s).
* nominal_max_speed = 2650 rad/s is the steady full-command speed of the on-model at 12.6 V with
  ``k_q = 1.1e-8``; max_speed = 3100 rad/s sits just above the no-load speed on a full pack
  (KV * 12.6 V = 3035 rad/s) and acts as the ESC's speed limit.
* idle_command 0.08, deadband 0.02, max_duty 0.98: assumptions (PX4 idle output, ESC deadband and
  saturation of a BLHeli-class ESC); idle gives ~170 rad/s (~1600 rpm) on a full pack.

Implementation: compiled per-sample cores (``*_core``, ``@njit``) over float64 scalars and the
parameters packed once by ``pack_params``; the public functions broadcast, flatten and loop them,
and the simulator's kernel (:mod:`sim.kernel`) calls the same cores inside the step.
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass

import numpy as np

from flightlog.errors import ValidationError

from ..jit import core
from .registry import register_effect

__all__ = [
    "MotorParams",
    "commanded_speed",
    "esc_duty",
    "loaded_bus_voltage",
    "motor_current",
    "motor_electrical_power",
    "motor_step",
    "reaction_torque",
    "winding_current",
]

_RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


def _is_finite_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class MotorParams:
    """Motor, ESC and rotor-lag parameters of one rotor (the four are identical). SI units."""

    kv_rpm_per_volt: float = 2300.0  # rpm/V, motor class (EMAX RS2205-2300 class)
    winding_resistance: float = 0.070  # ohm, typical 22xx datasheet value (assumption)
    no_load_current: float = 0.8  # A, typical 22xx datasheet value at 10 V (assumption)
    rotor_inertia: float = 7.5e-6  # kg m^2 about the axis, prop + bell (estimate, docstring)
    tau_up: float = 0.030  # s, spin-up time constant (docstring)
    tau_down: float = 0.040  # s, spin-down time constant with active braking (docstring)
    max_speed: float = 3100.0  # rad/s, ESC speed limit, just above KV * 12.6 V
    nominal_max_speed: float = 2650.0  # rad/s, speed at full command with esc_mapping off
    idle_command: float = 0.08  # lowest command that keeps the motor turning (armed idle)
    deadband: float = 0.02  # command offset below which the ESC gives no duty
    max_duty: float = 0.98  # ESC saturation of the duty cycle

    def __post_init__(self) -> None:
        positive = (
            "kv_rpm_per_volt",
            "winding_resistance",
            "rotor_inertia",
            "tau_up",
            "tau_down",
            "max_speed",
            "nominal_max_speed",
        )
        for name in positive:
            value = getattr(self, name)
            if not (_is_finite_real(value) and value > 0):
                raise ValidationError(f"MotorParams.{name}: must be a finite number > 0, got {value!r}")
        for name in ("idle_command", "deadband", "max_duty"):
            value = getattr(self, name)
            if not _is_finite_real(value):
                raise ValidationError(f"MotorParams.{name}: must be a finite number, got {value!r}")
        if not (_is_finite_real(self.no_load_current) and self.no_load_current >= 0):
            raise ValidationError(
                f"MotorParams.no_load_current: must be >= 0 A, got {self.no_load_current!r}"
            )
        if not (0.0 <= self.deadband < 1.0):
            raise ValidationError(f"MotorParams.deadband: must be in [0, 1), got {self.deadband!r}")
        if not (0.0 < self.idle_command <= 1.0):
            raise ValidationError(f"MotorParams.idle_command: must be in (0, 1], got {self.idle_command!r}")
        if self.idle_command < self.deadband:
            raise ValidationError(
                f"MotorParams.idle_command: must be >= deadband ({self.deadband}), got {self.idle_command!r}"
            )
        if not (0.0 < self.max_duty <= 1.0):
            raise ValidationError(f"MotorParams.max_duty: must be in (0, 1], got {self.max_duty!r}")

    @property
    def k_e(self) -> float:
        """Back-EMF constant, V s/rad (= 60 / (2 pi KV))."""
        return _RPM_PER_RAD_S / self.kv_rpm_per_volt

    @property
    def k_t(self) -> float:
        """Torque constant, N m/A; equal to :attr:`k_e` in SI units."""
        return self.k_e


register_effect(
    "esc_mapping",
    "dynamics",
    MotorParams,
    "ESC command -> duty -> applied voltage with idle, deadband and saturation; speed from the DC-motor "
    "torque balance at the battery voltage (off: speed linear in command, voltage-blind)",
)
register_effect(
    "motor_lag",
    "dynamics",
    MotorParams,
    "first-order rotor speed lag with separate spin-up/spin-down time constants (off: instantaneous)",
)


def _check_dt(dt: float | np.ndarray, where: str) -> None:
    if np.any(np.asarray(dt) < 0) or not np.all(np.isfinite(dt)):
        raise ValidationError(f"{where}: time step dt must be finite and >= 0 s, got {dt!r}")


# ---------------------------------------------------------------------------------------------
# compiled cores (one motor per call; parameters packed once by pack_params)
# ---------------------------------------------------------------------------------------------
#: indices into the packed parameter array of :func:`pack_params`
P_IDLE, P_DEADBAND, P_MAX_DUTY, P_R, P_KT, P_KE, P_I0, P_MAX_SPEED, P_NOMINAL, P_TAU_UP, P_TAU_DOWN, P_J = (
    range(12)
)


@functools.lru_cache(maxsize=64)
def pack_params(params: MotorParams) -> np.ndarray:
    """The parameters as a read-only float64 array (indices ``P_*`` of this module)."""
    p = params
    arr = np.array(
        [
            p.idle_command,
            p.deadband,
            p.max_duty,
            p.winding_resistance,
            p.k_t,
            p.k_e,
            p.no_load_current,
            p.max_speed,
            p.nominal_max_speed,
            p.tau_up,
            p.tau_down,
            p.rotor_inertia,
        ]
    )
    arr.setflags(write=False)
    return arr


@core
def esc_duty_core(command, prm):  # pragma: no cover - compiled
    """Duty cycle of one command (clipped to 0..1); 0 below idle."""
    c = min(max(command, 0.0), 1.0)
    scaled = min(max((c - prm[P_DEADBAND]) / (1.0 - prm[P_DEADBAND]), 0.0), 1.0)
    return prm[P_MAX_DUTY] * scaled if c >= prm[P_IDLE] else 0.0


@core
def commanded_speed_core(command, voltage, torque_coeff, prm, esc_on):  # pragma: no cover - compiled
    """Steady-state speed Omega_c (rad/s) of one motor (see :func:`commanded_speed`)."""
    if not esc_on:
        return min(max(command, 0.0), 1.0) * prm[P_NOMINAL]
    duty = esc_duty_core(command, prm)
    applied = duty * max(voltage, 0.0)
    r = prm[P_R]
    b = prm[P_KT] * prm[P_KE] / r
    drive = max(prm[P_KT] / r * (applied - r * prm[P_I0]), 0.0)
    disc = b * b + 4.0 * torque_coeff * drive
    omega = 2.0 * drive / (b + math.sqrt(max(disc, 0.0))) if disc >= 0.0 else prm[P_MAX_SPEED]
    if not duty > 0.0:
        omega = 0.0
    return min(max(omega, 0.0), prm[P_MAX_SPEED])


@core
def motor_step_core(omega, omega_c, dt, prm, lag_on):  # pragma: no cover - compiled
    """Speed after ``dt`` of the exact first-order lag (``omega_c`` when the lag is off)."""
    if not lag_on:
        return omega_c
    tau = prm[P_TAU_UP] if omega_c > omega else prm[P_TAU_DOWN]
    return omega_c + (omega - omega_c) * math.exp(-dt / tau)


@core
def winding_current_core(omega, command, voltage, prm):  # pragma: no cover - compiled
    applied = esc_duty_core(command, prm) * max(voltage, 0.0)
    return max((applied - prm[P_KE] * omega) / prm[P_R], 0.0)


@core
def motor_current_core(omega, command, voltage, prm):  # pragma: no cover - compiled
    """Battery-side current (A) of one ESC: duty * winding current."""
    return esc_duty_core(command, prm) * winding_current_core(omega, command, voltage, prm)


@core
def reaction_torque_core(omega_dot, aero_torque, spin, prm):  # pragma: no cover - compiled
    """Yaw torque (N m, about +z FLU) of one rotor on the body: -s (Q + J dOmega/dt)."""
    return -spin * (aero_torque + prm[P_J] * omega_dot)


@core
def loaded_bus_voltage_core(
    source, series_resistance, omega, command, other_current, prm
):  # pragma: no cover
    """Bus voltage (V) of one vehicle, ``omega`` and ``command`` (M,): Newton on the sag loop."""
    n = omega.shape[0]
    r = prm[P_R]
    v = source
    for _ in range(n + 1):
        i_bat = 0.0
        slope = 0.0
        for m in range(n):
            duty = esc_duty_core(command[m], prm)
            back_emf = prm[P_KE] * omega[m]
            if duty * v > back_emf:
                i_bat += duty * (duty * v - back_emf) / r
                slope += duty * duty / r
        residual = v - source + series_resistance * (i_bat + other_current)
        v = v - residual / (1.0 + series_resistance * slope)
    return max(v, 0.0)


@core
def _map_batch(kind, a, b, c, prm, flag, out):  # pragma: no cover - compiled
    """Elementwise driver of the cores over flat arrays (``kind`` selects the core)."""
    for k in range(out.shape[0]):
        if kind == 0:
            out[k] = esc_duty_core(a[k], prm)
        elif kind == 1:
            out[k] = commanded_speed_core(a[k], b[k], c[k], prm, flag)
        elif kind == 2:
            out[k] = motor_step_core(a[k], b[k], c[k], prm, flag)
        elif kind == 3:
            out[k] = winding_current_core(a[k], b[k], c[k], prm)
        elif kind == 4:
            out[k] = motor_current_core(a[k], b[k], c[k], prm)


@core
def _bus_batch(e, series_resistance, omega, command, other, prm, out):  # pragma: no cover - compiled
    for k in range(out.shape[0]):
        out[k] = loaded_bus_voltage_core(e[k], series_resistance, omega[k], command[k], other[k], prm)


def _map(kind: int, params: MotorParams, a, b=0.0, c=0.0, flag: bool = True) -> np.ndarray:
    """Broadcast three inputs, flatten, run core ``kind`` and restore the broadcast shape."""
    arrs = np.broadcast_arrays(  # copied below (C, writable)
        np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64), np.asarray(c, dtype=np.float64)
    )
    shape = arrs[0].shape
    flat = [np.array(x, dtype=np.float64, order="C").reshape(-1) for x in arrs]
    out = np.empty(flat[0].shape[0])
    _map_batch(kind, flat[0], flat[1], flat[2], pack_params(params), bool(flag), out)
    return out.reshape(shape)


# ---------------------------------------------------------------------------------------------
# the public, broadcasting functions (thin wrappers of the cores)
# ---------------------------------------------------------------------------------------------
def esc_duty(command: np.ndarray | float, params: MotorParams) -> np.ndarray:
    """PWM duty cycle (0..max_duty) the ESC applies for a command (0..1, clipped); 0 below idle."""
    return _map(0, params, command)


def commanded_speed(
    command: np.ndarray | float,
    battery_voltage: np.ndarray | float,
    params: MotorParams,
    torque_coeff: np.ndarray | float,
    esc_on: bool = True,
) -> np.ndarray:
    """Steady-state rotor speed Omega_c (rad/s, >= 0) for a command at a battery voltage.

    ``torque_coeff`` is k_q (N m s^2) with the rotor's aerodynamic torque Q = k_q Omega^2 at the
    current inflow. Solves k_t (I_w - I_0) = k_q Omega^2 with I_w = (d V - k_e Omega) / R in closed
    form (module docstring), clipped to [0, max_speed]. A command below idle (and a disarmed motor,
    command 0) gives 0. ``esc_on=False``: Omega_c = clip(command, 0, 1) * nominal_max_speed.
    Arrays broadcast (e.g. (T, 4) commands with (T, 1) voltages).
    """
    return _map(1, params, command, battery_voltage, torque_coeff, esc_on)


def motor_step(
    omega: np.ndarray | float,
    omega_c: np.ndarray | float,
    dt: float | np.ndarray,
    params: MotorParams,
    lag_on: bool = True,
) -> np.ndarray:
    """Rotor speed after ``dt`` seconds of the first-order lag towards ``omega_c`` (exact, rad/s).

    tau_up is used where omega_c > omega, tau_down otherwise; the result lies between omega and
    omega_c (no overshoot). ``lag_on=False`` returns omega_c.
    """
    _check_dt(dt, "motor_step")
    return _map(2, params, omega, omega_c, dt, lag_on)


def winding_current(
    omega: np.ndarray | float,
    command: np.ndarray | float,
    battery_voltage: np.ndarray | float,
    params: MotorParams,
) -> np.ndarray:
    """Motor winding current (A), (d V - k_e Omega) / R, clipped at 0 (no regeneration)."""
    return _map(3, params, omega, command, battery_voltage)


def motor_current(
    omega: np.ndarray | float,
    command: np.ndarray | float,
    battery_voltage: np.ndarray | float,
    params: MotorParams,
) -> np.ndarray:
    """Current (A, >= 0) each motor's ESC draws from the battery: duty * winding current."""
    return _map(4, params, omega, command, battery_voltage)


def motor_electrical_power(
    omega: np.ndarray | float,
    command: np.ndarray | float,
    battery_voltage: np.ndarray | float,
    params: MotorParams,
) -> np.ndarray:
    """Electrical power (W, >= 0) each motor draws from the battery: V_bat * I_bat."""
    v = np.maximum(np.asarray(battery_voltage, dtype=float), 0.0)
    return v * motor_current(omega, command, battery_voltage, params)


def reaction_torque(
    omega: np.ndarray | float,
    omega_dot: np.ndarray | float,
    aero_torque: np.ndarray | float,
    spin_direction: np.ndarray | float,
    params: MotorParams,
) -> np.ndarray:
    """Yaw torque (N m) each rotor exerts on the body about body +z FLU: -s (Q + J dOmega/dt).

    ``spin_direction`` s = +1 for counter-clockwise seen from above, -1 clockwise; ``aero_torque``
    Q is the aerodynamic torque magnitude (N m, resisting the spin); ``omega_dot`` in rad/s^2.
    ``omega`` is part of the rotor state the caller passes; the yaw reaction does not depend on it
    (the gyroscopic coupling with the body rate, if modelled, is separate).
    The same arithmetic as :func:`reaction_torque_core` (elementwise, so numpy is exact here).
    """
    del omega
    s = np.asarray(spin_direction, dtype=float)
    q = np.asarray(aero_torque, dtype=float)
    wdot = np.asarray(omega_dot, dtype=float)
    return -s * (q + params.rotor_inertia * wdot)


def loaded_bus_voltage(
    source_voltage: np.ndarray | float,
    series_resistance: float,
    omega: np.ndarray,
    command: np.ndarray,
    params: MotorParams,
    other_current: np.ndarray | float = 0.0,
) -> np.ndarray:
    """Bus voltage V that satisfies V = E - R_s (sum_i motor_current(omega_i, c_i, V) + I_other).

    Solves the algebraic loop between battery sag and motor current without a one-step delay.
    ``source_voltage`` E is the pack's open-circuit voltage less the polarisation voltage (shape
    (...)), ``omega`` and ``command`` have the 4 motors on the last axis (shape (..., 4)). The
    residual is increasing, convex and piecewise linear in V, so Newton's method started at V = E
    is exact after at most 5 iterations (one per linear piece). Returns shape (...).
    """
    e = np.asarray(source_voltage, dtype=float)
    w = np.asarray(omega, dtype=float)
    c = np.asarray(command, dtype=float)
    oth = np.asarray(other_current, dtype=float)
    n_m = np.broadcast_shapes(w.shape[-1:], c.shape[-1:])[0]
    shape = np.broadcast_shapes(e.shape, w.shape[:-1], c.shape[:-1], oth.shape)
    eb = np.array(np.broadcast_to(e, shape), dtype=np.float64, order="C").reshape(-1)
    wb = np.array(np.broadcast_to(w, shape + (n_m,)), dtype=np.float64, order="C").reshape(-1, n_m)
    cb = np.array(np.broadcast_to(c, shape + (n_m,)), dtype=np.float64, order="C").reshape(-1, n_m)
    ob = np.array(np.broadcast_to(oth, shape), dtype=np.float64, order="C").reshape(-1)
    out = np.empty(eb.shape[0])
    _bus_batch(eb, float(series_resistance), wb, cb, ob, pack_params(params), out)
    return out.reshape(shape)
