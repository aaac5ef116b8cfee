"""Candidate ``wind``: a constant wind (the simulator's :mod:`sim.effects.wind`, mode ``constant``).

Parameters: the horizontal mean wind ``w = (wind_n, wind_e, 0)`` (NED, m/s: the velocity of the
air, ``wind_n > 0`` blowing towards the north). Signature (:mod:`._air`): the air velocity the
airframe and the rotors see is ``R^T (v - w)`` instead of ``R^T v``; the change of the specific
force is the change of the nominal model's drag (the simulator's parasitic drag with the preset's
areas and coefficients, plus the calibrated linear rotor H-force drag) and of the rotor thrust at
the logged rotor speed (the simulator's BEMT rotor model), on the channels
``specific_force_x/y/z`` (and ``|f|`` on ``specific_force_norm``, :func:`._air.norm_change`);
and, on a flight with anemometers (the paper's vehicle), the change of
the anemometer readings, whose air velocity is ``R^T (v - w)`` too: on the channels
``anemometer_flow_0..3`` the channel's own prediction (the simulator's flow model along the mocap
state, :mod:`eval.gap.channels_sensor`) with the simulator's wind input ``w`` minus that without
(:func:`._air.anemometer_air_change_delta`). A flight without anemometers (Neural-Fly) carries the
force signature alone. Nonlinear in ``w`` (quadratic drag, BEMT inflow, the slipstreams' skew at
the anemometer sites), evaluated exactly for every ``w`` (``linear=False``).

``sim_config`` flies it: ``[vehicle.wind] mode = "constant", mean = [w_e, w_n, -w_d]`` (the
simulator's world frame is x east, y north, z up) with the effect switched on (``+wind``).

Ranges: the fit is bounded to 15 m/s per axis (a strong breeze, Beaufort 7; an indoor or
wind-tunnel flight is well inside); a selftest draws 1.5 .. 4 m/s on each axis (north positive,
east negative: a wind from the north-west quadrant is as good as any). The mean wind near the
ground is horizontal; a vertical component is not fitted (:func:`wind_vector` and ``sim_config``
take an optional ``wind_d`` all the same).

Gusts: the simulator's 1-cos gust (mode ``gust``) is the same signature with a time-varying ``w``
(:func:`gust_delta`); it is not a fitted candidate of its own here (its start and duration would
need a span search like :mod:`.overhead_downwash`'s).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from flightlog import Flight

from ..channels_sensor import ANEMOMETER_CHANNELS
from . import _air
from .base import Candidate, ParamSpec, register_candidate

__all__ = ["CANDIDATE", "gust_delta"]

PARAMS = (
    ParamSpec("wind_n", "m/s", -15.0, 15.0, selftest=(1.5, 4.0)),
    ParamSpec("wind_e", "m/s", -15.0, 15.0, selftest=(-4.0, -1.5)),
)


def _needs(flight: Flight) -> str | None:
    reason = _air.needs_force(flight)
    if reason:
        return reason
    if "mocap" not in flight:
        return "no mocap velocity: the air velocity cannot be replayed"
    return None


def wind_vector(theta: Mapping[str, float]) -> np.ndarray:
    return np.array([theta.get("wind_n", 0.0), theta.get("wind_e", 0.0), theta.get("wind_d", 0.0)], float)


def _force_clock_differs(flight: Flight, t: np.ndarray) -> bool:
    """Whether the specific-force channels of ``flight`` are on another clock than ``t``."""
    from ..replay import measured_specific_force

    m = measured_specific_force(flight)
    if m is None:
        return True
    tf = np.asarray(m[0], float)
    return not (len(tf) == len(t) and np.array_equal(tf, np.asarray(t, float)))


def _air_delta(flight: Flight, model: Any, t: np.ndarray, w: np.ndarray) -> dict[str, np.ndarray]:
    """Both signatures of the air velocity ``v - w`` on the clock ``t`` (one call per channel
    clock): the anemometer channels on the anemometer clock, the force channels on any other
    clock (and on the anemometer clock too where it is also the force channels' clock)."""
    t = np.asarray(t, float)
    out: dict[str, np.ndarray] = {}
    anemometer = _air.on_anemometer_clock(flight, t)
    if anemometer:
        out.update(_air.as_anemometer_channels(_air.anemometer_air_change_delta(flight, model, t, w)))
    if not anemometer or not _force_clock_differs(flight, t):
        ctx = _air.context(flight, model, t)
        out.update(_air.as_channels(_air.air_change_delta(ctx, w), ctx))
    return out


def _delta(flight: Flight, model: Any, t: np.ndarray, theta: Mapping[str, float], rotor: int | None):
    return _air_delta(flight, model, t, wind_vector(theta))


def gust_delta(
    flight: Flight, model: Any, t: np.ndarray, mean_ned, amplitude_ned, start: float, duration: float
) -> dict[str, np.ndarray]:
    """The signature of the simulator's gust mode: ``w(t) = mean + A (1 - cos(2 pi (t - t0) / T)) / 2``
    on ``[t0, t0 + T]`` (:func:`sim.effects.wind.gust_profile`), NED."""
    from sim.effects.wind import gust_profile

    t = np.asarray(t, float)
    w = np.asarray(mean_ned, float)[None, :] + gust_profile(t, start, duration)[:, None] * np.asarray(
        amplitude_ned, float
    )
    return _air_delta(flight, model, t, w)


def _sim_config(theta: Mapping[str, float], rotor: int | None = None) -> dict[str, Any]:
    n, e, d = (float(x) for x in wind_vector(theta))
    return {
        "effects": "+wind",
        "vehicle": {"wind": {"mode": "constant", "mean": [e, n, -d]}},
    }


CANDIDATE = register_candidate(
    Candidate(
        name="wind",
        params=PARAMS,
        channels=(*_air.FORCE_CHANNELS, _air.NORM_CHANNEL, *ANEMOMETER_CHANNELS),
        delta=_delta,
        sim_config=_sim_config,
        needs=_needs,
        linear=False,
        description="constant wind: drag, rotor thrust and anemometer flow at the air velocity v - w",
        tags=("dynamics", "air"),
    )
)
