r"""Candidate ``com_offset``: the centre of mass at ``d`` (body FRD) from the geometric centre the
rotor positions are given about (the simulator's :mod:`sim.effects.mass_properties`).

Parameters: ``offset_x``, ``offset_y`` (m, FRD). The vertical offset acts only through the
in-plane forces (rotor H-forces, drag: second order in hover and slow flight) and is not fitted;
``sim_config`` takes an optional ``offset_z`` all the same.

Signature: the rotor forces act at ``r_k - d`` from the CoM, so the moment about it gains
``-d x sum_k F_k`` (the effect's moment-arm offset ``a = -d``); with the nominal thrusts
``F_k = -T_k e_z`` from the log's inputs (:func:`eval.gap.channels_rot.rotor_thrusts`)::

    dM = d x (0, 0, T),  T = sum_k T_k   ->   (d_y T, -d_x T, 0)

on ``moment_x``, ``moment_y`` (smoothed like the channel, zero on the floor). The force at the CoM
and the yaw moment are unchanged: ``specific_force_*`` and ``moment_z`` tell it from a weaker rotor
(``rotor_thrust_loss``), whose hover roll/pitch moment it can mimic. In hover the controller
trims it out (the front/rear thrust split ``(l + d_x) / (l - d_x)``), so the measured moment is
~0 while the moment predicted from the rotors is ``-dM``: the residual is ``dM``. Linear.

``sim_config``: ``{"effects": "+com_offset", "vehicle": {"com_offset": {"offset_frd": [x, y, z]}}}``.

Ranges: fit +-5 cm per axis; selftest 0.5 .. 1.5 cm forward and -1.5 .. -0.5 cm (left) on the
paper's vehicle (hubs 0.106 m from the centre: within the effect's 0.2 of the hub distance).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from flightlog import Flight

from . import _rigid
from .base import Candidate, ParamSpec, register_candidate

__all__ = ["CANDIDATE"]

CHANNELS = ("moment_x", "moment_y")


def _delta(flight: Flight, model: Any, t: np.ndarray, theta: Mapping[str, float], rotor: int | None):
    dx, dy = float(theta.get("offset_x", 0.0)), float(theta.get("offset_y", 0.0))
    total = _rigid.thrusts(flight, model, t).sum(axis=1)
    dm = np.stack([dy * total, -dx * total, np.zeros_like(total)], axis=1)
    dm = _rigid.smooth_moment(t, dm)
    air = _rigid.airborne(flight, t)
    m = np.where(air[:, None], dm, 0.0)
    return {"moment_x": m[:, 0], "moment_y": m[:, 1]}


def _sim_config(theta: Mapping[str, float], rotor: int | None = None) -> dict[str, Any]:
    d = [
        float(theta.get("offset_x", 0.0)),
        float(theta.get("offset_y", 0.0)),
        float(theta.get("offset_z", 0.0)),
    ]
    return {"effects": "+com_offset", "vehicle": {"com_offset": {"offset_frd": d}}}


CANDIDATE = register_candidate(
    Candidate(
        name="com_offset",
        params=(
            ParamSpec("offset_x", "m", -0.05, 0.05, selftest=(0.005, 0.015)),
            ParamSpec("offset_y", "m", -0.05, 0.05, selftest=(-0.015, -0.005)),
        ),
        channels=CHANNELS,
        delta=_delta,
        sim_config=_sim_config,
        needs=_rigid.needs_moment,
        linear=True,
        description="centre of mass off the geometric centre: roll/pitch moment of the thrust",
        tags=("dynamics", "mass"),
    )
)
