r"""Attitude (quaternion P) and body-rate (PID) control in the manner of PX4's mc_att_control and
mc_rate_control.

Frames: inertial NED, body FRD, quaternions Hamilton (w, x, y, z) rotating body to NED.

Thrust vector to attitude setpoint (PX4 ``ControlMath::thrustToAttitude`` / ``bodyzToAttitude``)
------------------------------------------------------------------------------------------------
Given the thrust setpoint ``T_ned`` (normalised, pointing where the thrust pushes, i.e. up is -z) and a
yaw setpoint ``psi``: ``z_B = -T / |T|``, ``y_C = (-sin psi, cos psi, 0)``, ``x_B = y_C x z_B / |.|`` (with
the sign of ``x_B`` flipped if ``z_B`` points up), ``y_B = z_B x x_B``; ``R = [x_B y_B z_B]``. The collective
thrust is ``|T|``.

Attitude control (PX4 ``AttitudeControl::update``, Brescianini, Hehn & D'Andrea, "Nonlinear quadrocopter
attitude control", ETH tech. report 2013)
--------------------------------------------------------------------------------------------------
1. Reduced attitude: the shortest rotation taking the current thrust axis ``e_z = R(q) e3`` to the
   desired one ``e_z,d = R(q_d) e3``: ``q_red = q(e_z -> e_z,d) * q``.
2. The yaw part ``q_dyaw = q_red^-1 q_d`` is scaled by the yaw weight ``w`` (MC_YAW_WEIGHT):
   ``q_d' = q_red * (cos(w a/2), 0, 0, sin(w a/2))``.
3. Error ``q_e = q^-1 q_d'`` (canonical, w >= 0), ``e = 2 Im(q_e)``; rate setpoint
   ``Omega_sp = K .* e`` with ``K = (MC_ROLL_P, MC_PITCH_P, MC_YAW_P / w)`` plus the yaw-rate feed-forward
   (world yaw rate mapped into the body: ``q^-1 (0, 0, r_ff)``), each axis clipped to MC_*RATE_MAX.

Rate control (PX4 ``RateControl::update``)
-----------------------------------------
``tau = K (P e + I_int - D dOmega_f/dt) + FF Omega_sp`` with ``e = Omega_sp - Omega_f``; the derivative
acts on the measurement only (the filtered angular acceleration, no setpoint kick). The gyro is
low-passed at IMU_GYRO_CUTOFF (40 Hz) and its derivative at IMU_DGYRO_CUTOFF (30 Hz), both 2nd-order
Butterworth. Integrator: ``I_int += I f(e) e dt`` with PX4's rate-error factor
``f = max(0, 1 - (e / 400 deg/s)^2)``, not integrated in a direction the mixer reports saturated,
clipped to MC_*R_INT_LIM, and reset while landed. Output normalised torque in [-1, 1] per axis.

Default gains
-------------
PX4 defaults (v1.14, mc_att_control_params.c / mc_rate_control_params.c): MC_ROLL_P = MC_PITCH_P =
6.5, MC_YAW_P = 2.8, MC_YAW_WEIGHT = 0.4, MC_ROLLRATE_MAX = MC_PITCHRATE_MAX = 220 deg/s,
MC_YAWRATE_MAX = 200 deg/s; MC_ROLLRATE_P/I/D = 0.15/0.2/0.003, MC_YAWRATE_P/I/D = 0.2/0.1/0,
MC_*R_INT_LIM = 0.3, K = 1. Rate gains are in normalised torque per rad/s, so they depend on the
vehicle: :meth:`RateControlParams.px4_defaults` gives PX4's values, and the default instance is
those values scaled for the paper's platform (see :data:`PAPER_RATE_GAIN_SCALE`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from flightlog.errors import ValidationError

from . import core

__all__ = [
    "AttitudeControlParams",
    "Biquad",
    "RateControlParams",
    "RateController",
    "attitude_control",
    "cross3",
    "pack_attitude",
    "pack_rate",
    "q_conj",
    "q_from_rotmat",
    "q_from_two_vectors",
    "q_mul",
    "q_rotate",
    "q_from_euler",
    "euler_from_q",
    "rotmat_from_q",
    "thrust_to_attitude",
    "yaw_from_q",
]

_DEG = math.pi / 180.0

#: Factor applied to PX4's default roll/pitch rate gains for the paper's platform. PX4's
#: MC_ROLLRATE_P = 0.15 suits larger airframes (450-class). On the paper's 0.50 kg vehicle
#: (Ixx ~ 1.5e-3 kg m^2, hubs at +-0.075 m, 5-inch props giving T_max ~ 5.5 N per rotor at full
#: command, T/W ~ 4.5) one unit of normalised roll torque is 4 x 0.707 x 0.075 m x T_max ~ 1.2 N m,
#: i.e. ~ 800 rad/s^2. Measured on sim/simulator.py (default configuration, a 1 rad/s roll-rate
#: step in hover, rate loop at 500 Hz): PX4's unscaled gains oscillate (peak 1.95 rad/s, no
#: settling); scaled by 0.5 (PX4's ratios I/P = 1.33 /s and D/P = 0.02 s kept) the response
#: reaches 63 % in 29 ms with 8 % overshoot. Re-tune if the vehicle's thrust or inertia differ much.
PAPER_RATE_GAIN_SCALE = 0.5
#: Same for yaw. The simulated rotors' reaction torque includes J dOmega/dt, which makes yaw
#: respond within milliseconds; with MC_YAWRATE_P/I scaled by 0.4 a 1 rad/s yaw-rate step reaches
#: 90 % in 11 ms with ~1 % overshoot on sim/simulator.py (0.6: 25 % overshoot; 1.0: 76 %).
PAPER_YAW_RATE_GAIN_SCALE = 0.4


# ------------------------------------------------------------------------------------------ quaternions
def q_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (w, x, y, z) quaternions (..., 4)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def q_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of vectors (..., 3), component-wise (faster than np.cross for small arrays)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def q_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate body vectors v (..., 3) into the inertial frame: R(q) v."""
    w = q[..., 0:1]
    u = q[..., 1:4]
    t = 2.0 * cross3(u, v)
    return v + w * t + cross3(u, t)


def rotmat_from_q(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (w, x, y, z) (body -> inertial)."""
    w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def q_from_rotmat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(r, dtype=float)
    return np.array(core.q_from_rotmat_core(*(float(x) for x in m.reshape(9))))


def q_from_two_vectors(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest rotation taking the direction of u to the direction of v (both (3,))."""
    un = u / np.linalg.norm(u)
    vn = v / np.linalg.norm(v)
    c = float(un @ vn)
    cr = cross3(un, vn)
    if c < -1.0 + 1e-9:
        # opposite: rotate by pi about any axis perpendicular to u
        axis = cross3(un, np.array([1.0, 0.0, 0.0]))
        if np.linalg.norm(axis) < 1e-6:
            axis = cross3(un, np.array([0.0, 1.0, 0.0]))
        axis = axis / np.linalg.norm(axis)
        return np.array([0.0, axis[0], axis[1], axis[2]])
    q = np.array([1.0 + c, cr[0], cr[1], cr[2]])
    return q / np.linalg.norm(q)


def yaw_from_q(q: np.ndarray) -> float:
    """Yaw (rad, ZYX Euler, about NED down) of a body->NED quaternion."""
    return float(core.yaw_core(float(q[0]), float(q[1]), float(q[2]), float(q[3])))


def q_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body->NED quaternion of ZYX Euler angles (yaw, then pitch, then roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_from_q(q: np.ndarray) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) in rad of a body->NED quaternion."""
    w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


# ------------------------------------------------------------------------------------------ setpoints
def thrust_to_attitude(thrust_ned: np.ndarray, yaw: float) -> tuple[np.ndarray, float]:
    """Attitude setpoint (w, x, y, z) and collective thrust (|T|) for a thrust vector and yaw.

    ``thrust_ned`` is normalised thrust pointing where the rotors push (hover: (0, 0, -h)).
    Wraps :func:`sim.control.core.thrust_to_attitude_core`.
    """
    t = np.asarray(thrust_ned, dtype=float)
    w, x, y, z, norm = core.thrust_to_attitude_core(float(t[0]), float(t[1]), float(t[2]), float(yaw))
    return np.array([w, x, y, z]), norm


@dataclass(frozen=True)
class AttitudeControlParams:
    """Quaternion attitude P controller (PX4 mc_att_control defaults, v1.14)."""

    roll_p: float = 6.5  # MC_ROLL_P, (rad/s)/rad
    pitch_p: float = 6.5  # MC_PITCH_P
    yaw_p: float = 2.8  # MC_YAW_P
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT
    roll_rate_max: float = 220.0 * _DEG  # MC_ROLLRATE_MAX, rad/s
    pitch_rate_max: float = 220.0 * _DEG  # MC_PITCHRATE_MAX
    yaw_rate_max: float = 200.0 * _DEG  # MC_YAWRATE_MAX

    def __post_init__(self) -> None:
        for name in ("roll_p", "pitch_p", "yaw_p", "roll_rate_max", "pitch_rate_max", "yaw_rate_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValidationError(f"AttitudeControlParams.{name}: must be finite and >= 0, got {v!r}")
        if not (0.0 <= self.yaw_weight <= 1.0):
            raise ValidationError(
                f"AttitudeControlParams.yaw_weight: must be in [0, 1], got {self.yaw_weight!r}"
            )


@functools.lru_cache(maxsize=64)
def pack_attitude(params: AttitudeControlParams) -> np.ndarray:
    """Read-only parameter blob of the attitude section (:mod:`sim.control.core`, ``AB_*`` offsets)."""
    blob = np.zeros(core.AB_N)
    core.pack_attitude_into(blob, 0, params)
    blob.setflags(write=False)
    return blob


def attitude_control(
    q: np.ndarray, q_sp: np.ndarray, yaw_rate_ff: float, params: AttitudeControlParams
) -> np.ndarray:
    """Body-rate setpoint (rad/s, FRD) driving attitude q towards q_sp (module docstring).

    Wraps :func:`sim.control.core.attitude_core`.
    """
    blob = pack_attitude(params)
    out = core.attitude_core(
        blob,
        0,
        float(q[0]),
        float(q[1]),
        float(q[2]),
        float(q[3]),
        float(q_sp[0]),
        float(q_sp[1]),
        float(q_sp[2]),
        float(q_sp[3]),
        float(yaw_rate_ff),
    )
    return np.array(out)


# ------------------------------------------------------------------------------------------ filters
class Biquad:
    """Second-order Butterworth low-pass (bilinear transform, pre-warped), vectorised over channels.

    Transfer function H(s) = w^2 / (s^2 + sqrt(2) w s + w^2) at cutoff f_c, discretised at f_s.
    ``cutoff_hz <= 0`` or ``>= f_s / 2`` disables the filter (output = input). Wraps
    :func:`sim.control.core.biquad_step`; the state (x1, x2, y1, y2 per channel) is one array.
    """

    def __init__(self, cutoff_hz: float, sample_hz: float, n: int = 3) -> None:
        self.enabled, self.b, self.a = core.biquad_coefficients(cutoff_hz, sample_hz)
        self.n = int(n)
        self.blob = np.zeros(core.BQ_N)
        core.pack_biquad_into(self.blob, 0, cutoff_hz, sample_hz)
        self.state = np.zeros(4 * self.n)
        self.x1 = self.state[0 : self.n]
        self.x2 = self.state[self.n : 2 * self.n]
        self.y1 = self.state[2 * self.n : 3 * self.n]
        self.y2 = self.state[3 * self.n : 4 * self.n]

    def reset(self, value: np.ndarray) -> None:
        """Set the filter to a steady state at ``value``."""
        v = np.broadcast_to(np.asarray(value, dtype=float), (self.n,)).copy()
        core.biquad_reset_all(self.blob, 0, self.state, 0, self.n, v)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        xv = np.ascontiguousarray(x, dtype=float)
        out = np.empty(self.n)
        core.biquad_apply(self.blob, 0, self.state, 0, self.n, xv, out)
        return out


# ------------------------------------------------------------------------------------------ rate control
@dataclass(frozen=True)
class RateControlParams:
    """Body-rate PID gains (normalised torque per rad/s), K-PID form as PX4's MC_*RATE_K/P/I/D.

    The default instance is PX4's defaults times :data:`PAPER_RATE_GAIN_SCALE` (the paper's
    platform); :meth:`px4_defaults` returns PX4's values unscaled.
    """

    p: tuple[float, float, float] = (
        0.15 * PAPER_RATE_GAIN_SCALE,
        0.15 * PAPER_RATE_GAIN_SCALE,
        0.2 * PAPER_YAW_RATE_GAIN_SCALE,
    )
    i: tuple[float, float, float] = (
        0.2 * PAPER_RATE_GAIN_SCALE,
        0.2 * PAPER_RATE_GAIN_SCALE,
        0.1 * PAPER_YAW_RATE_GAIN_SCALE,
    )
    d: tuple[float, float, float] = (0.003 * PAPER_RATE_GAIN_SCALE, 0.003 * PAPER_RATE_GAIN_SCALE, 0.0)
    k: tuple[float, float, float] = (1.0, 1.0, 1.0)  # MC_*RATE_K
    ff: tuple[float, float, float] = (0.0, 0.0, 0.0)  # MC_*RATE_FF
    int_lim: tuple[float, float, float] = (0.3, 0.3, 0.3)  # MC_RR/PR/YR_INT_LIM
    gyro_cutoff_hz: float = 40.0  # IMU_GYRO_CUTOFF
    dgyro_cutoff_hz: float = 30.0  # IMU_DGYRO_CUTOFF

    def __post_init__(self) -> None:
        for name in ("p", "i", "d", "k", "ff", "int_lim"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) and x >= 0 for x in v):
                raise ValidationError(f"RateControlParams.{name}: need three finite values >= 0, got {v!r}")

    @classmethod
    def px4_defaults(cls) -> RateControlParams:
        """PX4's default rate gains (mc_rate_control_params, v1.14), unscaled."""
        return cls(p=(0.15, 0.15, 0.2), i=(0.2, 0.2, 0.1), d=(0.003, 0.003, 0.0))


def pack_rate(params: RateControlParams, rate_hz: float) -> np.ndarray:
    """Parameter blob of the rate section (:mod:`sim.control.core`, ``RB_*`` offsets)."""
    blob = np.zeros(core.RB_N)
    core.pack_rate_into(blob, 0, params, rate_hz)
    return blob


class RateController:
    """Body-rate PID with D on the measurement, anti-windup from mixer saturation (module docstring).

    ``update`` is called at the rate-loop rate ``rate_hz`` with the (unfiltered) gyro in rad/s FRD.
    Wraps :func:`sim.control.core.rate_core`; ``integral``, ``rate_filtered`` and
    ``angular_accel`` are views of the state array (``RS_*`` offsets).
    """

    def __init__(
        self,
        params: RateControlParams,
        rate_hz: float,
        _section: tuple[np.ndarray, int, np.ndarray, int] | None = None,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValidationError(f"RateController: rate_hz must be > 0, got {rate_hz!r}")
        self.params = params
        self.dt = 1.0 / rate_hz
        if _section is None:
            self._blob, self._bo = pack_rate(params, rate_hz), 0
            self._state, self._so = np.zeros(core.RS_N), 0
        else:  # a view of a section of the flight controller's blob and state
            self._blob, self._bo, self._state, self._so = _section
        so = self._so
        self.integral = self._state[so + core.RS_INT : so + core.RS_INT + 3]
        self.rate_filtered = self._state[so + core.RS_RATE : so + core.RS_RATE + 3]
        self.angular_accel = self._state[so + core.RS_ACC : so + core.RS_ACC + 3]

    def reset_integral(self) -> None:
        self.integral[:] = 0.0

    def update(
        self,
        rate_sp: np.ndarray,
        gyro_frd: np.ndarray,
        landed: bool,
        sat_pos: np.ndarray | None = None,
        sat_neg: np.ndarray | None = None,
    ) -> np.ndarray:
        """Normalised torque (3,) in [-1, 1] for a rate setpoint and a gyro sample."""
        sp = sat_pos if sat_pos is not None else (False, False, False)
        sn = sat_neg if sat_neg is not None else (False, False, False)
        core.rate_core(
            self._blob,
            self._bo,
            self._state,
            self._so,
            float(rate_sp[0]),
            float(rate_sp[1]),
            float(rate_sp[2]),
            float(gyro_frd[0]),
            float(gyro_frd[1]),
            float(gyro_frd[2]),
            bool(landed),
            bool(sp[0]),
            bool(sp[1]),
            bool(sp[2]),
            bool(sn[0]),
            bool(sn[1]),
            bool(sn[2]),
        )
        o = self._so + core.RS_TORQUE
        return self._state[o : o + 3].copy()
