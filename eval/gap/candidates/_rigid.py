"""Shared pieces of the rigid-body candidates (``rotor_thrust_loss``, ``com_offset``,
``added_mass``, ``rotor_imbalance``): the nominal rotor thrusts along a log and the moment of a
per-rotor force change, with the moment channels' geometry (:mod:`eval.gap.channels_rot`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from flightlog import Flight

from ..channels_rot import (
    MOMENT_CHANNELS,
    TRIM_CHANNELS,
    rotor_geometry,
    rotor_thrusts,
    savgol,
    trim_patterns,
)
from ..channels_rot import _needs as _needs_moment
from ..phases import segment_phases
from ..replay import _needs_force

__all__ = ["airborne", "geometry", "needs_force_and_moment", "thrusts", "zero_floor"]


def geometry(model: Any):
    return rotor_geometry(model.vehicle if model is not None else None)


def airborne(flight: Flight, t: np.ndarray) -> np.ndarray:
    return segment_phases(flight, t).labels != "floor"


def thrusts(flight: Flight, model: Any, t: np.ndarray) -> np.ndarray:
    """Nominal rotor thrusts (n, 4) N from the log's inputs (:func:`eval.gap.channels_rot.rotor_thrusts`)."""
    return rotor_thrusts(flight, model, t)


def zero_floor(flight: Flight, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` with the floor samples zeroed (the floor carries the vehicle there)."""
    a = airborne(flight, t)
    return np.where(a.reshape((-1,) + (1,) * (np.ndim(x) - 1)), x, 0.0)


def moment_channels(m: np.ndarray) -> dict[str, np.ndarray]:
    return {name: m[:, i] for i, name in enumerate(MOMENT_CHANNELS)}


def load_map(g) -> np.ndarray:
    """``A_0`` (4, 4): the rotor thrusts (simulator order) to the net load of the preset's
    geometry ``g`` (rows: total thrust, roll ``-sum T_i r_i,y``, pitch ``sum T_i r_i,x``, yaw
    ``sum s_i kappa T_i``; :mod:`eval.gap.candidates.rotor_thrust_loss`, signature B)."""
    p = g.positions
    return np.stack([np.ones(4), -p[:, 1], p[:, 0], g.spin * g.torque_ratio])


#: a sample's trim change is zero where a rotor's input is below this fraction of the mean: the
#: quasi-static trim holds only with every rotor carrying load (spin-up, a mixer's floor at takeoff)
SHARE_FLOOR = 0.25


def loaded(u: np.ndarray) -> np.ndarray:
    """The samples (n,) where every rotor's input ``u`` (n, 4) carries load (:data:`SHARE_FLOOR`)."""
    return np.all(u > SHARE_FLOOR * np.mean(u, axis=1, keepdims=True), axis=1) & np.all(u > 0, axis=1)


def trim_change(
    flight: Flight, model: Any, t: np.ndarray, u: np.ndarray, e: np.ndarray
) -> dict[str, np.ndarray]:
    """The trims' change (``trim_roll/pitch/yaw``, :mod:`eval.gap.channels_rot`) on ``t`` for the
    relative input changes ``e`` (n, 4) of the inputs ``u`` (n, 4), simulator rotor order: the
    shares move by ``s_i (e_i - sum_j s_j e_j)`` (first order), mapped through the trims' patterns;
    zero on the floor and where a rotor carries no load."""
    ok = loaded(u)
    us = np.where(ok[:, None], u, 1.0)
    s = us / us.sum(axis=1, keepdims=True)
    ds = s * (e - np.sum(s * e, axis=1, keepdims=True))
    ds = np.where((ok & airborne(flight, t))[:, None], ds, 0.0)
    dtrim = ds @ trim_patterns(geometry(model)).T
    return {c: dtrim[:, i] for i, c in enumerate(TRIM_CHANNELS)}


def smooth_moment(t: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The moment channels' Savitzky-Golay smoothing applied to a moment change (both sides of the
    channel are smoothed so; :mod:`eval.gap.channels_rot`)."""
    return savgol(t, m)


def needs_force_and_moment(flight: Flight) -> str | None:
    return _needs_force(flight) or _needs_moment(flight)


def needs_moment(flight: Flight) -> str | None:
    return _needs_moment(flight)


def needs_force(flight: Flight) -> str | None:
    return _needs_force(flight)
