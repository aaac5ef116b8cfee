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

Signature B, the trims (logs without a full attitude: CrazyPAD). Where the moments cannot be
formed the loop's trim is read in the motor shares (:mod:`eval.gap.channels_rot`, "Trims"): the
thrusts move by ``dT = A_0^-1 (0, -d_y T, d_x T, 0)`` (``A_0`` the load map of
:mod:`eval.gap.candidates.rotor_thrust_loss`: total, roll, pitch, yaw), the inputs by ``dT_i /
(p T_i)`` (``p`` the thrust's exponent in the input, :func:`rotor_thrust_loss.motor_chain`) and
the shares by ``s_i (e_i - sum_j s_j e_j)`` with ``e_i`` that relative change: on an X quad
``trim_roll = -d_y / (p l_y)`` and ``trim_pitch = d_x / (p l_x)`` (``l`` the mean hub
distance along the axis), ``trim_yaw`` unchanged to first order (at equal thrusts; in a manoeuvring
flight about a tenth of the pitch trim's change). There ``trim_yaw`` tells it from a weaker
rotor, whose yaw trim a CoM offset does not make; a battery seated differently from flight to
flight is such an offset (CrazyPAD's normal flights: their roll and pitch trims fall in clusters
by session, 0.02-0.05 apart).

``sim_config``: ``{"effects": "+com_offset", "vehicle": {"com_offset": {"offset_frd": [x, y, z]}}}``.

Ranges: fit +-5 cm per axis; selftest 0.5 .. 1.5 cm forward and -1.5 .. -0.5 cm (left) on the
paper's vehicle (hubs 0.106 m from the centre: within the effect's 0.2 of the hub distance).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from flightlog import Flight

from .. import channels_rot as cr
from ..replay import CHANNELS as CHANNELS_BY_NAME
from . import _rigid
from .base import Candidate, ParamSpec, register_candidate

__all__ = ["CANDIDATE"]

MOMENT_CHANNELS = ("moment_x", "moment_y")
CHANNELS = MOMENT_CHANNELS + cr.TRIM_CHANNELS


def _needs_trims(flight: Flight) -> str | None:
    return CHANNELS_BY_NAME["trim_yaw"].needs(flight)


def _needs(flight: Flight) -> str | None:
    a, b = _rigid.needs_moment(flight), _needs_trims(flight)
    return None if a is None or b is None else f"{a}; and for the trims: {b}"


def trim_delta(flight: Flight, model: Any, t: np.ndarray, dx: float, dy: float) -> dict[str, np.ndarray]:
    """The trims' change (signature B, module docstring) on ``t`` for an offset ``(dx, dy)``."""
    from .rotor_thrust_loss import motor_chain, rotor_inputs

    g = _rigid.geometry(model)
    thr = _rigid.thrusts(flight, model, t)
    u = rotor_inputs(flight, model, t)
    _, p = motor_chain(flight, model, thr, u)
    total = thr.sum(axis=1)
    zero = np.zeros_like(total)
    dthr = np.linalg.solve(_rigid.load_map(g), np.stack([zero, -dy * total, dx * total, zero])).T
    rel = np.where(thr > 0, dthr / np.where(thr > 0, thr, 1.0), 0.0)
    return _rigid.trim_change(flight, model, t, u, rel / np.broadcast_to(np.asarray(p, float), thr.shape))


def _delta(flight: Flight, model: Any, t: np.ndarray, theta: Mapping[str, float], rotor: int | None):
    dx, dy = float(theta.get("offset_x", 0.0)), float(theta.get("offset_y", 0.0))
    out: dict[str, np.ndarray] = {}
    if _rigid.needs_moment(flight) is None:
        total = _rigid.thrusts(flight, model, t).sum(axis=1)
        dm = np.stack([dy * total, -dx * total, np.zeros_like(total)], axis=1)
        dm = _rigid.smooth_moment(t, dm)
        air = _rigid.airborne(flight, t)
        m = np.where(air[:, None], dm, 0.0)
        out.update({"moment_x": m[:, 0], "moment_y": m[:, 1]})
    if _needs_trims(flight) is None:
        out.update(trim_delta(flight, model, t, dx, dy))
    return out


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
        needs=_needs,
        linear=True,
        description="centre of mass off the geometric centre: roll/pitch moment of the thrust, or "
        "the roll/pitch trims where the log has no full attitude",
        tags=("dynamics", "mass"),
    )
)
