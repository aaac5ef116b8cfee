"""Replay: the simulator's force model evaluated along a recorded flight, against what it measured.

A *channel* is one scalar quantity the log measured and the nominal model predicts from the log's
own inputs and state (:class:`Channel`: ``name``, ``measured(flight) -> (t, values)``,
``predicted(flight, model, t) -> values``, ``needs(flight) -> reason or None``); the registry
:data:`CHANNELS` holds them and :func:`register_channel` adds one. :func:`replay` evaluates every
channel a flight supports and returns ``measured``, ``predicted`` and ``residual = measured -
predicted`` per channel, with the reason for each channel it skipped.

Rigid-body force channel (``specific_force_x/y/z``, FRD, m/s^2)
----------------------------------------------------------------
Specific force is what an accelerometer at the centre of mass reads: the non-gravitational force
per unit mass. The nominal model predicts it from the motor inputs ``u_i`` (``esc.rpm`` in rad/s,
else ``esc.command`` 0..1, else ``esc.pwm``), the attitude ``q`` and the velocity ``v`` (NED) of
the log::

    f_pred = (0, 0, -k_T * r_ge(h) * sum_i u_i^2) + D_par(R^T v) / m - diag(d) R^T v

* ``k_T`` (m/s^2 per unit^2): the static thrust coefficient per unit mass, ``T_i / m = k_T u_i^2``
  (the quadratic law of momentum theory, ``T = C_T rho n^2 D^4``, with the rotor speed, or the
  command standing for it). It is *fitted* on the fit split by :func:`fit_nominal` (least squares
  on the airborne samples), because no preset gives it for every log's input units; this is the
  first step of the calibration of the nominal model (issue 17 item 2).
* ``r_ge(h)``: the ground-effect thrust ratio :func:`sim.effects.ground_effect.thrust_ratio` at
  the rotor height over the rotor radius, when the vehicle preset gives the rotor and the log gives
  the height above the floor (else 1).
* ``D_par``: the simulator's parasitic drag :func:`sim.effects.drag.parasitic_drag` with the
  preset's areas and coefficients, at the air velocity ``R^T v`` (no wind: the nominal assumption),
  divided by the preset's mass; omitted without a preset.
* ``d`` (1/s, per body axis): a linear drag per unit mass (the rotor H-force, linear in the
  in-plane speed), fitted with ``k_T`` (it is 0 when the fit split has too little speed to tell;
  where one horizontal axis is flown and the other not, the other takes its value by the
  airframe's symmetry, ``drag_by_symmetry``).
* On the floor (phase ``floor`` of :func:`eval.gap.phases.segment_phases`) with thrust below the
  weight, the floor carries the rest: ``f_pred = R^T (0, 0, -g)``.
* ``b`` (m/s^2, body FRD): the accelerometer's bias, added to the prediction where the specific
  force is measured by ``imu.accel`` (below).

Accelerometer bias
------------------
A MEMS accelerometer reads ``f + b``; ``b`` holds a turn-on part drawn at every power-up (its
repeatability is of the size of the bias: 20 mg per axis in the simulator's IMU model, PX4 SITL's
ADIS16448 defaults) and the unit's constant part. Left in the residual it is read as drag (``x``,
``y``: a bias over a mostly one-signed speed), as a thrust coefficient (``z``: ``b_z / g`` of
``k_T``), and then as wind or added mass. It is calibrated per flight, each log being one power-up:

* **at rest** (:func:`at_rest_accel_bias_se`): on the floor the vehicle is still, so the
  accelerometer must read ``R^T (0, 0, -g)`` whatever the rotors, the mass or the wind do; the
  mean of ``imu.accel - R^T (0, 0, -g)`` over the floor samples (0.5 s from each touchdown and
  liftoff, mocap speed below 5 cm/s) is ``b``, with a standard error from 0.25 s block means. No
  dynamics effect acts there, so none is absorbed; only the accelerometer's own errors are (a
  constant bias of a single flight cannot be told from its turn-on bias; a scale error ``k_z``
  shows as ``-g k_z``, as it does in hover).
* **in flight**, for a fit flight without a floor segment: an intercept per flight and axis in
  the least squares of ``k_T`` and ``d`` (x, y: ``f_j = -d_j v_j + b_j``; z: ``-f_z = k_T s + d_z
  v_z - b_z``). Drag is odd in the speed and the bias even, so ``x``/``y`` need hover or speed of
  both signs; ``z`` needs thrust variation. An intercept whose variance inflation factor exceeds
  10 is not identifiable and is held at 0 (``accel_bias_source`` says so; ``k_T`` or ``d`` then
  carry it, as before).

:func:`fit_nominal` keeps each fit flight's ``b`` (``per_flight_accel_bias``), their mean
(``accel_bias``: the value for a flight with no floor segment) and spread (``accel_bias_std``),
and ``tau`` (``accel_bias_between``): the spread between flights less their at-rest standard error
(method of moments, with three or more flights at rest; else the 20 mg prior). The replay gives a
flight with a floor segment ``b = accel_bias + w (b_rest - accel_bias)``, ``w = tau^2 / (tau^2 +
se^2)`` per axis (:func:`accel_bias_of`): its own value where biases differ between power-ups
(the simulator draws them per flight), the shared value where the flights of one unit agree
within their error. ``accel_bias_at_rest = False`` applies ``accel_bias`` to every flight. The
same ``b`` is added to the prediction of ``specific_force_norm`` (``|(0, 0, -thrust) + b|``) and
of the ``imu_kinematic_*`` channels (the sensor against the mocap): a turn-on bias is a nuisance of
each power-up, which left in those channels would make every flight depart from the reference
flights by its own draw; a constant bias of the unit stays visible there in the share ``1 - w``
(all of it where the reference flights agree, ``tau`` = 0, or with ``accel_bias_at_rest = False``).

Gyro bias
---------
The gyro reads the body rate plus a bias with a turn-on part too (0.5 deg/s per axis in the
simulator's IMU model, PX4 SITL's ADIS16448): at rest it reads the bias alone
(:func:`at_rest_gyro_bias_se`, the same samples at rest). :func:`fit_nominal` keeps the fit
flights' mean (``gyro_bias``) and, with three or more at rest, their spread less the standard
error (``gyro_bias_between``, else the prior :data:`GYRO_TURN_ON_SIGMA`); the channels
``gyro_kinematic_*`` (:mod:`eval.gap.channels_sensor`) add :func:`gyro_bias_of` to the mocap
body rate, weighted per flight as the accelerometer's bias is.

The measured specific force is ``imu.accel`` where the log has it, else ``R^T (a - g)`` with ``a``
the NED acceleration of ``mocap`` (its ``acceleration``, else the Savitzky-Golay derivative of its
``velocity``) and ``g = (0, 0, g)``. A log without a full attitude (CrazyPAD: roll and yaw only)
gets the magnitude channel ``specific_force_norm``: ``|f|`` against ``k_T r_ge sum u_i^2`` (drag is
second order in hover and left out there).

Other channels
--------------
* ``motor_share_m<i>`` (1): ``u_i / sum_j u_j`` against the nominal share (fitted on the fit split,
  ``1/K`` without one); airborne samples only. A weak rotor makes the controller command it more.
  Where the fit flights name their airframes (``metadata["airframe"]``: CrazyPAD's two
  Crazyflies) and there are two or more, each airframe's own mean shares are its nominal
  (:attr:`NominalModel.motor_share_by_airframe`): a sound vehicle's trim is its own (rotor and
  propeller spread, the battery's seat), CrazyPAD's two differing by up to 0.026 in a share
  (0.039 in the yaw trim, :mod:`eval.gap.channels_rot`), as much as a 1 mm tip cut changes it;
  a flight of another airframe takes the pooled shares.
* ``imu_kinematic_x/y/z`` (m/s^2 FRD): ``imu.accel`` against ``R^T (a_mocap - g)``; the part of the
  accelerometer no rigid-body motion explains (vibration, turbulence, sensor errors). ``a_mocap``
  is :func:`acceleration_ned`: the mocap's acceleration, else the derivative of its velocity,
  else the second Savitzky-Golay derivative (quadratic, 0.1 s) of its position.
* ``gyro_x/y/z`` (rad/s FRD): ``imu.gyro`` against 0 (the nominal is a vehicle at rest in
  rotation); meaningful only against reference flights (a distribution comparison).

:func:`residual_force_crosscheck` compares the NED force residual with the residual force a log
computed itself (Neural-Fly's ``fa``, ``setpoint.residual_force``). :func:`compare_distributions`
compares two sets of flights where nothing can be replayed: per phase, Wasserstein and
Kolmogorov-Smirnov distances (:mod:`scipy.stats`) and Welch spectra.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal as sps
from scipy import stats

from flightlog import Flight
from flightlog.frames import rotate_to_body, rotate_to_inertial

from .phases import PHASES, motor_input, segment_phases

GRAVITY = 9.80665
#: prior flight-to-flight (turn-on) spread of an accelerometer bias, m/s^2 per axis: 20 mg, the
#: simulator's IMU model (``sim.sensors.imu.ImuParams.accel_turn_on_sigma``, PX4 SITL's ADIS16448)
TURN_ON_SIGMA = 20e-3 * 9.8
#: the same of a gyro bias, rad/s per axis: 0.5 deg/s (``sim.sensors.imu.ImuParams.gyro_turn_on_sigma``,
#: PX4 SITL's ADIS16448)
GYRO_TURN_ON_SIGMA = 0.5 * np.pi / 180.0


# --------------------------------------------------------------------------------------------
# nominal model
# --------------------------------------------------------------------------------------------
@dataclass
class NominalModel:
    """The nominal force model of one vehicle (module docstring for the equation)."""

    input: str  # "esc.rpm" (rad/s), "esc.command" or "esc.pwm"
    thrust_coefficient: float  # k_T, m/s^2 per unit^2 of the input
    thrust_coefficient_std: float = float("nan")  # spread of per-flight fits (m/s^2 per unit^2)
    linear_drag: tuple[float, float, float] = (0.0, 0.0, 0.0)  # d, 1/s per body axis (FRD)
    # accelerometer bias b (m/s^2, body FRD; module docstring "Accelerometer bias")
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # for a flight without its own at-rest value
    accel_bias_std: tuple[float, float, float] = (float("nan"),) * 3  # flight-to-flight spread
    accel_bias_at_rest: bool = True  # replay calibrates each flight on its own at-rest samples
    # tau: the spread of the bias between flights (power-ups) less their estimation error
    accel_bias_between: tuple[float, float, float] = (TURN_ON_SIGMA,) * 3
    per_flight_accel_bias: list[list[float]] = field(default_factory=list)
    accel_bias_source: list[str] = field(default_factory=list)  # per fit flight: how it was found
    # the gyro's bias (rad/s, body FRD), calibrated at rest like the accelerometer's (module
    # docstring "Gyro bias"): the mean over the fit flights at rest, and the spread between them
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_bias_between: tuple[float, float, float] = (GYRO_TURN_ON_SIGMA,) * 3
    motor_share: tuple[float, ...] = ()
    # per airframe (metadata["airframe"]) where the fit flights name two or more (module docstring)
    motor_share_by_airframe: dict[str, tuple[float, ...]] = field(default_factory=dict)
    gravity: float = GRAVITY
    vehicle: str | None = None
    mass: float | None = None
    rho: float = 1.225
    drag_params: Any = None  # sim.effects.drag.ParasiticDragParams or None
    ground_effect_params: Any = None  # sim.effects.ground_effect.GroundEffectParams or None
    rotor_radius: float | None = None
    rotor_height_offset: float = 0.0  # hub height above the floor when landed (gear), m
    fitted_on: list[str] = field(default_factory=list)
    per_flight_thrust_coefficient: list[float] = field(default_factory=list)
    # a horizontal axis whose linear drag the fit flights do not tell ("x" or "y"), given the
    # other axis' value by the airframe's symmetry (fit_nominal), or "" when both were fitted
    drag_by_symmetry: str = ""
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "vehicle": self.vehicle,
            "input": self.input,
            "thrust_coefficient": self.thrust_coefficient,
            "thrust_coefficient_std": self.thrust_coefficient_std,
            "per_flight_thrust_coefficient": list(self.per_flight_thrust_coefficient),
            "linear_drag": list(self.linear_drag),
            "accel_bias": list(self.accel_bias),
            "accel_bias_std": list(self.accel_bias_std),
            "accel_bias_at_rest": self.accel_bias_at_rest,
            "accel_bias_between": list(self.accel_bias_between),
            "per_flight_accel_bias": [list(b) for b in self.per_flight_accel_bias],
            "accel_bias_source": list(self.accel_bias_source),
            "gyro_bias": list(self.gyro_bias),
            "gyro_bias_between": list(self.gyro_bias_between),
            "motor_share": list(self.motor_share),
            "motor_share_by_airframe": {k: list(v) for k, v in self.motor_share_by_airframe.items()},
            "mass": self.mass,
            "drag_by_symmetry": self.drag_by_symmetry,
            "parasitic_drag": self.drag_params is not None,
            "ground_effect": self.ground_effect_params is not None,
            "fitted_on": list(self.fitted_on),
            "notes": list(self.notes),
        }


def _vehicle_defaults(name: str | None) -> dict[str, Any]:
    """Mass, drag, rotor and ground-effect parameters of a simulator preset (empty without one)."""
    if not name:
        return {}
    try:
        from sim.vehicle import load_vehicle

        v = load_vehicle(name)
    except Exception as exc:  # a preset that does not exist (yet): fit-only model
        return {"note": f"vehicle preset {name!r} not loaded ({exc}); thrust fitted, no parasitic drag"}
    gear = float(getattr(v, "gear_height", 0.0))
    rotor_z = float(np.mean([p[2] for p in v.rotor_positions_frd]))
    return {
        "mass": float(v.mass),
        "rho": float(v.rho),
        "gravity": float(v.gravity),
        "drag_params": v.drag,
        "ground_effect_params": v.ground_effect,
        "rotor_radius": float(v.rotor.radius),
        # hub height above the floor when landed: gear height less the hub's FRD z (up is -z)
        "rotor_height_offset": gear - rotor_z,
    }


def _input_values(flight: Flight, source: str, t: np.ndarray) -> np.ndarray:
    """Motor inputs (n, K) of ``source`` on ``t``; ``esc.rpm`` is converted to rad/s."""
    name = source.split(".", 1)[1]
    esc = flight["esc"]
    v = np.asarray(esc.fields[name], float).reshape(len(esc.t), -1)
    out = np.stack([np.interp(t, esc.t, v[:, i]) for i in range(v.shape[1])], axis=1)
    if name == "rpm":
        out = out * (2.0 * np.pi / 60.0)
    return out


# --------------------------------------------------------------------------------------------
# kinematics of the log
# --------------------------------------------------------------------------------------------
def attitude(flight: Flight, t: np.ndarray) -> np.ndarray | None:
    """Body FRD -> NED quaternions on ``t`` (``mocap.q``, else ``attitude.q``; normalised linear
    interpolation), or None."""
    for s in ("mocap", "attitude"):
        if s in flight and "q" in flight[s].fields:
            st = flight[s]
            q = np.asarray(st.fields["q"], float)
            q = _continuous(q)
            out = np.stack([np.interp(t, st.t, q[:, i]) for i in range(4)], axis=1)
            return out / np.linalg.norm(out, axis=1, keepdims=True)
    return None


def _continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs so that consecutive samples agree (for interpolation)."""
    q = q.copy()
    dots = np.sum(q[1:] * q[:-1], axis=1)
    flips = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    return q * flips[:, None]


def velocity_ned(flight: Flight, t: np.ndarray) -> np.ndarray | None:
    if "mocap" not in flight:
        return None
    m = flight["mocap"]
    if "velocity" in m.fields:
        v = np.asarray(m.fields["velocity"], float)
    elif "position" in m.fields and len(m.t) > 5:
        v = _derivative(m.t, np.asarray(m.fields["position"], float))
    else:
        return None
    return np.stack([np.interp(t, m.t, v[:, i]) for i in range(3)], axis=1)


def _derivative(t: np.ndarray, x: np.ndarray, window_s: float = 0.1) -> np.ndarray:
    """Savitzky-Golay derivative (quadratic, ``window_s`` wide) of samples on a near-uniform clock."""
    dt = float(np.median(np.diff(t)))
    n = max(5, int(round(window_s / dt)) | 1)
    if len(t) <= n:
        return np.gradient(x, t, axis=0)
    return sps.savgol_filter(x, n, 2, deriv=1, delta=dt, axis=0)


class FlightMemo:
    """Values computed for a flight (and a model, when they depend on it), remembered under a key:
    the last ``size`` of them, least recently used dropped first. The flight and the model are held
    by the entry and compared by identity, so their ids are not reused while cached (flights are
    read-only; a model is not changed after its fit)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._entries: OrderedDict = OrderedDict()

    def __call__(self, flight: Flight, key: tuple, compute: Callable[[], Any], model: Any = None) -> Any:
        k = (id(flight), id(model), *key)
        hit = self._entries.get(k)
        if hit is not None and hit[0] is flight and hit[1] is model:
            self._entries.move_to_end(k)
            return hit[2]
        value = compute()
        self._entries[k] = (flight, model, value)
        while len(self._entries) > self.size:
            self._entries.popitem(last=False)
        return value


#: phases and force predictions of the replay
_memo = FlightMemo(64)


def _tkey(t: np.ndarray) -> tuple:
    t = np.asarray(t, float)
    return (t.size, float(t[0]) if t.size else 0.0, float(t[-1]) if t.size else 0.0, float(t.sum()))


def phases_of(flight: Flight, t: np.ndarray):
    """:func:`eval.gap.phases.segment_phases` of ``flight`` on ``t`` with its default thresholds,
    remembered per flight and clock (the replay, its channels and the candidates ask for the same
    phases many times)."""
    return _memo(flight, ("phases", *_tkey(t)), lambda: segment_phases(flight, t))


def _second_derivative(t: np.ndarray, x: np.ndarray, window_s: float = 0.1) -> np.ndarray:
    """Savitzky-Golay second derivative (quadratic, ``window_s`` wide) on a near-uniform clock."""
    dt = float(np.median(np.diff(t)))
    n = max(5, int(round(window_s / dt)) | 1)
    if len(t) <= n:
        return np.gradient(np.gradient(x, t, axis=0), t, axis=0)
    return sps.savgol_filter(x, n, 2, deriv=2, delta=dt, axis=0)


def acceleration_ned(flight: Flight) -> tuple[np.ndarray, np.ndarray] | None:
    """``(t, a)``: the mocap acceleration (NED m/s^2): given, else the Savitzky-Golay derivative
    (quadratic, 0.1 s) of its velocity, else the second derivative of its position (a simulated
    flight's mocap: position and attitude only); None without any of them."""
    if "mocap" not in flight:
        return None
    m = flight["mocap"]
    if "acceleration" in m.fields:
        return m.t, np.asarray(m.fields["acceleration"], float)
    if "velocity" in m.fields and len(m.t) > 5:
        return _memo(
            flight, ("acc_v",), lambda: (m.t, _derivative(m.t, np.asarray(m.fields["velocity"], float)))
        )
    if "position" in m.fields and len(m.t) > 5:
        return _memo(
            flight,
            ("acc_p",),
            lambda: (m.t, _second_derivative(m.t, np.asarray(m.fields["position"], float))),
        )
    return None


def _at_rest_se(
    flight: Flight, field: str, gravity: float | None, edge_s: float, min_s: float, max_speed: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(mean, se)`` of ``imu.<field>`` less what it reads at rest (``R^T (0, 0, -g)`` for the
    accelerometer, ``gravity`` given; zero rate for the gyro, ``gravity`` None) over the samples at
    rest on the floor (:func:`at_rest_accel_bias_se`), the standard error from 0.25 s block means."""
    if not _has(flight, f"imu.{field}"):
        return None

    def compute():
        imu = flight["imu"]
        t = np.asarray(imu.t, float)
        q = attitude(flight, t)
        if q is None or len(t) < 2:
            return None
        ph = phases_of(flight, t)
        rest = np.zeros(len(t), bool)
        for a0, a1 in ph.spans("floor"):
            rest |= (t >= a0 + edge_s) & (t <= a1 - edge_s)
        v = velocity_ned(flight, t)
        if v is not None:
            rest &= np.linalg.norm(v, axis=1) < max_speed
        dt = float(np.median(np.diff(t)))
        if rest.sum() * dt < min_s:
            return None
        e = np.asarray(imu.fields[field], float)[rest]
        if gravity is not None:
            e = e - rotate_to_body(q[rest], np.tile([0.0, 0.0, -gravity], (int(rest.sum()), 1)))
        # standard error from the means of 0.25 s blocks (idle-motor vibration is not white)
        nb = max(1, int(round(0.25 / dt)))
        m = (len(e) // nb) * nb
        blocks = e[:m].reshape(-1, nb, 3).mean(axis=1)
        se = blocks.std(axis=0, ddof=1) / np.sqrt(len(blocks)) if len(blocks) > 1 else np.full(3, np.inf)
        return np.mean(e, axis=0), se

    return _memo(flight, ("rest_bias", field, gravity, edge_s, min_s, max_speed), compute)


def at_rest_accel_bias_se(
    flight: Flight,
    gravity: float = GRAVITY,
    edge_s: float = 0.5,
    min_s: float = 0.5,
    max_speed: float = 0.05,
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(bias, se)``: the accelerometer bias (3,) FRD m/s^2 of this flight from its samples at
    rest on the floor, and its standard error (from 0.25 s block means):
    the mean of ``imu.accel - R^T (0, 0, -g)`` over the ``floor`` phase less ``edge_s`` at each end
    of every floor run (touchdown, liftoff), where the mocap speed is below ``max_speed`` (when
    the log has a mocap position or velocity); None with less than ``min_s`` seconds of such
    samples, or without ``imu.accel`` or a full attitude (module docstring)."""
    return _at_rest_se(flight, "accel", float(gravity), edge_s, min_s, max_speed)


def at_rest_gyro_bias_se(
    flight: Flight, edge_s: float = 0.5, min_s: float = 0.5, max_speed: float = 0.05
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(bias, se)``: the gyro bias (3,) FRD rad/s of this flight from the same samples at rest
    as :func:`at_rest_accel_bias_se` (the vehicle still: the gyro reads its bias and noise; the
    earth's rate, 7e-5 rad/s, is below both)."""
    return _at_rest_se(flight, "gyro", None, edge_s, min_s, max_speed)


def gyro_bias_of(flight: Flight, model: NominalModel | None) -> np.ndarray:
    """The gyro bias (3,) the replay adds to the predicted body rate of ``flight``
    (``gyro_kinematic_*``): ``gyro_bias + w (b_rest - gyro_bias)`` as :func:`accel_bias_of` does
    for the accelerometer (module docstring "Gyro bias"); zero without a model or ``imu.gyro``."""
    if model is None or not _has(flight, "imu.gyro"):
        return np.zeros(3)
    b0 = np.asarray(getattr(model, "gyro_bias", (0.0, 0.0, 0.0)), float)
    if model.accel_bias_at_rest:
        r = at_rest_gyro_bias_se(flight)
        if r is not None:
            return b0 + at_rest_gyro_weight(flight, model) * (r[0] - b0)
    return b0


def at_rest_gyro_weight(flight: Flight, model: NominalModel | None) -> np.ndarray:
    """Per axis ``w = tau^2 / (tau^2 + se^2)`` of :func:`gyro_bias_of` (``tau`` the model's
    ``gyro_bias_between``); 0 without an at-rest value."""
    if model is None or not model.accel_bias_at_rest or not _has(flight, "imu.gyro"):
        return np.zeros(3)
    r = at_rest_gyro_bias_se(flight)
    if r is None:
        return np.zeros(3)
    tau2 = np.asarray(getattr(model, "gyro_bias_between", (GYRO_TURN_ON_SIGMA,) * 3), float) ** 2
    return np.where(tau2 > 0, tau2 / (tau2 + r[1] ** 2), 0.0)


def at_rest_accel_bias(flight: Flight, gravity: float = GRAVITY) -> np.ndarray | None:
    """The accelerometer bias (3,) FRD m/s^2 of this flight at rest (:func:`at_rest_accel_bias_se`)."""
    r = at_rest_accel_bias_se(flight, gravity)
    return None if r is None else r[0]


def accel_bias_of(flight: Flight, model: NominalModel | None) -> np.ndarray:
    """The accelerometer bias (3,) the replay adds to the predicted specific force of ``flight``:
    its own at-rest value where the model calibrates at rest and the flight has one, else the
    model's ``accel_bias``; zero where the specific force is not measured by ``imu.accel``."""
    if model is None or not _has(flight, "imu.accel"):
        return np.zeros(3)
    b0 = np.asarray(model.accel_bias, float)
    if model.accel_bias_at_rest:
        r = at_rest_accel_bias_se(flight, model.gravity)
        if r is not None:
            return b0 + at_rest_weight(flight, model) * (r[0] - b0)
    return b0


def at_rest_weight(flight: Flight, model: NominalModel | None) -> np.ndarray:
    """Per axis, the weight ``w = tau^2 / (tau^2 + se^2)`` of the flight's own at-rest bias
    against the model's ``accel_bias`` in :func:`accel_bias_of` (``tau`` the model's
    ``accel_bias_between``, ``se`` the at-rest standard error); 0 without an at-rest value."""
    if model is None or not model.accel_bias_at_rest or not _has(flight, "imu.accel"):
        return np.zeros(3)
    r = at_rest_accel_bias_se(flight, model.gravity)
    if r is None:
        return np.zeros(3)
    tau2 = np.asarray(model.accel_bias_between, float) ** 2
    return np.where(tau2 > 0, tau2 / (tau2 + r[1] ** 2), 0.0)


def measured_specific_force(flight: Flight) -> tuple[np.ndarray, np.ndarray, str] | None:
    """``(t, f_frd, source)``: ``imu.accel``, else ``R^T (a_mocap - g)``; None when neither."""
    if "imu" in flight and "accel" in flight["imu"].fields:
        imu = flight["imu"]
        return imu.t, np.asarray(imu.fields["accel"], float), "imu.accel"
    acc = acceleration_ned(flight)
    if acc is None:
        return None
    t, a = acc
    q = attitude(flight, t)
    if q is None:
        return None
    f_ned = a - np.array([0.0, 0.0, GRAVITY])
    return t, rotate_to_body(q, f_ned), "mocap kinematics R^T (a - g)"


def measured_specific_force_norm(flight: Flight) -> tuple[np.ndarray, np.ndarray] | None:
    """``(t, |f|)`` from ``imu.accel``, else ``|a_mocap - g|`` (no attitude needed) where the mocap
    gives its acceleration or velocity, else the body-z accelerometer of a controller log
    (``controller.accel_z``, :mod:`flightlog.crazyflie`: ``|f_z|``, the in-plane specific force,
    drag only, left out as second order in hover), else ``|a_mocap - g|`` from the second derivative
    of the mocap position."""
    if "imu" in flight and "accel" in flight["imu"].fields:
        imu = flight["imu"]
        return imu.t, np.linalg.norm(np.asarray(imu.fields["accel"], float), axis=1)
    mo = flight["mocap"].fields if "mocap" in flight else {}
    if "acceleration" not in mo and "velocity" not in mo and _has(flight, "controller.accel_z"):
        c = flight["controller"]
        return c.t, np.abs(np.asarray(c.fields["accel_z"], float))
    acc = acceleration_ned(flight)
    if acc is None:
        return None
    t, a = acc
    return t, np.linalg.norm(a - np.array([0.0, 0.0, GRAVITY]), axis=1)


# --------------------------------------------------------------------------------------------
# the force model
# --------------------------------------------------------------------------------------------
def _ground_ratio(flight: Flight, model: NominalModel, t: np.ndarray, phases=None) -> np.ndarray:
    if model.ground_effect_params is None or model.rotor_radius is None:
        return np.ones(len(t))
    ph = phases if phases is not None else phases_of(flight, t)
    if ph.height is None or not ph.height_reference.startswith("floor level"):
        return np.ones(len(t))
    from sim.effects.ground_effect import thrust_ratio

    h = np.maximum(ph.height, 0.0) + model.rotor_height_offset
    return np.asarray(thrust_ratio(h / model.rotor_radius, model.ground_effect_params), float)


def thrust_per_mass(flight: Flight, model: NominalModel, t: np.ndarray, phases=None) -> np.ndarray:
    """``k_T r_ge(h) sum_i u_i^2`` (m/s^2) on ``t``."""
    u = _input_values(flight, model.input, t)
    return model.thrust_coefficient * _ground_ratio(flight, model, t, phases) * np.sum(u * u, axis=1)


def _drag_per_mass(model: NominalModel, va_body: np.ndarray) -> np.ndarray:
    out = -va_body * np.asarray(model.linear_drag)[None, :]
    if model.drag_params is not None and model.mass:
        from sim.effects.drag import parasitic_drag

        out = out + np.asarray(parasitic_drag(va_body, model.rho, model.drag_params), float) / model.mass
    return out


def predicted_specific_force(flight: Flight, model: NominalModel, t: np.ndarray) -> np.ndarray:
    """``f_pred`` (n, 3) FRD m/s^2 on ``t`` (module docstring): the force model, without the
    accelerometer's bias (:func:`accel_bias_of`); remembered per flight, model and clock, and
    returned read-only."""
    return _memo(flight, ("f_model", *_tkey(t)), lambda: _predicted_specific_force(flight, model, t), model)


def _predicted_specific_force(flight: Flight, model: NominalModel, t: np.ndarray) -> np.ndarray:
    q = attitude(flight, t)
    if q is None:
        raise ValueError("predicted_specific_force needs an attitude (mocap.q or attitude.q)")
    ph = phases_of(flight, t)
    thrust = thrust_per_mass(flight, model, t, ph)
    f = np.zeros((len(t), 3))
    f[:, 2] = -thrust
    v = velocity_ned(flight, t)
    if v is not None:
        f += _drag_per_mass(model, rotate_to_body(q, v))
    floor = (ph.labels == "floor") & (thrust < model.gravity)
    if floor.any():
        f[floor] = rotate_to_body(q[floor], np.tile([0.0, 0.0, -model.gravity], (int(floor.sum()), 1)))
    f.setflags(write=False)
    return f


def predicted_specific_force_norm(flight: Flight, model: NominalModel, t: np.ndarray) -> np.ndarray:
    """``|(0, 0, -k_T r_ge sum u^2) + b|`` (``g`` for the thrust on the floor), with ``b`` the
    accelerometer bias of the specific-force channels (:func:`accel_bias_of`; zero where the
    magnitude is not measured by ``imu.accel``), so that the magnitude is calibrated at rest as the
    axes are."""
    ph = phases_of(flight, t)
    thrust = thrust_per_mass(flight, model, t, ph)
    floor = (ph.labels == "floor") & (thrust < model.gravity)
    f = np.where(floor, model.gravity, thrust)
    b = accel_bias_of(flight, model)
    if not np.any(b):
        return f
    return np.sqrt(b[0] ** 2 + b[1] ** 2 + (f - b[2]) ** 2)


# --------------------------------------------------------------------------------------------
# channels
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Channel:
    """One replayed quantity: what the log measured and what the model predicts (module docstring).

    ``measured(flight) -> (t, values)``; ``predicted(flight, model, t) -> values`` on that clock
    (``model`` may be None for channels that need no model); ``needs(flight) -> None`` when the
    flight supports the channel, else the reason; ``valid(flight, t) -> bool mask`` (optional) marks
    the samples where the channel is defined.

    ``drift_s``: the channel's residual carries a slow sensor drift the nominal model cannot
    predict (a random-walk or Gauss-Markov bias of the sensor, whose path differs per power-up):
    the attribution and the shrink (:mod:`eval.gap.attribute`) then compare residual and deltas
    after the same zero-phase high-pass at ``1 / drift_s`` Hz (:func:`eval.gap.attribute.detrend`),
    a generalised least squares whose whitening the high-pass approximates. None: no such drift.
    """

    name: str
    unit: str
    measured: Callable[[Flight], tuple[np.ndarray, np.ndarray]]
    predicted: Callable[[Flight, NominalModel | None, np.ndarray], np.ndarray]
    needs: Callable[[Flight], str | None]
    needs_model: bool = True
    valid: Callable[[Flight, np.ndarray], np.ndarray] | None = None
    description: str = ""
    drift_s: float | None = None


CHANNELS: dict[str, Channel] = {}


def register_channel(channel: Channel) -> Channel:
    """Add a channel to :data:`CHANNELS` (replacing one of the same name)."""
    CHANNELS[channel.name] = channel
    return channel


def _has(flight: Flight, need: str) -> bool:
    s, _, f = need.partition(".")
    return s in flight and (not f or f in flight[s].fields)


def _needs_motors(flight: Flight) -> str | None:
    return None if motor_input(flight) is not None else "no motor stream (esc.command/rpm/pwm)"


def _needs_force(flight: Flight) -> str | None:
    r = _needs_motors(flight)
    if r:
        return r
    if attitude(flight, np.array([flight.t_start])) is None:
        return "no full attitude (mocap.q or attitude.q)"
    if measured_specific_force(flight) is None:
        return "no measured specific force (imu.accel, or mocap acceleration/velocity with attitude)"
    return None


def _needs_norm(flight: Flight) -> str | None:
    r = _needs_motors(flight)
    if r:
        return r
    if measured_specific_force_norm(flight) is None:
        return "no measured specific force (imu.accel or mocap acceleration/velocity)"
    return None


def _axis_channel(axis: int, name: str) -> Channel:
    def measured(flight: Flight) -> tuple[np.ndarray, np.ndarray]:
        t, f, _ = measured_specific_force(flight)
        return t, f[:, axis]

    def predicted(flight: Flight, model: NominalModel | None, t: np.ndarray) -> np.ndarray:
        # the three axes share one evaluation (per flight, model and clock)
        key = ("f_pred", *_tkey(t))
        f = _memo(
            flight,
            key,
            lambda: predicted_specific_force(flight, model, t) + accel_bias_of(flight, model),
            model,
        )
        return f[:, axis].copy()

    return Channel(
        name, "m/s^2", measured, predicted, _needs_force, description=f"specific force {'xyz'[axis]} FRD"
    )


for _i, _n in enumerate(("specific_force_x", "specific_force_y", "specific_force_z")):
    register_channel(_axis_channel(_i, _n))

register_channel(
    Channel(
        "specific_force_norm",
        "m/s^2",
        lambda f: measured_specific_force_norm(f),
        predicted_specific_force_norm,
        _needs_norm,
        description="|specific force| against the thrust per mass",
    )
)


def _airborne(flight: Flight, t: np.ndarray) -> np.ndarray:
    return phases_of(flight, t).labels != "floor"


def nominal_shares(flight: Flight, model: NominalModel | None) -> tuple[float, ...]:
    """The nominal motor shares of ``flight``: its airframe's where the model has them, else the
    pooled ones (empty without a model)."""
    if model is None:
        return ()
    unit = flight.metadata.get("airframe") if isinstance(flight.metadata, dict) else None
    return tuple(model.motor_share_by_airframe.get(unit, model.motor_share)) if unit else model.motor_share


def _share_channel(i: int) -> Channel:
    def needs(flight: Flight) -> str | None:
        mot = motor_input(flight)
        if mot is None:
            return "no motor stream (esc.command/rpm/pwm)"
        return None if mot[2].shape[1] > i else f"the log has {mot[2].shape[1]} motors"

    def measured(flight: Flight) -> tuple[np.ndarray, np.ndarray]:
        _, t, u = motor_input(flight)
        s = np.sum(u, axis=1)
        return t, np.where(s > 0, u[:, i] / np.where(s > 0, s, 1.0), np.nan)

    def predicted(flight: Flight, model: NominalModel | None, t: np.ndarray) -> np.ndarray:
        k = motor_input(flight)[2].shape[1]
        shares = nominal_shares(flight, model)
        share = shares[i] if len(shares) > i else 1.0 / k
        return np.full(len(t), share)

    return Channel(
        f"motor_share_m{i + 1}",
        "1",
        measured,
        predicted,
        needs,
        needs_model=False,
        valid=_airborne,
        description=f"motor {i + 1}'s share of the summed motor input",
    )


for _i in range(4):
    register_channel(_share_channel(_i))


IMU_KINEMATIC_CHANNELS = ("imu_kinematic_x", "imu_kinematic_y", "imu_kinematic_z")


def kinematic_specific_force(flight: Flight, t: np.ndarray, gravity: float = GRAVITY) -> np.ndarray:
    """``R^T (a - g)`` (n, 3) FRD m/s^2 on ``t`` from the mocap (:func:`acceleration_ned`) and the
    attitude: the specific force of the rigid-body motion (the ``imu_kinematic_*`` prediction);
    NaN outside the mocap's span."""
    ta, a = acceleration_ned(flight)
    a_t = np.stack([np.interp(t, ta, a[:, j], left=np.nan, right=np.nan) for j in range(3)], axis=1)
    out = np.full((len(t), 3), np.nan)
    ok = np.all(np.isfinite(a_t), axis=1)
    if ok.any():
        out[ok] = rotate_to_body(attitude(flight, t[ok]), a_t[ok] - np.array([0.0, 0.0, gravity]))
    return out


def _kin_channel(axis: int) -> Channel:
    def needs(flight: Flight) -> str | None:
        if not _has(flight, "imu.accel"):
            return "no imu.accel"
        if acceleration_ned(flight) is None:
            return "no mocap acceleration, velocity or position"
        if attitude(flight, np.array([flight.t_start])) is None:
            return "no attitude"
        return None

    def measured(flight: Flight) -> tuple[np.ndarray, np.ndarray]:
        imu = flight["imu"]
        return imu.t, np.asarray(imu.fields["accel"], float)[:, axis]

    def predicted(flight: Flight, model: NominalModel | None, t: np.ndarray) -> np.ndarray:
        g = model.gravity if model is not None else GRAVITY
        key = ("kin_pred", g, *_tkey(t))
        f = _memo(flight, key, lambda: kinematic_specific_force(flight, t, g))[:, axis]
        # the flight's turn-on bias, calibrated at rest as for the specific force (a nuisance of
        # each power-up: module docstring "Accelerometer bias")
        return f + accel_bias_of(flight, model)[axis]

    return Channel(
        f"imu_kinematic_{'xyz'[axis]}",
        "m/s^2",
        measured,
        predicted,
        needs,
        needs_model=False,
        description="accelerometer against the mocap kinematics",
    )


def _gyro_channel(axis: int) -> Channel:
    def measured(flight: Flight) -> tuple[np.ndarray, np.ndarray]:
        imu = flight["imu"]
        return imu.t, np.asarray(imu.fields["gyro"], float)[:, axis]

    return Channel(
        f"gyro_{'xyz'[axis]}",
        "rad/s",
        measured,
        lambda f, m, t: np.zeros(len(t)),
        lambda f: None if _has(f, "imu.gyro") else "no imu.gyro",
        needs_model=False,
        description="body rate against a vehicle at rest in rotation (compare with references)",
    )


for _i in range(3):
    register_channel(_kin_channel(_i))
for _i in range(3):
    register_channel(_gyro_channel(_i))


# --------------------------------------------------------------------------------------------
# fit and replay
# --------------------------------------------------------------------------------------------
def _ls_with_intercepts(
    cols: list[np.ndarray], y: np.ndarray, groups: np.ndarray, free: Sequence[int], max_vif: float = 10.0
) -> tuple[np.ndarray, dict[int, float], list[int]]:
    """Least squares of ``y`` on the shared columns ``cols`` plus one intercept column per group
    of ``free`` (the rows of ``groups == g``). An intercept whose variance inflation factor
    ``|a_j|^2 / |a_j - P a_j|^2`` (``P`` the projection on the other columns) exceeds ``max_vif``
    (the shared columns nearly constant over its rows: speed of one sign, thrust without
    variation) is not identifiable: every such intercept is dropped (held at 0) and the rest
    refitted. Returns the shared coefficients, the intercept of each kept group and the dropped
    groups."""
    free = list(free)
    dropped: list[int] = []
    while True:
        icols = [(groups == g).astype(float) for g in free]
        A = np.column_stack([*cols, *icols]) if (cols or icols) else np.zeros((len(y), 0))
        bad = []
        for j, g in enumerate(free):
            others = np.delete(A, len(cols) + j, axis=1)
            a_j = icols[j]
            res = a_j - others @ np.linalg.lstsq(others, a_j, rcond=None)[0] if others.shape[1] else a_j
            rr = float(res @ res)
            if rr <= 0.0 or float(a_j @ a_j) / rr > max_vif:
                bad.append(g)
        if not bad:
            sol = np.linalg.lstsq(A, y, rcond=None)[0] if A.shape[1] else np.zeros(0)
            return sol[: len(cols)], {g: float(sol[len(cols) + j]) for j, g in enumerate(free)}, dropped
        free = [g for g in free if g not in bad]
        dropped += bad


def fit_nominal(
    flights: Sequence[Flight],
    vehicle: str | None = None,
    input: str | None = None,
    fit_linear_drag: bool = True,
    min_speed_for_drag: float = 0.5,
    fit_accel_bias: bool = True,
) -> NominalModel:
    """Calibrate the nominal model on the fit split (module docstring): ``k_T`` by least squares
    on the airborne samples (z specific force where the log has a full attitude, else the
    magnitude), the linear drag ``d`` where the flights reach ``min_speed_for_drag`` m/s, the
    accelerometer bias of each flight (``fit_accel_bias``; at rest where the flight has a floor
    segment, else with ``k_T`` and ``d`` where identifiable: module docstring) and the mean
    airborne motor shares. ``thrust_coefficient_std`` is the spread of per-flight fits."""
    if not flights:
        raise ValueError("fit_nominal: no flights to fit on")
    defaults = _vehicle_defaults(vehicle)
    notes = [defaults.pop("note")] if "note" in defaults else []
    sources = [motor_input(f) for f in flights]
    if any(s is None for s in sources):
        raise ValueError("fit_nominal: every fit flight needs a motor stream (esc.command/rpm/pwm)")
    src = input or sources[0][0]
    model = NominalModel(input=src, thrust_coefficient=1.0, vehicle=vehicle, notes=notes, **defaults)
    # per fit flight with a full attitude: s = r_ge sum u^2, va (body air velocity), the measured
    # specific force less the parasitic drag and the at-rest bias, and whether its bias is free
    full_rows: list[dict[str, Any]] = []
    norm_rows: list[tuple[np.ndarray, np.ndarray]] = []
    shares: list[np.ndarray] = []
    units: list[str | None] = []
    for f in flights:
        full = _needs_force(f) is None
        if full:
            t, fm, _ = measured_specific_force(f)
        else:
            t, fn = measured_specific_force_norm(f)
        ph = phases_of(f, t)
        air = ph.labels != "floor"
        if air.sum() < 10:
            continue
        u = _input_values(f, src, t)
        s = _ground_ratio(f, model, t, ph) * np.sum(u * u, axis=1)
        name = str(f.metadata.get("source", ""))
        if full:
            q = attitude(f, t)
            v = velocity_ned(f, t)
            va = rotate_to_body(q, v) if v is not None else np.zeros((len(t), 3))
            quad = _drag_per_mass(
                NominalModel(src, 1.0, drag_params=model.drag_params, mass=model.mass, rho=model.rho), va
            )
            sensor = fit_accel_bias and _has(f, "imu.accel")
            rest_se = at_rest_accel_bias_se(f, model.gravity) if sensor else None
            rest = None if rest_se is None else rest_se[0]
            b0 = rest if rest is not None else np.zeros(3)
            full_rows.append(
                {
                    "name": name,
                    "s": s[air],
                    "va": va[air],
                    "f": (fm - quad - b0)[air],
                    "bias": b0,
                    "source": "at rest"
                    if rest is not None
                    else ("in flight" if sensor else "none (no imu.accel)"),
                    "free": sensor and rest is None,
                    "se": rest_se[1] if rest_se is not None else np.full(3, np.nan),
                    "known": np.full(3, sensor),
                }
            )
        else:
            norm_rows.append((s[air], fn[air]))
        uu = u[air]
        tot = uu.sum(axis=1)
        shares.append((uu[tot > 0] / tot[tot > 0, None]).mean(axis=0))
        units.append(f.metadata.get("airframe") if isinstance(f.metadata, dict) else None)
        model.fitted_on.append(name)
    if not full_rows and not norm_rows:
        raise ValueError("fit_nominal: no airborne samples in the fit flights")
    per_flight: list[float] = []
    d = [0.0, 0.0, 0.0]
    if full_rows:
        groups = np.concatenate([np.full(len(r["s"]), i) for i, r in enumerate(full_rows)])
        free = [i for i, r in enumerate(full_rows) if r["free"]]
        S = np.concatenate([r["s"] for r in full_rows])
        va = np.concatenate([r["va"] for r in full_rows])
        F = np.concatenate([r["f"] for r in full_rows])
        # z: -f_z = k s + d_z va_z - b_z (the intercept fitted is -b_z); the flights with the
        # magnitude only join with |f| = k s (group -1: no drag, no intercept)
        fit_dz = fit_linear_drag and np.percentile(np.abs(va[:, 2]), 90) > 0.2 * min_speed_for_drag
        n_norm = sum(len(r[0]) for r in norm_rows)
        cols = [np.concatenate([S, *[r[0] for r in norm_rows]])]
        if fit_dz:
            cols.append(np.concatenate([va[:, 2], np.zeros(n_norm)]))
        yz = np.concatenate([-F[:, 2], *[r[1] for r in norm_rows]])
        gz = np.concatenate([groups, np.full(n_norm, -1)])
        sol, icpt, dropped = _ls_with_intercepts(cols, yz, gz, free)
        k = float(sol[0])
        d[2] = float(sol[1]) if fit_dz else 0.0
        for i, c in icpt.items():
            full_rows[i]["bias"] = full_rows[i]["bias"] + np.array([0.0, 0.0, -c])
        for i in dropped:
            full_rows[i]["source"] += "; z not identifiable (thrust without variation): 0"
            full_rows[i]["known"][2] = False
        # x, y: f_j = -d_j va_j + b_j
        fitted = [False, False]
        for j in range(2):
            cols = []
            fit_dj = fit_linear_drag and np.percentile(np.abs(va[:, j]), 90) > min_speed_for_drag
            fitted[j] = fit_dj
            if fit_dj:
                cols.append(-va[:, j])
            sol, icpt, dropped = _ls_with_intercepts(cols, F[:, j], groups, free)
            d[j] = float(sol[0]) if fit_dj else 0.0
            for i, c in icpt.items():
                e = np.zeros(3)
                e[j] = c
                full_rows[i]["bias"] = full_rows[i]["bias"] + e
            for i in dropped:
                full_rows[i]["source"] += f"; {'xy'[j]} not identifiable (speed of one sign): 0"
                full_rows[i]["known"][j] = False
        if fitted[0] != fitted[1]:
            # one horizontal axis flown, the other not (Neural-Fly's figure-8: body y speed 0.03
            # m/s rms): the rotor drag of a quad-x, its larger part, is the same along x and y
            # (the rotor H-force does not depend on the in-plane direction), so the unflown axis
            # takes the flown one's value rather than 0, which would make a wind along it free
            j = 0 if fitted[1] else 1
            d[j] = d[1 - j]
            model.drag_by_symmetry = "xy"[j]
        for r in full_rows:
            # the flight's own k: its z residual with the shared d_z and its own bias
            y = -(r["f"][:, 2] - (r["bias"][2] if r["free"] else 0.0)) - d[2] * r["va"][:, 2]
            per_flight.append(float(np.dot(r["s"], y) / np.dot(r["s"], r["s"])))
    else:
        Sn = np.concatenate([r[0] for r in norm_rows])
        Yn = np.concatenate([r[1] for r in norm_rows])
        k = float(np.dot(Sn, Yn) / np.dot(Sn, Sn))
    per_flight += [float(np.dot(a, b) / np.dot(a, a)) for a, b in norm_rows]
    model.thrust_coefficient = k
    model.per_flight_thrust_coefficient = per_flight
    model.thrust_coefficient_std = float(np.std(per_flight, ddof=1)) if len(per_flight) > 1 else float("nan")
    model.linear_drag = (d[0], d[1], d[2])
    with_bias = [r for r in full_rows if not r["source"].startswith("none")]
    model.per_flight_accel_bias = [[float(x) for x in r["bias"]] for r in with_bias]
    model.accel_bias_source = [f"{r['name']}: {r['source']}" for r in with_bias]
    if with_bias:
        # mean and spread per axis over the flights where that axis was identified
        B = np.where(np.array([r["known"] for r in with_bias]), np.array(model.per_flight_accel_bias), np.nan)
        n = np.sum(np.isfinite(B), axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            model.accel_bias = tuple(
                float(x) if np.isfinite(x) else 0.0 for x in np.nanmean(np.where(n > 0, B, 0.0), 0)
            )
            if len(B) > 1:
                model.accel_bias_std = tuple(
                    float(np.nanstd(B[:, j], ddof=1)) if n[j] > 1 else float("nan") for j in range(3)
                )
        at_rest = [r for r in with_bias if not r["free"]]
        if len(at_rest) >= 3:
            # between-flight spread by the method of moments: observed variance less the mean
            # squared standard error of the at-rest values (0 when the flights agree within it)
            Br = np.array([r["bias"] for r in at_rest])
            se2 = np.nanmean(np.array([r["se"] for r in at_rest]) ** 2, axis=0)
            tau2 = np.maximum(Br.var(axis=0, ddof=1) - se2, 0.0)
            model.accel_bias_between = tuple(float(x) for x in np.sqrt(tau2))
    if fit_accel_bias:
        _fit_gyro_bias(model, flights)
    model.motor_share = tuple(float(x) for x in np.mean(shares, axis=0))
    named = sorted({u for u in units if u})
    if len(named) >= 2:
        model.motor_share_by_airframe = {
            u: tuple(
                float(x) for x in np.mean([s for s, v in zip(shares, units, strict=True) if v == u], axis=0)
            )
            for u in named
        }
    return model


def _fit_gyro_bias(model: NominalModel, flights: Sequence[Flight]) -> None:
    """The gyro bias of the fit flights at rest (module docstring "Gyro bias"): their mean
    ``gyro_bias`` and, with three or more, the spread between them less their standard error
    (method of moments) as ``gyro_bias_between`` (else the prior :data:`GYRO_TURN_ON_SIGMA`)."""
    rest = [r for r in (at_rest_gyro_bias_se(f) for f in flights) if r is not None]
    if not rest:
        return
    B = np.array([r[0] for r in rest])
    model.gyro_bias = tuple(float(x) for x in B.mean(axis=0))
    if len(rest) >= 3:
        se2 = np.mean(np.array([r[1] for r in rest]) ** 2, axis=0)
        tau = np.sqrt(np.maximum(B.var(axis=0, ddof=1) - se2, 0.0))
        model.gyro_bias_between = tuple(float(x) for x in tau)


@dataclass
class ChannelResidual:
    """One channel replayed along one flight."""

    channel: str
    unit: str
    t: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray
    valid: np.ndarray  # bool: samples where the channel is defined

    @property
    def residual(self) -> np.ndarray:
        return np.where(self.valid, self.measured - self.predicted, 0.0)


@dataclass
class ReplayResult:
    """The channels of one flight: residuals, and the reason for each channel skipped."""

    name: str
    flight: Flight
    channels: dict[str, ChannelResidual]
    skipped: dict[str, str]


def replay(
    flight: Flight,
    model: NominalModel | None,
    channels: Sequence[str] | None = None,
    name: str | None = None,
) -> ReplayResult:
    """Evaluate each channel (default: every registered one) that ``flight`` supports."""
    out: dict[str, ChannelResidual] = {}
    skipped: dict[str, str] = {}
    for cname in channels or list(CHANNELS):
        ch = CHANNELS[cname]
        reason = ch.needs(flight)
        if reason is None and ch.needs_model and model is None:
            reason = "needs a nominal model (fit_nominal)"
        if reason is None and ch.needs_model and model is not None and not _has(flight, model.input):
            reason = f"the model's input {model.input} is not in this flight"
        if reason is not None:
            skipped[cname] = reason
            continue
        t, m = ch.measured(flight)
        p = np.asarray(ch.predicted(flight, model, t), float)
        valid = np.isfinite(m) & np.isfinite(p)
        if ch.valid is not None:
            valid &= ch.valid(flight, t)
        out[cname] = ChannelResidual(cname, ch.unit, np.asarray(t, float), np.asarray(m, float), p, valid)
    nm = name or str(flight.metadata.get("source", "flight"))
    return ReplayResult(nm, flight, out, skipped)


def residual_force_crosscheck(flight: Flight, model: NominalModel) -> dict[str, Any] | None:
    """Our force residual against the log's own (``setpoint.residual_force``, N NED: Neural-Fly's
    ``fa``): per NED axis the correlation and the least-squares gain of ``fa / m`` on ours
    (``m`` the preset's mass, else the gain is in kg). None when the log has no residual force."""
    if not _has(flight, "setpoint.residual_force") or _needs_force(flight) is not None:
        return None
    t, fm, _ = measured_specific_force(flight)
    fp = predicted_specific_force(flight, model, t) + accel_bias_of(flight, model)
    q = attitude(flight, t)
    ours = rotate_to_inertial(q, fm - fp)
    sp = flight["setpoint"]
    fa = np.stack(
        [np.interp(t, sp.t, np.asarray(sp.fields["residual_force"], float)[:, i]) for i in range(3)], 1
    )
    mass = model.mass or 1.0
    res = {"mass_used": model.mass, "axes": {}}
    for i, ax in enumerate("NED"):
        a, b = ours[:, i], fa[:, i] / mass
        corr = float(np.corrcoef(a, b)[0, 1]) if np.std(a) > 0 and np.std(b) > 0 else float("nan")
        gain = float(np.dot(a, b) / np.dot(a, a)) if np.dot(a, a) > 0 else float("nan")
        res["axes"][ax] = {
            "correlation": corr,
            "gain": gain,
            "rms_ours": float(np.sqrt(np.mean(a * a))),
            "rms_log": float(np.sqrt(np.mean(b * b))),
        }
    return res


# --------------------------------------------------------------------------------------------
# distribution comparison (where nothing can be replayed)
# --------------------------------------------------------------------------------------------
def compare_distributions(
    flights_a: Sequence[Flight],
    flights_b: Sequence[Flight],
    channels: Sequence[str] | None = None,
    phases: Sequence[str] = PHASES,
    nperseg_s: float = 2.0,
) -> list[dict[str, Any]]:
    """Per measured signal (the ``measured`` side of each channel) and phase, set ``a`` against set
    ``b``: ``wasserstein`` (:func:`scipy.stats.wasserstein_distance`, in the signal's unit),
    ``ks`` and ``ks_p`` (:func:`scipy.stats.ks_2samp`; samples are correlated in time, so ``ks_p``
    is optimistic), the means and stds, and the Welch spectra (``freq``, ``psd_a``, ``psd_b``,
    averaged over the phase's runs long enough for one segment of ``nperseg_s`` s)."""
    rows = []
    names = channels or [n for n, c in CHANNELS.items() if not c.needs_model]
    for cname in names:
        ch = CHANNELS[cname]
        pools: dict[str, dict[str, list]] = {"a": {}, "b": {}}
        fs_seen = []
        for key, fl in (("a", flights_a), ("b", flights_b)):
            for f in fl:
                if ch.needs(f) is not None:
                    continue
                t, x = ch.measured(f)
                ph = segment_phases(f, t)
                fs = (len(t) - 1) / (t[-1] - t[0])
                fs_seen.append(fs)
                for p in phases:
                    m = ph.labels == p
                    if m.sum() < 2:
                        continue
                    d = pools[key].setdefault(p, [[], []])
                    d[0].append(x[m][np.isfinite(x[m])])
                    nseg = int(nperseg_s * fs)
                    for a0, a1 in ph.spans(p):
                        seg = x[(t >= a0) & (t <= a1)]
                        if len(seg) >= nseg:
                            fr, pxx = sps.welch(seg - seg.mean(), fs=fs, nperseg=nseg)
                            d[1].append((fr, pxx))
        for p in phases:
            if p not in pools["a"] or p not in pools["b"]:
                continue
            xa = np.concatenate(pools["a"][p][0])
            xb = np.concatenate(pools["b"][p][0])
            if len(xa) < 5 or len(xb) < 5:
                continue
            ks = stats.ks_2samp(xa, xb)
            row: dict[str, Any] = {
                "channel": cname,
                "phase": p,
                "n_a": len(xa),
                "n_b": len(xb),
                "mean_a": float(xa.mean()),
                "mean_b": float(xb.mean()),
                "std_a": float(xa.std()),
                "std_b": float(xb.std()),
                "wasserstein": float(stats.wasserstein_distance(xa, xb)),
                "ks": float(ks.statistic),
                "ks_p": float(ks.pvalue),
            }
            sa, sb = pools["a"][p][1], pools["b"][p][1]
            if sa and sb and len(sa[0][0]) == len(sb[0][0]) and np.allclose(sa[0][0], sb[0][0]):
                row["freq"] = sa[0][0]
                row["psd_a"] = np.mean([s[1] for s in sa if len(s[1]) == len(sa[0][1])], axis=0)
                row["psd_b"] = np.mean([s[1] for s in sb if len(s[1]) == len(sa[0][1])], axis=0)
            rows.append(row)
    return rows
