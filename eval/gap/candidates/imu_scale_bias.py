r"""Candidate ``imu_scale_bias``: fixed accelerometer biases and gyro scale factors and biases.

The simulator's effect (:mod:`sim.sensors.imu_scale_bias`) maps the IMU's output to
``a' = (1 + k_a) a + b_a`` and ``w' = (1 + k_g) w + b_g`` per body axis (FRD), so the replayed
channels of the IMU change by

    ``imu_kinematic_i``:      delta = (1 - w_i) b_a,i            (k_a = 0, below)
    ``specific_force_i``:     delta = (1 - w_i) b_a,i
    ``specific_force_norm``:  delta = (1 - w) b_a . f / |f|   (first order in b_a)
    ``gyro_kinematic_i``:     delta = k_g,i w_i + (1 - v_i) b_g,i

with ``w_i`` (``v_i``) the share of a constant bias the replay's at-rest calibration of the
accelerometer (gyro) channels absorbs (:func:`eval.gap.replay.at_rest_weight`,
:func:`eval.gap.replay.at_rest_gyro_weight`; 0 for a flight without a floor segment or a model
with ``accel_bias_at_rest = False``, near 1 where biases differ between power-ups: a constant
bias of one power-up cannot be told from its turn-on bias, and only the scale factors are seen),
``w`` the body rate of the mocap attitude (the channel's own prediction,
:func:`eval.gap.channels_sensor.gyro_kinematic`, smoothed: below) and ``f`` the specific force
the channel predicts (mocap kinematics, else the force model, else ``(0, 0, -1)``: a multirotor's
thrust axis).
The true value is taken from the prediction, not the measurement: the measurement carries the
channel's noise and vibration, which a regressor must not (it would pull the fitted scale
towards ``var(noise) / var(signal)``). For the same reason the body rate the gyro scale
multiplies is the mocap rate smoothed over 0.5 s (:data:`RATE_WINDOW_S`): the channel's own
prediction differentiates the mocap attitude over 0.1 s, whose noise (0.1 deg of attitude noise:
about 0.016 rad/s) is 5-8 % of the variance of the gentle manual flights' roll and pitch rates
(0.05-0.1 rad/s rms) and pulled a fitted 2.5 % scale to 1 %; the rates a pilot flies lie below
2 Hz, where the smoothing passes them. Linear in the parameters.

Why no accelerometer scale factors: in flight a multirotor's specific force stays within a few
per cent of ``(0, 0, -g)`` in the body frame (``x``, ``y`` a few tenths of m/s^2, ``z`` within
``g`` +-0.5 m/s^2 in the simulator's manual flights), so a scale error ``k_a,z`` is a bias
``-g k_a,z`` to within the noise, and ``k_a,x``, ``k_a,y`` multiply almost nothing. They are told
apart only by a calibration in several orientations on the ground; the candidate fits the biases,
which absorb a ``z`` scale error as ``-g k_a,z`` (``sim_config`` flies ``accel_scale = 0``).

Ranges: ICM-20689 datasheet sensitivity tolerance +-3 % and zero-g offset +-50 mg (0.5 m/s^2)
before calibration; bounds +-1 m/s^2, +-0.1 rad/s, +-10 % scale. Selftest ranges as
:class:`sim.sensors.imu_scale_bias.ImuScaleBiasParams` documents them (bias up to 0.3 m/s^2,
scale up to 5 %, gyro bias up to 0.02 rad/s), their non-nominal upper part. Note for a diagnosis:
the IMU model's own turn-on biases (``accel_turn_on_sigma`` 0.196 m/s^2, ``gyro_turn_on_sigma``
0.0087 rad/s) and scale errors (0.5 %) of a simulated unit are of the same order; only reference
flights of the same unit tell them from this effect.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from flightlog import Flight

from ..channels_sensor import GYRO_CHANNELS, _cached, _has_mocap_pose, _tkey
from ..replay import CHANNELS, IMU_KINEMATIC_CHANNELS, _has, at_rest_gyro_weight, at_rest_weight
from .base import Candidate, ParamSpec, register_candidate

AXES = "xyz"
ACCEL_FAMILIES = (IMU_KINEMATIC_CHANNELS, ("specific_force_x", "specific_force_y", "specific_force_z"))

PARAMS = (
    *(ParamSpec(f"accel_bias_{a}", "m/s^2", -1.0, 1.0, (0.1, 0.3)) for a in AXES),
    *(ParamSpec(f"gyro_scale_{a}", "1", -0.1, 0.1, (0.02, 0.05)) for a in AXES),
    *(ParamSpec(f"gyro_bias_{a}", "rad/s", -0.1, 0.1, (0.005, 0.02)) for a in AXES),
)
CHANNEL_NAMES = (*(c for fam in ACCEL_FAMILIES for c in fam), "specific_force_norm", *GYRO_CHANNELS)


def _vec(theta: Mapping[str, float], prefix: str) -> np.ndarray:
    return np.array([float(theta.get(f"{prefix}_{a}", 0.0)) for a in AXES])


def _needs(flight: Flight) -> str | None:
    """A replayed channel of the IMU: the accelerometer's (against mocap kinematics or the force
    model) or the gyro's (against the mocap attitude)."""
    if not (_has(flight, "imu.accel") or _has(flight, "imu.gyro")):
        return "no imu.accel or imu.gyro"
    for c in CHANNEL_NAMES:
        ch = CHANNELS.get(c)
        if ch is not None and ch.needs(flight) is None:
            if c.startswith("specific_force") and not _has(flight, "imu.accel"):
                continue  # measured from the mocap there, not from the accelerometer
            return None
    return "no IMU channel to replay (imu_kinematic_*, specific_force_*, gyro_kinematic_*)"


def _force_direction(flight: Flight, model, t: np.ndarray) -> np.ndarray:
    """Unit specific-force direction (n, 3) FRD on ``t`` (module docstring), cached per flight."""
    return _cached(flight, ("imu_sb_dir", *_tkey(t)), lambda: _direction(flight, model, t), model)


def _direction(flight: Flight, model, t: np.ndarray) -> np.ndarray:
    for fam in ACCEL_FAMILIES:
        ch = [CHANNELS.get(c) for c in fam]
        if all(c is not None for c in ch) and all(c.needs(flight) is None for c in ch):
            if ch[0].needs_model and model is None:
                continue
            f = np.stack([c.predicted(flight, model, t) for c in ch], axis=1)
            n = np.linalg.norm(f, axis=1, keepdims=True)
            if np.all(np.isfinite(n)) and np.all(n > 0):
                return f / n
    return np.tile([0.0, 0.0, -1.0], (len(t), 1))


#: Savitzky-Golay window (s) of the body rate the gyro scale multiplies (module docstring)
RATE_WINDOW_S = 0.5


def _smooth_rate(flight: Flight, t: np.ndarray) -> np.ndarray:
    """The mocap body rate (n, 3) FRD on ``t``, smoothed (quadratic Savitzky-Golay over
    :data:`RATE_WINDOW_S` on the mocap clock): the regressor of the gyro scale factors."""

    def compute():
        from ..channels_rot import savgol
        from ..channels_sensor import _interp_rows, mocap_body_rate

        tw, w = mocap_body_rate(flight)
        return _interp_rows(t, tw, savgol(tw, w, window_s=RATE_WINDOW_S))

    return _cached(flight, ("imu_sb_rate", *_tkey(t)), compute)


def delta(flight: Flight, model, t: np.ndarray, theta: Mapping[str, float], rotor: int | None = None):
    t = np.asarray(t, float)
    ba = _vec(theta, "accel_bias")
    kg = _vec(theta, "gyro_scale")
    bg = _vec(theta, "gyro_bias")
    out: dict[str, np.ndarray] = {}
    if _has(flight, "imu.accel"):  # else the specific force is measured from the mocap
        # the replay's accelerometer channels are calibrated on the flight's own samples at rest
        # (eval.gap.replay.accel_bias_of): the share of a constant bias it absorbs is not left
        ba_left = ba * (1.0 - at_rest_weight(flight, model))
        for fam in ACCEL_FAMILIES:
            for i, c in enumerate(fam):
                out[c] = np.full(len(t), ba_left[i])
        out["specific_force_norm"] = _force_direction(flight, model, t) @ ba_left
    if _has(flight, "imu.gyro") and _has_mocap_pose(flight):
        w = _smooth_rate(flight, t)
        bg_left = bg * (1.0 - at_rest_gyro_weight(flight, model))  # the gyro's likewise
        for i, c in enumerate(GYRO_CHANNELS):
            out[c] = kg[i] * w[:, i] + bg_left[i]
    return out


def sim_config(theta: Mapping[str, float], rotor: int | None = None) -> dict:
    return {
        "effects": "+imu_scale_bias",
        "vehicle": {
            "imu_scale_bias": {
                "accel_scale": [0.0, 0.0, 0.0],
                "accel_bias": _vec(theta, "accel_bias").tolist(),
                "gyro_scale": _vec(theta, "gyro_scale").tolist(),
                "gyro_bias": _vec(theta, "gyro_bias").tolist(),
            }
        },
    }


CANDIDATE = register_candidate(
    Candidate(
        name="imu_scale_bias",
        params=PARAMS,
        channels=CHANNEL_NAMES,
        delta=delta,
        sim_config=sim_config,
        needs=_needs,
        linear=True,
        description="accelerometer biases, gyro scale factors and biases (body FRD)",
        tags=("sensor", "imu"),
    )
)
