r"""Candidate ``payload_pendulum``: a point mass on a cable under the vehicle (the simulator's
:mod:`sim.effects.payload_pendulum`, integrated in the step kernel by
:func:`sim.effects.extension.payload_step`).

Parameters: the payload's ``mass`` (kg) and the cable's rest ``length`` (m). The attachment point
``r_a`` and the cable's stretch mode (``k = m_p omega_s^2``, ``c = 2 zeta sqrt(k m_p)``) are the
effect's defaults (:class:`sim.effects.payload_pendulum.PayloadPendulumParams`, read through its
own :func:`~sim.effects.payload_pendulum.payload_pendulum_terms`).

Signature. The payload's state is not in a log, so it is reconstructed: the same equations as
``payload_step`` (an elastic tie that only pulls, semi-implicit Euler, the payload resting on the
floor while it is there, hanging at rest at the start), written relative to the attachment point
``d = p - a`` (NED) and driven by the attachment's logged acceleration ``a_a`` (the accelerometer
rotated to NED plus gravity, ``R f + g``; the mocap acceleration without an accelerometer)::

    s / m_p = max(0, omega_s^2 (|d| - L) + 2 zeta omega_s (u . e))   for |d| > L, else 0
    du/dt = -(s / m_p) e + g e_down - a_a,      dd/dt = u,      e = d / |d|

on a clock of at most 1 ms (the kernel's physics step). The floor: where the attachment's height
above the floor ``h_a`` (the replay's height above the floor, plus the preset's gear height, less
the attachment's depth below the CoM) is below ``d_down``, the payload lies on the floor
(``d_down = h_a``, at rest: ``u = -v_a``). The cable's pull on the vehicle is ``s e`` (NED, at the
attachment), so the accelerometer (the vehicle's mass ``m``, the preset's) reads more by

    delta_f = R^T (s e) / m       (FRD, channels specific_force_x/y/z; specific_force_norm:
                                   |f + delta_f| - |f|, eval.gap.candidates._air.norm_change)

``s / m_p`` does not depend on ``m_p`` (the stretch mode is fixed), so ``delta_f`` is linear in
the mass at a given length; the length enters through the swing (``sqrt(g / L)``) and the floor.
Left out: the rotation terms of the attachment's acceleration (``alpha x r_a + omega x (omega x
r_a)``: ``r_a`` = 3 cm, below 0.05 m/s^2 at 1 rad/s), the cable's moment (a rotational channel's
business).

``sim_config``: ``[vehicle.payload_pendulum] mass, length`` with ``+payload_pendulum``.
Ranges: fit 0 .. 2 kg and 0.05 .. 3 m; selftest 0.03 .. 0.15 kg (6-30 % of the paper's 0.5 kg
vehicle, the effect module's 0.02-0.3 of the vehicle's mass) and 0.2 .. 1 m (the effect module's).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numba import njit

from flightlog import Flight
from flightlog.frames import rotate_to_body, rotate_to_inertial

from . import _air
from .base import Candidate, ParamSpec, register_candidate

__all__ = ["CANDIDATE", "initial_theta", "unit_tension"]

PARAMS = (
    ParamSpec("mass", "kg", 0.0, 2.0, selftest=(0.03, 0.15), initial=0.0),
    ParamSpec("length", "m", 0.05, 3.0, selftest=(0.2, 1.0), initial=0.5),
)

MAX_STEP_S = 1e-3  # the simulator's physics step


def _effect_constants() -> tuple[np.ndarray, float, float]:
    """``(r_a FRD, omega_s, zeta)`` of the effect's defaults, through its own terms function."""
    from sim.effects.payload_pendulum import PayloadPendulumParams, payload_pendulum_terms

    p = PayloadPendulumParams(mass=1.0)
    m_p, _, k, c, *r_a = payload_pendulum_terms(p, None).payload
    omega_s = math.sqrt(k / m_p)
    zeta = c / (2.0 * math.sqrt(k * m_p))
    return np.asarray(r_a, float), omega_s, zeta


@njit(cache=True)
def _integrate(h, acc, vel, floor_h, length, omega_s, zeta, g):  # pragma: no cover - compiled
    """Unit-mass pull ``s e / m_p`` (n, 3) NED on the uniform clock of step ``h``."""
    n = acc.shape[0]
    out = np.zeros((n, 3))
    d0 = 0.0
    d1 = 0.0
    d2 = min(length + g / (omega_s * omega_s), floor_h[0])
    u0 = 0.0
    u1 = 0.0
    u2 = 0.0
    w2 = omega_s * omega_s
    cd = 2.0 * zeta * omega_s
    for k in range(n):
        dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        s = 0.0
        e0 = 0.0
        e1 = 0.0
        e2 = 0.0
        if dist > length:
            e0 = d0 / dist
            e1 = d1 / dist
            e2 = d2 / dist
            s = w2 * (dist - length) + cd * (u0 * e0 + u1 * e1 + u2 * e2)
            if s < 0.0:
                s = 0.0
        out[k, 0] = s * e0
        out[k, 1] = s * e1
        out[k, 2] = s * e2
        if k + 1 < n:
            u0 = u0 + (-s * e0 - acc[k, 0]) * h
            u1 = u1 + (-s * e1 - acc[k, 1]) * h
            u2 = u2 + (-s * e2 + g - acc[k, 2]) * h
            d0 = d0 + u0 * h
            d1 = d1 + u1 * h
            d2 = d2 + u2 * h
            if d2 >= floor_h[k + 1]:  # on the floor: at rest there
                d2 = floor_h[k + 1]
                u0 = -vel[k + 1, 0]
                u1 = -vel[k + 1, 1]
                u2 = -vel[k + 1, 2]
    return out


class _Drive:
    """The attachment's kinematics on a fine uniform clock (computed once per flight and clock)."""

    def __init__(self, ctx: _air.Context):
        from ..replay import acceleration_ned, measured_specific_force

        flight, model, t = ctx.flight, ctx.model, ctx.t
        r_a, self.omega_s, self.zeta = _effect_constants()
        self.g = model.gravity
        dt_log = float(np.median(np.diff(t))) if len(t) > 1 else MAX_STEP_S
        sub = max(1, int(math.ceil(dt_log / MAX_STEP_S - 1e-9)))
        self.h = dt_log / sub
        self.tf = np.arange(t[0], t[-1] + 0.5 * self.h, self.h)
        if "imu" in flight and "accel" in flight["imu"].fields:
            ti, f_frd, _ = measured_specific_force(flight)
            a = rotate_to_inertial(_interp_q(flight, ti), f_frd) + np.array([0.0, 0.0, self.g])
        else:
            ti, a = acceleration_ned(flight)
        self.acc = _interp(self.tf, ti, a)
        self.vel = _interp(self.tf, t, ctx.v)
        ph = ctx.phases
        gear = _air._rotor(model.vehicle)[2] if _air._rotor(model.vehicle) else 0.0
        if ph.height is not None and ph.height_reference.startswith("floor level"):
            depth = rotate_to_inertial(ctx.q, np.tile(r_a, (len(t), 1)))[:, 2]
            self.floor_h = np.interp(self.tf, t, ph.height + gear - depth)
        else:
            self.floor_h = np.full(len(self.tf), np.inf)
        self.t = t
        self.q = ctx.q
        self.cache: dict[float, np.ndarray] = {}

    def pull_body(self, length: float) -> np.ndarray:
        """Unit-mass pull in the body frame (n, 3) on the channel clock, cached per length."""
        key = round(float(length), 9)
        hit = self.cache.get(key)
        if hit is None:
            f = _integrate(
                self.h, self.acc, self.vel, self.floor_h, float(length), self.omega_s, self.zeta, self.g
            )
            hit = rotate_to_body(self.q, _interp(self.t, self.tf, f))
            if len(self.cache) > 256:
                self.cache.clear()
            self.cache[key] = hit
        return hit


def _interp(t: np.ndarray, ts: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t, ts, x[:, i]) for i in range(x.shape[1])], axis=1)


def _interp_q(flight: Flight, t: np.ndarray) -> np.ndarray:
    from ..replay import attitude

    return attitude(flight, t)


_DRIVES: dict[int, tuple[_air.Context, _Drive]] = {}


def _drive(ctx: _air.Context) -> _Drive:
    hit = _DRIVES.get(id(ctx))
    if hit is not None and hit[0] is ctx:
        return hit[1]
    d = _Drive(ctx)
    if len(_DRIVES) > 32:
        _DRIVES.clear()
    _DRIVES[id(ctx)] = (ctx, d)
    return d


def unit_tension(flight: Flight, model: Any, t: np.ndarray, length: float) -> np.ndarray:
    """The cable's pull per kilogram of payload on the vehicle, body FRD (n, 3) N/kg, on ``t``."""
    return _drive(_air.context(flight, model, t)).pull_body(length)


def _needs(flight: Flight) -> str | None:
    reason = _air.needs_force(flight)
    if reason:
        return reason
    if "mocap" not in flight:
        return "no mocap: the attachment's motion cannot be replayed"
    return None


def _delta(flight: Flight, model: Any, t: np.ndarray, theta: Mapping[str, float], rotor: int | None):
    m_p = float(theta.get("mass", 0.0))
    if not model.mass:
        raise ValueError("payload_pendulum needs the vehicle's mass (a preset in the nominal model)")
    ctx = _air.context(flight, model, t)
    if m_p == 0.0:
        return _air.as_channels(np.zeros((len(ctx.t), 3)), ctx)
    d = _drive(ctx).pull_body(float(theta.get("length", 0.5))) * (m_p / model.mass)
    d = np.where(ctx.airborne[:, None], d, 0.0)
    return _air.as_channels(d, ctx)


def initial_theta(results, model, lengths=None) -> dict[str, float]:
    """A starting point of the fit (the residual is multimodal in the length: the swing
    frequency): on a grid of lengths (default 0.1 .. 2 m, 5 cm steps) the mass by linear least
    squares (``delta`` is linear in it) on the force channels of ``results``
    (:class:`eval.gap.replay.ReplayResult`), the best pair."""
    grid = np.arange(0.1, 2.0001, 0.05) if lengths is None else np.asarray(lengths, float)
    best = None
    for length in grid:
        num = den = 0.0
        for r in results:
            chs = [r.channels[c] for c in _air.FORCE_CHANNELS if c in r.channels]
            if len(chs) < 3 or _needs(r.flight) is not None:
                continue
            d = _delta(r.flight, model, chs[0].t, {"mass": 1.0, "length": float(length)}, None)
            for c in chs:
                dv = np.where(c.valid, d[c.channel], 0.0)
                num += float(np.dot(dv, c.residual))
                den += float(np.dot(dv, dv))
        if den <= 0:
            continue
        m = float(np.clip(num / den, PARAMS[0].lo, PARAMS[0].hi))
        gain = m * (2 * num - m * den)  # residual energy removed by m * delta
        if best is None or gain > best[0]:
            best = (gain, m, float(length))
    if best is None:
        return {p.name: p.initial for p in PARAMS}
    return {"mass": best[1], "length": best[2]}


def _sim_config(theta: Mapping[str, float], rotor: int | None = None) -> dict[str, Any]:
    return {
        "effects": "+payload_pendulum",
        "vehicle": {"payload_pendulum": {"mass": float(theta["mass"]), "length": float(theta["length"])}},
    }


CANDIDATE = register_candidate(
    Candidate(
        name="payload_pendulum",
        params=PARAMS,
        channels=(*_air.FORCE_CHANNELS, _air.NORM_CHANNEL),
        delta=_delta,
        sim_config=_sim_config,
        needs=_needs,
        linear=False,
        description="suspended payload: the cable's pull, the swing reconstructed from the log",
        tags=("dynamics",),
    )
)
