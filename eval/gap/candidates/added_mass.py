r"""Candidate ``added_mass``: mass (and optionally inertia) the physics carries and the nominal
model does not know (a payload, a heavier battery; the simulator's :mod:`sim.effects.mass_properties`).

Parameter: ``mass`` ``dm`` (kg). The same rotor and drag forces then accelerate ``m + dm``: every
non-gravitational force per unit mass, i.e. the specific force, is ``m / (m + dm)`` of the nominal
prediction ``f_pred`` (:func:`eval.gap.replay.predicted_specific_force`, ``m`` the preset's mass)::

    d f = -f_pred dm / (m + dm)       on specific_force_x/y/z, airborne (zero on the floor)

(along ``z`` in hover: ``+k_T r_ge sum u^2 dm / (m + dm)``, the rotors push harder than the
nominal weight needs). On ``specific_force_norm`` the change of ``|f|``,
``|f_pred + d f| - |f_pred| = -|f_pred| dm / (m + dm)`` (:func:`eval.gap.candidates._air.norm_change`).
Nonlinear in ``dm`` (mildly).

Inertia (optional: :func:`make_candidate` with ``inertia=True``, not the registered default):
``dI = (dI_x, dI_y, dI_z)`` kg m^2 adds ``-(dI dw/dt + w x dI w)`` to the moment channels
(the rotors' moment accelerates ``I + dI``; the channel's measured side uses the preset's ``I``),
with ``w`` and ``dw/dt`` the channels' filtered gyro (:mod:`eval.gap.channels_rot`). Left out of
the registered candidate because a hover or gentle flight hardly excites it.

``sim_config``: ``{"effects": "+added_mass", "vehicle": {"added_mass": {"mass": dm, "inertia":
[dI_x, dI_y, dI_z]}}}`` (zeros without the inertia parameters: a point mass at the CoM).

Ranges: fit 0 .. 1 kg; selftest 0.05 .. 0.15 kg (10-30 % of the paper's 0.5 kg vehicle, the
effect's 0.02 .. 0.3 of the mass range).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from flightlog import Flight

from ..channels_rot import body_rate, savgol
from ..replay import predicted_specific_force
from . import _rigid
from ._air import norm_change
from .base import Candidate, ParamSpec, register_candidate

__all__ = ["CANDIDATE", "make_candidate"]

FORCE = ("specific_force_x", "specific_force_y", "specific_force_z")
NORM = "specific_force_norm"  # |f| changes by |f + d f| - |f| (:func:`._air.norm_change`)
INERTIA = ("inertia_x", "inertia_y", "inertia_z")


def _delta(flight: Flight, model: Any, t: np.ndarray, theta: Mapping[str, float], rotor: int | None):
    dm = float(theta["mass"])
    g = _rigid.geometry(model)
    m = model.mass if model.mass else g.mass
    air = _rigid.airborne(flight, t)
    fp = predicted_specific_force(flight, model, t)
    df = np.where(air[:, None], -fp * dm / (m + dm), 0.0)
    out = {name: df[:, i] for i, name in enumerate(FORCE)}
    out[NORM] = norm_change(flight, model, t, df)
    di = np.array([float(theta.get(n, 0.0)) for n in INERTIA])
    if any(n in theta for n in INERTIA):
        br = body_rate(flight)
        if br is not None:
            tw, w, _ = br
            ws, wd = savgol(tw, w), savgol(tw, w, deriv=1)
            ws = np.stack([np.interp(t, tw, ws[:, j]) for j in range(3)], axis=1)
            wd = np.stack([np.interp(t, tw, wd[:, j]) for j in range(3)], axis=1)
            dmom = -(di[None, :] * wd + np.cross(ws, di[None, :] * ws))
            out.update(_rigid.moment_channels(np.where(air[:, None], dmom, 0.0)))
    return out


def _sim_config(theta: Mapping[str, float], rotor: int | None = None) -> dict[str, Any]:
    inertia = [float(theta.get(n, 0.0)) for n in INERTIA]
    return {
        "effects": "+added_mass",
        "vehicle": {"added_mass": {"mass": float(theta["mass"]), "inertia": inertia}},
    }


def make_candidate(inertia: bool = False) -> Candidate:
    """The candidate; with ``inertia`` also the principal inertia added (module docstring)."""
    params = (ParamSpec("mass", "kg", 0.0, 1.0, selftest=(0.05, 0.15)),)
    channels = (*FORCE, NORM)
    if inertia:
        params += tuple(ParamSpec(n, "kg m^2", 0.0, 5e-3, selftest=(2e-4, 6e-4)) for n in INERTIA)
        channels = (*FORCE, NORM, "moment_x", "moment_y", "moment_z")
    return Candidate(
        name="added_mass",
        params=params,
        channels=channels,
        delta=_delta,
        sim_config=_sim_config,
        needs=_rigid.needs_force_and_moment if inertia else _rigid.needs_force,
        linear=False,
        description="mass unknown to the nominal model: the specific force scales by m / (m + dm)",
        tags=("dynamics", "mass"),
    )


CANDIDATE = register_candidate(make_candidate())
