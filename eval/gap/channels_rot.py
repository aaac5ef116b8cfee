r"""Replay channels of the rotational dynamics: ``moment_x``, ``moment_y``, ``moment_z`` (N m, body FRD).

They tell the candidates that act on the moments (a centre-of-mass offset, added inertia) from
those that act on the force (added mass) and from those that act on both (a weaker rotor), which
the force channels of :mod:`eval.gap.replay` alone cannot.

Measured: the moment the body's rotation needs (Euler's equation about the CoM)
------------------------------------------------------------------------------
::

    M_meas = I dw/dt + w x (I w)

* ``w`` (rad/s, FRD): ``imu.gyro``, else the body rate of the attitude ``q`` (``mocap.q``, else
  ``attitude.q``): ``(0, w) = 2 q^* (x) dq/dt`` (Hamilton product, ``q`` body FRD -> NED).
* ``I``: the principal inertia of the vehicle preset (``VehicleParams.inertia``, diagonal).
* The derivative filter: ``dw/dt`` is the Savitzky-Golay derivative (quadratic, ``window_s`` =
  0.08 s wide, :func:`scipy.signal.savgol_filter`) of ``w``, and ``w`` in ``w x I w`` the same
  filter's smoothed value. Its pass band ends near 10 Hz (a quadratic fit over 0.08 s), so the
  frame modes of the IMU (35-110 Hz) and the rotor lines are left out.
* Delay: an IMU's gyro passes a low-pass before it is logged (PX4's IMU_GYRO_CUTOFF, a
  second-order Butterworth, 30 Hz by default; :mod:`sim.sensors.imu`). Its group delay at low
  frequency, ``sqrt(2) / (2 pi f_c)`` (7.5 ms at 30 Hz), is taken off the gyro's stamps when the
  flight's metadata gives the cut-off (``metadata["sensors"]["imu"]["gyro_cutoff_hz"]`` with
  ``lowpass`` on: the simulator's flights); a real log's filter is not known and no shift is made.

Predicted: the rotors' moment from the log's motor inputs
---------------------------------------------------------
With ``u_k`` the model's input (:attr:`NominalModel.input`) and the calibrated thrust
coefficient ``k_T`` (per unit mass, :func:`eval.gap.replay.fit_nominal`), rotor ``k`` gives the
thrust ``T_k = m k_T r_ge u_k^2`` (``m`` the preset's mass, ``r_ge`` the ground-effect ratio of the
force model) along body ``-z`` at its hub ``r_k`` (``rotor_positions_frd``, about the CoM), and the
aerodynamic torque ``Q_k = kappa T_k``::

    M_pred = sum_k r_k x (0, 0, -T_k) + sum_k s_k (Q_k + J dOmega_k/dt) e_z + (w_y h, -w_x h, 0)
           = sum_k (-T_k r_k,y,  T_k r_k,x,  s_k (kappa T_k + J dOmega_k/dt)) + (w_y h, -w_x h, 0)

* signs: ``s_k = rotor_spin[k]`` (+1 counter-clockwise seen from above, i.e. the rotor's angular
  velocity along body ``-z``); the air's drag torque on the rotor is along ``+s_k e_z`` and the
  motor's reaction on the body the same: a counter-clockwise rotor yaws the body clockwise seen
  from above, ``+z`` FRD (the kernel's ``reaction_torque_core``, ``-s (Q + J dOmega/dt)`` about
  ``+z`` FLU). A front-right rotor (``r_x, r_y > 0``) pushing up rolls left (``M_x < 0``) and
  pitches up (``M_y > 0``).
* ``kappa = Q / T`` (m): the preset rotor's static ratio ``D C_Q0 / C_T0`` with ``(C_T0, C_Q0)``
  from :func:`sim.effects.rotor.static_coefficients` of ``VehicleParams.rotor`` (propeller
  convention ``T = C_T rho n^2 D^4``, ``Q = C_Q rho n^2 D^5``, so ``Q / T = D C_Q / C_T``). The
  Crazyflie preset's blade reproduces Foerster's (2015) torque-to-thrust ratio 0.005964 m.
* ``J`` (kg m^2): the preset's ``motor.rotor_inertia``; the spin-up term ``J dOmega_k/dt`` and the
  rotors' angular momentum ``h = J sum_k s_k Omega_k`` (its gyroscopic moment ``-w x (h (-e_z))``,
  the kernel's ``gx, gy``) need the rotor speed and are kept only when the input is ``esc.rpm``.
* Rotor order: ``k`` is the simulator's rotor index (the preset's ``rotor_positions_frd[k]``,
  ``rotor_spin[k]``); the log's ``esc`` column that drives it is
  :func:`eval.gap.rotors.rotor_map`'s ``columns[k]`` (:func:`rotor_columns`: a Crazyflie log's
  columns ``m1..m4`` sit front-right, rear-right, rear-left, front-left, so simulator rotors
  0..3 are its columns ``m1, m3, m4, m2``). Every per-rotor quantity here (thrusts, rotor speeds,
  rotor angles) is reordered so, and a candidate's rotor ``k`` is reported by the log's label of
  that column.
* The prediction is smoothed with the same Savitzky-Golay window (order 2, no derivative) as the
  measurement, so both sides see the same band.
* Left out (second order in hover and slow flight): the rotors' in-plane H-forces times the hub
  height, the parasitic drag's moment, the rotor's motor lag when the input is a command (the
  thrust follows ``esc.command`` with the motor's time constant: prefer ``esc.rpm``; the channel
  says which input it used through the model).

Trims: ``trim_roll``, ``trim_pitch``, ``trim_yaw`` (1), where the moments cannot be formed
----------------------------------------------------------------------------------------------
The attitude and yaw loops' integrators trim the motor inputs until the moments balance; on a
flight whose moment channels cannot be replayed (no full attitude: CrazyPAD's Crazyflie logs)
that trim, seen in the motor shares ``s_i = u_i / sum_j u_j`` (``motor_share_m<j>``'s
measurement and nominal), is the rotational signature of a per-rotor change
(:mod:`eval.gap.candidates.rotor_thrust_loss`, signature B). The three channels are the shares'
moment patterns, in the simulator's rotor order with the preset's geometry (FRD):

    trim_roll = sum_i s_i (-r_i,y) / mean |r_y|,   trim_pitch = sum_i s_i r_i,x / mean |r_x|,
    trim_yaw = sum_i s_i spin_i

(on an X quad each is the two shares on one side less the two on the other; the shares sum to
1, so the three carry all that the four shares do). Measured and nominal alike: the nominal
shares' trims (:func:`eval.gap.replay.nominal_shares`, per airframe where the model has them).
The patterns separate what moves them: a centre of mass off the centre (a battery seated
differently) moves roll and pitch only (:mod:`eval.gap.candidates.com_offset`, signature B),
the rotors' torques move the yaw, and a rotor's thrust per input moves roll, pitch and, through
the yaw balance, yaw (:mod:`eval.gap.candidates.rotor_thrust_loss`), so the candidates are
compared on the same three channels and the localisation says which trim departs. On
CrazyPAD's normal flights, per airframe (:attr:`eval.gap.replay.NominalModel.motor_share_by_airframe`),
the flight means of the three spread by 0.020, 0.009, 0.012 (E8: roll, pitch, yaw) and 0.005,
0.010, 0.007 (E9), the roll and pitch in clusters by session; the cut flights' yaw trims lie
0.02-0.07 above their airframe's nominal. Where the moment
and force channels exist they carry the same trim, and these channels are not replayed.

Valid samples: airborne only (phase != ``floor``: the floor's contact moments are not modelled).
The inertia and the rotor geometry are the preset's that the flight's metadata names
(:func:`flight_vehicle`: ``metadata["vehicle_preset"]``, else the simulator's
``metadata["vehicle"]["preset"]``); a flight that names none skips the channels.

Rotor lines: ``rotor_line_m1..4``, ``rotor_line_yaw_m1..4`` (the once-per-revolution rotating force)
-----------------------------------------------------------------------------------------------------
Order tracking on each rotor's angle ``phi_k = integral Omega_k dt`` (trapezoid on ``esc.rpm``):
over windows of 1 s (half overlapping, airborne, every rotor above 100 rad/s), with the window's
mean removed,

* ``Z+-_k = mean((a_x +- i a_y) e^{i s_k phi_k})`` (``imu.accel`` FRD): the co- and
  counter-rotating parts of the accelerometer's line at rotor ``k``'s frequency (a rotating force
  ``F_x + i F_y = F e^{-i s_k phi_k}`` of the rotor's sense is in ``Z+``);
* ``W_k = 2 mean(w_z e^{i s_k phi_k})``: the complex amplitude of the yaw-rate line;
* ``rotor_line_m<k> = |Z+|^2 - |Z-|^2`` ((m/s^2)^2) and ``rotor_line_yaw_m<k> = Re(Z+ conj(W)
  e^{-i theta_k})`` ((m/s^2)(rad/s)), ``theta_k = arg(alpha_k conj(gamma_k))``
  (:func:`line_coefficients`).

Predicted: 0. A vibration line that is not circular (independent phases on x and y, as the IMU
model's ``imu_vibration`` lines) has equal co- and counter-rotating power in expectation, and no
fixed phase against the yaw-rate line. The demodulation on the sampled angle works whether or not
the line lies above the output Nyquist frequency (the Crazyflie's ~205 Hz rotors on a 400 Hz IMU
land at ~195 Hz; the same samples are demodulated). :func:`imu_line_gain` gives the amplitude a
line keeps through the IMU chain (PX4's 30 Hz low-pass at 2 kHz and the mean decimation: 0.018
at 177 Hz, 0.011 at 205 Hz). The candidate :mod:`eval.gap.candidates.rotor_imbalance` gives the
signature of an unbalance in these channels.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from scipy import signal as sps

from flightlog import Flight

from .phases import segment_phases
from .replay import (
    CHANNELS,
    Channel,
    NominalModel,
    _ground_ratio,
    _has,
    _input_values,
    _needs_force,
    attitude,
    register_channel,
)

__all__ = [
    "MOMENT_CHANNELS",
    "TRIM_CHANNELS",
    "RotorGeometry",
    "measured_moment",
    "predicted_moment",
    "rotor_geometry",
    "rotor_columns",
    "rotor_thrusts",
    "in_rotor_order",
    "savgol",
    "flight_vehicle",
    "imu_metadata",
]

MOMENT_CHANNELS = ("moment_x", "moment_y", "moment_z")
WINDOW_S = 0.08


class RotorGeometry:
    """What the moment channels take from a vehicle preset (module docstring)."""

    def __init__(self, vehicle: Any):
        from sim.effects.rotor import static_coefficients

        self.name = getattr(vehicle, "preset", None)
        self.mass = float(vehicle.mass)
        self.inertia = np.asarray(vehicle.inertia, float)
        self.positions = np.asarray(vehicle.rotor_positions_frd, float)
        self.spin = np.asarray(vehicle.rotor_spin, float)
        ct0, cq0 = static_coefficients(vehicle.rotor)
        self.c_t0, self.c_q0 = float(ct0), float(cq0)
        self.torque_ratio = 2.0 * float(vehicle.rotor.radius) * self.c_q0 / self.c_t0  # kappa, m
        self.rotor_inertia = float(vehicle.motor.rotor_inertia)
        self.vehicle = vehicle


@lru_cache(maxsize=16)
def rotor_geometry(name: str | None) -> RotorGeometry:
    """:class:`RotorGeometry` of the preset ``name`` (the paper's vehicle for None)."""
    from sim.vehicle import load_vehicle

    return RotorGeometry(load_vehicle(name) if name else load_vehicle())


def savgol(t: np.ndarray, x: np.ndarray, deriv: int = 0, window_s: float = WINDOW_S) -> np.ndarray:
    """Savitzky-Golay (order 2) smoothing or derivative of ``x`` on the near-uniform clock ``t``."""
    dt = float(np.median(np.diff(t)))
    n = max(5, int(round(window_s / dt)) | 1)
    if len(t) <= n:
        return np.gradient(x, t, axis=0) if deriv else x.copy()
    return sps.savgol_filter(x, n, 2, deriv=deriv, delta=dt, axis=0)


def imu_metadata(flight: Flight) -> dict | None:
    """The simulator's IMU parameters of a flight (``metadata["sensors"]["sensors"]["imu"]``,
    :class:`sim.sensors.imu.ImuParams` as a dict), or None (a real log)."""
    md = flight.metadata if isinstance(flight.metadata, dict) else {}
    s = md.get("sensors")
    if isinstance(s, dict) and isinstance(s.get("sensors"), dict):
        s = s["sensors"]
    imu = s.get("imu") if isinstance(s, dict) else None
    return imu if isinstance(imu, dict) and "gyro_cutoff_hz" in imu else None


def _gyro_delay(flight: Flight) -> float:
    """The low-pass group delay ``sqrt(2) / (2 pi f_c)`` of the gyro when the metadata gives it."""
    imu = imu_metadata(flight)
    if imu is None or not imu.get("lowpass", True):
        return 0.0
    fc = float(imu["gyro_cutoff_hz"])
    return float(np.sqrt(2.0) / (2.0 * np.pi * fc)) if fc > 0 else 0.0


def body_rate(flight: Flight) -> tuple[np.ndarray, np.ndarray, str] | None:
    """``(t, w (n, 3) FRD rad/s, source)``: ``imu.gyro`` (delay-corrected stamps), else the rate of
    the attitude quaternions (module docstring); None when neither."""
    if _has(flight, "imu.gyro"):
        imu = flight["imu"]
        return imu.t - _gyro_delay(flight), np.asarray(imu.fields["gyro"], float), "imu.gyro"
    for s in ("mocap", "attitude"):
        if s in flight and "q" in flight[s].fields and len(flight[s].t) > 5:
            st = flight[s]
            q = attitude(flight, st.t)  # continuous, normalised
            dq = savgol(st.t, q, deriv=1)
            w = 2.0 * _quat_mul(_quat_conj(q), dq)[:, 1:]
            return st.t, w, f"{s}.q derivative"
    return None


def _quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=1,
    )


def _geometry(model: NominalModel | None) -> RotorGeometry:
    return rotor_geometry(model.vehicle if model is not None else None)


# small memos (the three axis channels share one evaluation); an entry holds its flight and model
# so that a recycled id() never returns another flight's values
_MEAS_CACHE: dict[tuple, tuple] = {}
_PRED_CACHE: dict[tuple, tuple] = {}


def measured_moment(flight: Flight, vehicle: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(t, I dw/dt + w x I w)`` (n, 3) FRD N m on the body-rate clock (module docstring)."""
    key = (id(flight), vehicle)
    hit = _MEAS_CACHE.get(key)
    if hit is not None and hit[0] is flight:
        return hit[1]
    br = body_rate(flight)
    if br is None:
        raise ValueError("measured_moment: no imu.gyro and no attitude quaternions")
    t, w, _ = br
    g = rotor_geometry(vehicle)
    ws = savgol(t, w)
    wd = savgol(t, w, deriv=1)
    inertia = g.inertia[None, :]
    out = (t, inertia * wd + np.cross(ws, inertia * ws))
    if len(_MEAS_CACHE) > 8:
        _MEAS_CACHE.clear()
    _MEAS_CACHE[key] = (flight, out)
    return out


def rotor_columns(flight: Flight, vehicle: Any = None) -> list[int]:
    """``columns[k]``: the ``esc`` column that drives simulator rotor ``k``
    (:func:`eval.gap.rotors.rotor_map`; ``vehicle`` a preset name, a :class:`RotorGeometry` or the
    preset's parameters, default the flight's own preset :func:`flight_vehicle`)."""
    from .rotors import rotor_map

    if isinstance(vehicle, RotorGeometry):
        vehicle = vehicle.vehicle
    elif vehicle is None or isinstance(vehicle, str):
        vehicle = rotor_geometry(vehicle or flight_vehicle(flight)).vehicle
    return list(rotor_map(flight, vehicle).columns)


def in_rotor_order(flight: Flight, u: np.ndarray, vehicle: Any = None) -> np.ndarray:
    """Per-column values ``u`` (n, K) of the ``esc`` stream reordered so that column ``k`` is
    simulator rotor ``k`` (:func:`rotor_columns`); unchanged when the log has other than four."""
    if u.shape[1] != 4:
        return u
    cols = rotor_columns(flight, vehicle)
    return u if cols == [0, 1, 2, 3] else u[:, cols]


def rotor_thrusts(flight: Flight, model: NominalModel, t: np.ndarray, phases=None) -> np.ndarray:
    """The nominal rotor thrusts ``T_k = m k_T r_ge u_k^2`` (n, 4) N on ``t``, in the simulator's
    rotor order (column ``k`` is simulator rotor ``k``, whatever the log's column order:
    :func:`rotor_columns`), so that the preset's geometry ``rotor_positions_frd[k]``,
    ``rotor_spin[k]`` applies to it."""
    g = _geometry(model)
    mass = model.mass if model.mass else g.mass
    u = in_rotor_order(flight, _input_values(flight, model.input, t), g)
    r = _ground_ratio(flight, model, t, phases)
    return mass * model.thrust_coefficient * r[:, None] * u * u


def predicted_moment(flight: Flight, model: NominalModel, t: np.ndarray) -> np.ndarray:
    """``M_pred`` (n, 3) FRD N m on ``t``, smoothed as the measurement (module docstring)."""
    key = (id(flight), id(model), len(t), float(t[0]), float(t[-1]))
    hit = _PRED_CACHE.get(key)
    if hit is not None and hit[0] is flight and hit[1] is model:
        return hit[2]
    g = _geometry(model)
    thrust = rotor_thrusts(flight, model, t)
    p = g.positions
    m = np.zeros((len(t), 3))
    m[:, 0] = -(thrust * p[None, :, 1]).sum(axis=1)
    m[:, 1] = (thrust * p[None, :, 0]).sum(axis=1)
    m[:, 2] = (g.spin[None, :] * g.torque_ratio * thrust).sum(axis=1)
    if model.input == "esc.rpm":
        om = in_rotor_order(flight, _input_values(flight, "esc.rpm", t), g)  # rad/s, rotor order
        m[:, 2] += g.rotor_inertia * (g.spin[None, :] * savgol(t, om, deriv=1)).sum(axis=1)
        h = g.rotor_inertia * (g.spin[None, :] * om).sum(axis=1)
        br = body_rate(flight)
        if br is not None:
            w = np.stack([np.interp(t, br[0], br[1][:, j]) for j in range(3)], axis=1)
            m[:, 0] += w[:, 1] * h
            m[:, 1] -= w[:, 0] * h
    out = savgol(t, m)
    if len(_PRED_CACHE) > 16:
        _PRED_CACHE.clear()
    _PRED_CACHE[key] = (flight, model, out)
    return out


def _needs(flight: Flight) -> str | None:
    from .phases import motor_input

    if motor_input(flight) is None:
        return "no motor stream (esc.command/rpm/pwm)"
    if body_rate(flight) is None:
        return "no body rate (imu.gyro, mocap.q or attitude.q)"
    if len(motor_input(flight)[2][0]) != 4:
        return "the moment model needs four rotors"
    if flight_vehicle(flight) is None:
        return "vehicle preset unknown (metadata 'vehicle_preset'): the inertia is the preset's"
    return None


def _airborne(flight: Flight, t: np.ndarray) -> np.ndarray:
    return segment_phases(flight, t).labels != "floor"


def _moment_channel(axis: int) -> Channel:
    def measured(flight: Flight) -> tuple[np.ndarray, np.ndarray]:
        # the inertia is the preset's: the model is not passed to ``measured``, so the flight's
        # metadata names the preset (flight_vehicle)
        t, m = measured_moment(flight, flight_vehicle(flight))
        return t, m[:, axis]

    def predicted(flight: Flight, model: NominalModel | None, t: np.ndarray) -> np.ndarray:
        return predicted_moment(flight, model, t)[:, axis]

    return Channel(
        MOMENT_CHANNELS[axis],
        "N m",
        measured,
        predicted,
        _needs,
        valid=_airborne,
        description=f"moment {'xyz'[axis]} FRD: I dw/dt + w x Iw against the rotors' moment",
    )


def flight_vehicle(flight: Flight) -> str | None:
    """The vehicle preset of a flight: ``metadata["vehicle_preset"]`` (set by the gap diagnosis
    for real logs), else the simulator's ``metadata["vehicle"]["preset"]``, else None."""
    md = flight.metadata if isinstance(flight.metadata, dict) else {}
    name = md.get("vehicle_preset")
    if isinstance(name, str):
        return name
    v = md.get("vehicle")
    if isinstance(v, dict) and isinstance(v.get("preset"), str):
        return v["preset"]
    if isinstance(v, str):
        return v
    return None


for _i in range(3):
    register_channel(_moment_channel(_i))


# --------------------------------------------------------------------------------------------
# trims: the attitude loop's roll, pitch and yaw trim in the motor shares, where the moments
# cannot be replayed
# --------------------------------------------------------------------------------------------
#: ``trim_roll``, ``trim_pitch``, ``trim_yaw`` (module docstring, "Trims")
TRIM_CHANNELS = ("trim_roll", "trim_pitch", "trim_yaw")


def trim_patterns(geometry: RotorGeometry) -> np.ndarray:
    """``C`` (3, 4), simulator rotor order: the rows are the roll, pitch and yaw patterns
    ``-r_y / mean |r_y|``, ``r_x / mean |r_x|`` and the spin ``s`` (FRD; module docstring)."""
    p = geometry.positions
    return np.stack(
        [
            -p[:, 1] / np.mean(np.abs(p[:, 1])),
            p[:, 0] / np.mean(np.abs(p[:, 0])),
            geometry.spin.astype(float),
        ]
    )


def trims(flight: Flight, shares: np.ndarray, vehicle: Any = None) -> np.ndarray:
    """The trims (n, 3) of motor shares ``shares`` (n, 4) in the log's column order."""
    g = rotor_geometry(vehicle or flight_vehicle(flight))
    return shares[:, rotor_columns(flight, g)] @ trim_patterns(g).T


def _trim_channel(axis: int) -> Channel:
    """One of ``trim_roll``, ``trim_pitch``, ``trim_yaw`` (module docstring, "Trims")."""
    bases = [CHANNELS[f"motor_share_m{j + 1}"] for j in range(4)]

    def needs(flight: Flight) -> str | None:
        r = bases[0].needs(flight)
        if r is not None:
            return r
        from .phases import motor_input

        if motor_input(flight)[2].shape[1] != 4:
            return "the trims need four rotors"
        if flight_vehicle(flight) is None:
            return "vehicle preset unknown (metadata 'vehicle_preset'): the trims take its geometry"
        if _needs(flight) is None and _needs_force(flight) is None:
            return "the moment and force channels replay this flight (they carry the trim)"
        return None

    def measured(flight: Flight) -> tuple[np.ndarray, np.ndarray]:
        cols = [b.measured(flight) for b in bases]
        return cols[0][0], trims(flight, np.stack([c[1] for c in cols], axis=1))[:, axis]

    def predicted(flight: Flight, model: NominalModel | None, t: np.ndarray) -> np.ndarray:
        sh = np.stack([b.predicted(flight, model, t) for b in bases], axis=1)
        return trims(flight, sh)[:, axis]

    return Channel(
        TRIM_CHANNELS[axis],
        "1",
        measured,
        predicted,
        needs,
        needs_model=False,
        valid=_airborne,
        description=f"the {('roll', 'pitch', 'yaw')[axis]} trim in the motor shares, where the "
        "moments cannot be replayed",
    )


for _j in range(3):
    register_channel(_trim_channel(_j))


# --------------------------------------------------------------------------------------------
# rotor lines: the once-per-revolution rotating force of each rotor, order-tracked
# --------------------------------------------------------------------------------------------
#: the channels ``rotor_line_m1 .. m4`` (rotor ``k`` = simulator index ``k - 1``)
LINE_CHANNELS = tuple(f"rotor_line_m{k + 1}" for k in range(4))
LINE_WINDOW_S = 1.0
LINE_MIN_SPEED = 100.0  # rad/s: below it (idle, stopped) a window is not valid


def rotor_angles(flight: Flight) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(t, phi (n, 4), omega (n, 4))``: each rotor's angle ``phi_k = integral Omega_k dt``
    (trapezoid on the ``esc.rpm`` clock, rad, up to a constant) and speed (rad/s), column ``k``
    the simulator's rotor ``k`` (:func:`rotor_columns`); None without ``esc.rpm``."""
    if not _has(flight, "esc.rpm"):
        return None
    esc = flight["esc"]
    om = np.asarray(esc.fields["rpm"], float).reshape(len(esc.t), -1) * (2.0 * np.pi / 60.0)
    om = in_rotor_order(flight, om)  # column k: simulator rotor k (rotor_columns)
    dt = np.diff(esc.t)[:, None]
    phi = np.concatenate([np.zeros((1, om.shape[1])), np.cumsum(0.5 * (om[1:] + om[:-1]) * dt, axis=0)])
    return esc.t, phi, om


def _imu_chain(flight: Flight, sensor: str = "accel") -> tuple[float, float, int, float | None, bool]:
    """``(output rate, cut-off, oversample, truth rate, lowpass)`` of the flight's IMU chain for
    ``sensor`` (``accel`` or ``gyro``): the simulator's metadata, else
    :class:`sim.sensors.imu.ImuParams` defaults (PX4's 30 Hz IMU_ACCEL_CUTOFF / IMU_GYRO_CUTOFF,
    2 kHz internal clock) with the log's own output rate."""
    from sim.sensors.imu import ImuParams

    imu = imu_metadata(flight)
    d = ImuParams()
    key = f"{sensor}_cutoff_hz"
    t = flight["imu"].t
    fs_log = (len(t) - 1) / (t[-1] - t[0])
    if imu is None:
        return fs_log, getattr(d, key), d.oversample, None, d.lowpass
    rate = float(imu.get("clock", {}).get("rate_hz", fs_log))
    md = flight.metadata
    truth = md.get("truth_rate_hz") if isinstance(md, dict) else None
    return (
        rate,
        float(imu.get(key, getattr(d, key))),
        int(imu.get("oversample", d.oversample)),
        float(truth) if truth else None,
        bool(imu.get("lowpass", True)),
    )


@lru_cache(maxsize=32)
def _line_gain_table(rate: float, cutoff: float, oversample: int, truth_rate: float | None, lowpass: bool):
    """``(f, |G(f)|)``: the amplitude an accelerometer line of frequency ``f`` keeps through the
    IMU chain (module section "rotor lines"), evaluated by passing complex lines through the
    chain: sampled at the truth rate and linearly interpolated onto the internal clock (as the
    simulator's sensor engine does), the second-order Butterworth low-pass, the mean over each
    output sample's ``oversample`` internal samples; then demodulated at the output stamps (so a
    line above the output Nyquist frequency is measured where it folds)."""
    f_int = rate * oversample
    n_out = int(rate * 2.0)
    t_int = np.arange(n_out * oversample) / f_int
    sos = sps.butter(2, cutoff, btype="low", fs=f_int, output="sos") if lowpass else None
    freqs = np.arange(2.0, 0.5 * f_int, 2.0)
    gains = np.empty(len(freqs))
    for i, f in enumerate(freqs):
        if truth_rate:
            tt = np.arange(0.0, t_int[-1] + 2.0 / truth_rate, 1.0 / truth_rate)
            line = np.interp(t_int, tt, np.cos(2 * np.pi * f * tt)) + 1j * np.interp(
                t_int, tt, np.sin(2 * np.pi * f * tt)
            )
        else:
            line = np.exp(2j * np.pi * f * t_int)
        y = sps.sosfilt(sos, line) if sos is not None else line
        y = y.reshape(n_out, oversample).mean(axis=1)
        t_out = t_int.reshape(n_out, oversample)[:, -1]
        keep = slice(n_out // 2, None)  # after the filter's start
        gains[i] = abs(np.mean(y[keep] * np.exp(-2j * np.pi * f * t_out[keep])))
    return freqs, gains


def imu_line_gain(flight: Flight, f_hz: np.ndarray, sensor: str = "accel") -> np.ndarray:
    """:func:`_line_gain_table` of the flight's IMU chain (``accel`` or ``gyro``) at ``f_hz``."""
    freqs, gains = _line_gain_table(*_imu_chain(flight, sensor))
    return np.interp(np.abs(f_hz), freqs, gains, right=0.0)


def imu_site(flight: Flight, vehicle: str | None) -> np.ndarray:
    """The accelerometer's position from the CoM (FRD, m): the simulator's IMU ``site_frd_m``
    (with its lever arm on), else the preset's ``imu_position_frd``."""
    imu = imu_metadata(flight)
    if imu is not None:
        return (
            np.asarray(imu.get("site_frd_m", (0.0, 0.0, 0.0)), float)
            if imu.get("lever_arm", True)
            else np.zeros(3)
        )
    return np.asarray(rotor_geometry(vehicle).vehicle.imu_position_frd, float)


_LINE_CACHE: dict[tuple, tuple] = {}


def rotor_lines(flight: Flight, window_s: float = LINE_WINDOW_S) -> dict[str, np.ndarray]:
    """The order-tracked rotary line of each rotor in the accelerometer (module section):
    ``t`` (window centres), ``stat`` (n, 4) ``|Z+|^2 - |Z-|^2`` (m/s^2)^2, ``zp``/``zm`` (n, 4)
    complex, ``omega2`` (n, 4) the window mean of ``Omega_k^2``, ``valid`` (n, 4)."""
    key = (id(flight), window_s)
    hit = _LINE_CACHE.get(key)
    if hit is not None and hit[0] is flight:
        return hit[1]
    imu = flight["imu"]
    t = imu.t
    acc = np.asarray(imu.fields["accel"], float)
    gz = np.asarray(imu.fields["gyro"], float)[:, 2] if "gyro" in imu.fields else np.zeros(len(t))
    te, phi_e, om_e = rotor_angles(flight)
    spin = rotor_geometry(flight_vehicle(flight)).spin
    n = max(8, int(round(window_s * (len(t) - 1) / (t[-1] - t[0]))))
    hop = n // 2
    starts = np.arange(0, len(t) - n + 1, hop)
    c = acc[:, 0] + 1j * acc[:, 1]
    air = segment_phases(flight, t).labels != "floor"
    out_t = t[starts + n // 2]
    stat = np.zeros((len(starts), 4))
    zp = np.zeros((len(starts), 4), complex)
    zm = np.zeros((len(starts), 4), complex)
    wz = np.zeros((len(starts), 4), complex)
    om2 = np.zeros((len(starts), 4))
    omm = np.zeros((len(starts), 4))
    coh = np.zeros((len(starts), 4, 4))
    valid = np.zeros((len(starts), 4), bool)
    phis = np.stack([np.interp(t, te, phi_e[:, k]) for k in range(4)], axis=1)
    for k in range(4):
        om = np.interp(t, te, om_e[:, k])
        rot = np.exp(1j * spin[k] * phis[:, k])
        for i, s in enumerate(starts):
            sl = slice(s, s + n)
            cw = c[sl] - c[sl].mean()
            zp[i, k] = np.mean(cw * rot[sl])
            zm[i, k] = np.mean(np.conj(cw) * rot[sl])
            wz[i, k] = 2.0 * np.mean((gz[sl] - gz[sl].mean()) * rot[sl])
            om2[i, k] = np.mean(om[sl] ** 2)
            omm[i, k] = np.mean(om[sl])
            valid[i, k] = bool(air[sl].all()) and float(om[sl].min()) > LINE_MIN_SPEED
            for j in range(4):
                coh[i, k, j] = abs(np.mean(np.exp(1j * (phis[sl, k] - phis[sl, j])))) ** 2
    stat = np.abs(zp) ** 2 - np.abs(zm) ** 2
    res = {
        "t": out_t, "stat": stat, "zp": zp, "zm": zm, "wz": wz, "omega2": om2, "omega": omm,
        "coherence": coh, "valid": valid,
    }  # fmt: skip
    if len(_LINE_CACHE) > 8:
        _LINE_CACHE.clear()
    _LINE_CACHE[key] = (flight, res)
    return res


def line_response(flight: Flight, vehicle: str | None, rotor: int) -> tuple[float, float]:
    """``(|alpha|^2, |beta|^2)`` per (N)^2 of a rotating in-plane force at rotor ``rotor``'s hub
    seen by the accelerometer: ``a = F / m + (I^-1 (r_k x F)) x r_imu`` written as
    ``a_x + i a_y = alpha c + beta conj(c)`` with ``c = F_x + i F_y`` (module section)."""
    g = rotor_geometry(vehicle)
    r_k = g.positions[rotor]
    r_i = imu_site(flight, vehicle)
    cols = []
    for e in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        a = e / g.mass + np.cross(np.cross(r_k, e) / g.inertia, r_i)
        cols.append(a[:2])
    m = np.stack(cols, axis=1)  # (2, 2): rows a_x, a_y; columns F_x, F_y
    alpha = 0.5 * (m[0, 0] + m[1, 1]) + 0.5j * (m[1, 0] - m[0, 1])
    beta = 0.5 * (m[0, 0] - m[1, 1]) + 0.5j * (m[1, 0] + m[0, 1])
    return float(abs(alpha) ** 2), float(abs(beta) ** 2)


def line_coefficients(flight: Flight, vehicle: str | None, rotor: int) -> tuple[complex, complex]:
    """``(alpha_k, gamma_k)``: with ``c = c_0 e^{-i s_k phi_k}`` the rotating force of rotor
    ``k`` (FRD ``F_x + i F_y``), the accelerometer's co-rotating line is ``alpha_k c`` and the
    yaw-rate line ``omega_z = Re(gamma_k Omega_k^-1 c)`` with ``gamma_k = conj(r_k) / (s_k I_z)``
    (``r_k = r_x + i r_y`` the hub; from ``dw_z/dt = (r_x F_y - r_y F_x) / I_z``)."""
    g = rotor_geometry(vehicle)
    r_k = g.positions[rotor]
    r_i = imu_site(flight, vehicle)
    cols = []
    for e in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        a = e / g.mass + np.cross(np.cross(r_k, e) / g.inertia, r_i)
        cols.append(a[:2])
    m = np.stack(cols, axis=1)
    alpha = 0.5 * (m[0, 0] + m[1, 1]) + 0.5j * (m[1, 0] - m[0, 1])
    gamma = complex(r_k[0], -r_k[1]) / (g.spin[rotor] * g.inertia[2])
    return complex(alpha), gamma


def cross_phase(flight: Flight, vehicle: str | None, rotor: int) -> complex:
    """``e^{-i theta_k}``, ``theta_k = arg(alpha_k conj(gamma_k))``: the phase that turns rotor
    ``k``'s own accelerometer x yaw-rate cross line real and positive."""
    a, g = line_coefficients(flight, vehicle, rotor)
    z = a * np.conj(g)
    return complex(np.conj(z) / abs(z))


def _line_channel(k: int) -> Channel:
    def needs(flight: Flight) -> str | None:
        if not _has(flight, "imu.accel"):
            return "no imu.accel"
        if not _has(flight, "esc.rpm"):
            return "no esc.rpm: the rotor angle cannot be tracked"
        if np.asarray(flight["esc"].fields["rpm"]).reshape(len(flight["esc"].t), -1).shape[1] <= k:
            return f"the log has fewer than {k + 1} rotors"
        if flight_vehicle(flight) is None:
            return "vehicle preset unknown (metadata 'vehicle_preset'): the spin senses are the preset's"
        return None

    def measured(flight: Flight) -> tuple[np.ndarray, np.ndarray]:
        r = rotor_lines(flight)
        return r["t"], np.where(r["valid"][:, k], r["stat"][:, k], np.nan)

    return Channel(
        LINE_CHANNELS[k],
        "(m/s^2)^2",
        measured,
        lambda f, m, t: np.zeros(len(t)),
        needs,
        needs_model=False,
        description=f"rotor {k + 1}'s once-per-revolution rotary line in the accelerometer (order-tracked)",
    )


def _cross_channel(k: int) -> Channel:
    line = _line_channel(k)

    def needs(flight: Flight) -> str | None:
        return line.needs(flight) or (None if _has(flight, "imu.gyro") else "no imu.gyro")

    def measured(flight: Flight) -> tuple[np.ndarray, np.ndarray]:
        r = rotor_lines(flight)
        ph = cross_phase(flight, flight_vehicle(flight), k)
        x = np.real(r["zp"][:, k] * np.conj(r["wz"][:, k]) * ph)
        return r["t"], np.where(r["valid"][:, k], x, np.nan)

    return Channel(
        CROSS_CHANNELS[k],
        "(m/s^2)(rad/s)",
        measured,
        lambda f, m, t: np.zeros(len(t)),
        needs,
        needs_model=False,
        description=f"rotor {k + 1}'s accelerometer line x yaw-rate line, on the rotor's own phase",
    )


CROSS_CHANNELS = tuple(f"rotor_line_yaw_m{k + 1}" for k in range(4))


def line_needs(flight: Flight) -> str | None:
    """Why a flight cannot give the rotor-line channels (None when it can)."""
    return _cross_channel(0).needs(flight)


for _k in range(4):
    register_channel(_line_channel(_k))
for _k in range(4):
    register_channel(_cross_channel(_k))
