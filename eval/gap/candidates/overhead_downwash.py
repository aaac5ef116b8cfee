r"""Candidate ``overhead_downwash``: a second vehicle's wake from above (the simulator's
:mod:`sim.effects.overhead_downwash`: momentum theory, round-jet far wake, a time span).

Parameters
----------
* ``wake_speed`` (m/s): the wake's downward centreline speed ``U_c`` at the depth
  :data:`SOURCE_HEIGHT` below the other vehicle, i.e. at the point our vehicle holds under it;
* ``t_start``, ``t_end`` (s, the log's clock; for a simulated flight the simulator's): when the
  other vehicle is overhead, with linear ramps of :data:`RAMP_S`.

Why the wake speed and not the other vehicle's mass and height: under the wake's axis, beyond the
potential core (``z > B D``, 1 m for the effect's default discs), ``U_c = U_j B D / z`` with
``U_j = 2 sqrt(M g / (2 rho A))``, so a hovering vehicle sees ``sqrt(M) / z`` only: mass and
height are not told apart (inside the core, the height not at all). The source is therefore put
:data:`SOURCE_HEIGHT` = 2 m above our vehicle's position (the effect's
default: 2 m above the 1 m hover point); "our vehicle's position" is the median position over the
hover and cruise samples outside the span (the point it holds undisturbed: under the wake it
sags, by 0.1 m in a simulated hover at 3.5 m/s), and the mass that gives ``wake_speed`` there is
:func:`equivalent_mass` (it goes into ``sim_config``); the jet's width and its ``1 / z`` decay as
our vehicle moves about under it follow from that height.

Signature: the air at our vehicle moves down by ``w(x, t)`` (:func:`sim.effects.extension.jet_speed`
itself, with the block the effect's own :func:`~sim.effects.overhead_downwash.overhead_downwash_terms`
packs), which changes the drag and the rotor thrust at the logged rotor speed (:mod:`._air`: a
descent through the air, the hub climbing into the wake, lowers the thrust) on the channels
``specific_force_x/y/z``, and the change of ``|f|`` on ``specific_force_norm``
(:func:`eval.gap.candidates._air.norm_change`). Nonlinear in all three parameters.

The span must be found: :func:`find_spans` scans box windows for the one whose signature explains
most of the force residual (each channel's flight mean removed, so a bias of the whole flight is
not taken for a wake), and :func:`initial_theta` turns the best one into a starting point of the
fit. A log without the force channels (no motor input, e.g. NeuroMHE's) cannot carry the signature;
:func:`find_spans` then returns the departure spans of the localisation
(:func:`eval.gap.localise.localise`) on the channels the log has.

``sim_config``: ``[vehicle.overhead_downwash] position_ned = [0, 0, -1 - SOURCE_HEIGHT]`` (above
the plans' start point ``(0, 0, -1)``, :func:`sim.dataset.make_plan`), ``mass`` =
:func:`equivalent_mass`, ``t_start``, ``t_end``, ``ramp`` with ``+overhead_downwash``.
Ranges: fit 0 .. 20 m/s (a 2 kg vehicle 0.5 m above gives 16 m/s) and 0 .. 10^5 s; selftest
2 .. 6 m/s (a 0.05-0.4 kg vehicle 2 m above), t_start 8 .. 10 s, t_end 45 .. 58 s (a span inside
the hover of the selftest's 60 s hover plan: the vehicle leaves the floor at about 5 s and hovers
from about 7 s; a 35-50 s span covers enough of the attribution's 2 s significance blocks).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numba import njit

from flightlog import Flight
from sim.effects.extension import jet_speed

from . import _air
from .base import Candidate, ParamSpec, register_candidate

__all__ = ["CANDIDATE", "RAMP_S", "SOURCE_HEIGHT", "equivalent_mass", "find_spans", "initial_theta", "wake"]

SOURCE_HEIGHT = 2.0  # m above our vehicle (the effect's default position over its 1 m hover point)
RAMP_S = 0.5  # s, the span's linear ramps
PLAN_START_NED = (0.0, 0.0, -1.0)  # sim.dataset.make_plan's start point

PARAMS = (
    ParamSpec("wake_speed", "m/s", 0.0, 20.0, selftest=(2.0, 6.0), initial=0.0),
    ParamSpec("t_start", "s", 0.0, 1e5, selftest=(8.0, 10.0), initial=0.0),
    # selftest: a 35-50 s span, >= 16 of the attribution's 2 s blocks, in the selftest's 60 s hover
    ParamSpec("t_end", "s", 0.0, 1e5, selftest=(45.0, 58.0), initial=0.0),
)


def _jet_params(mass: float, t_start: float, t_end: float, position_ned=(0.0, 0.0, -3.0)):
    from sim.effects.overhead_downwash import OverheadDownwashParams

    return OverheadDownwashParams(
        position_ned=tuple(float(x) for x in position_ned),
        mass=float(mass),
        t_start=float(t_start),
        t_end=float(t_end),
        ramp=RAMP_S,
    )


def equivalent_mass(wake_speed: float, height: float = SOURCE_HEIGHT) -> float:
    """The mass (kg) of a vehicle with the effect's default discs whose wake's centreline speed
    ``height`` below it is ``wake_speed`` (the inverse of the effect's jet model)."""
    from sim.effects.extension import JET_B
    from sim.effects.overhead_downwash import jet_exit

    p = _jet_params(1.0, 0.0, 1.0)
    _, r_w = jet_exit(p)
    core = JET_B * 2.0 * r_w
    u_j = wake_speed / min(1.0, core / height)
    v_h = 0.5 * u_j
    return 2.0 * p.rho * p.disc_area * v_h * v_h / p.gravity


@njit(cache=True)
def _jet_batch(x, pts, t, out):  # pragma: no cover - compiled
    for k in range(t.shape[0]):
        out[k] = jet_speed(x, pts[k, 0], pts[k, 1], pts[k, 2], t[k])


def _position(flight: Flight, t: np.ndarray) -> np.ndarray:
    m = flight["mocap"]
    p = np.asarray(m.fields["position"], float)
    return np.stack([np.interp(t, m.t, p[:, i]) for i in range(3)], axis=1)


def wake(ctx: _air.Context, theta: Mapping[str, float], always_on: bool = False) -> np.ndarray:
    """The wake's downward speed (m/s) at our vehicle on ``ctx.t`` (module docstring)."""
    from sim.effects import extension as ext
    from sim.effects.overhead_downwash import overhead_downwash_terms

    w0 = float(theta.get("wake_speed", 0.0))
    t0, t1 = float(theta.get("t_start", 0.0)), float(theta.get("t_end", 0.0))
    n = len(ctx.t)
    if w0 <= 0.0 or (not always_on and t1 <= t0):
        return np.zeros(n)
    pos = _position(ctx.flight, ctx.t)
    steady = np.isin(ctx.phases.labels, ("hover", "cruise"))
    span = (ctx.t >= t0 - RAMP_S) & (ctx.t <= t1 + RAMP_S) if not always_on else np.zeros(n, bool)
    for sel in (steady & ~span, steady, ctx.airborne & ~span, ctx.airborne, np.ones(n, bool)):
        if sel.any():
            break
    centre = np.median(pos[sel], axis=0)
    src = (centre[0], centre[1], centre[2] - SOURCE_HEIGHT)
    terms = overhead_downwash_terms(
        _jet_params(equivalent_mass(w0), t0, t1 if not always_on else t0, src), None
    )
    cn, ce, cd, uj, rw, ta, tb, tau = terms.air_jet
    x = np.zeros(ext.N_EXTRA)
    x[ext.X_JET] = 1.0
    x[ext.X_JET_C : ext.X_JET_C + 3] = (ce, cn, -cd)  # world x east, y north, z up
    x[ext.X_JET_UJ] = uj
    x[ext.X_JET_RW] = rw
    x[ext.X_JET_T0] = ta
    x[ext.X_JET_T1] = tb  # t_1 <= t_0: always on (jet_window)
    x[ext.X_JET_RAMP] = max(tau, 1e-9)
    pts = np.ascontiguousarray(np.stack([pos[:, 1], pos[:, 0], -pos[:, 2]], axis=1))
    out = np.empty(n)
    _jet_batch(x, pts, np.ascontiguousarray(ctx.t, dtype=np.float64), out)
    return out


def _needs(flight: Flight) -> str | None:
    reason = _air.needs_force(flight)
    if reason:
        return reason
    if "mocap" not in flight or "position" not in flight["mocap"].fields:
        return "no mocap position: where the vehicle is in the wake is unknown"
    return None


def _delta(flight: Flight, model: Any, t: np.ndarray, theta: Mapping[str, float], rotor: int | None):
    ctx = _air.context(flight, model, t)
    w = wake(ctx, theta)
    wind = np.zeros((len(ctx.t), 3))
    wind[:, 2] = w  # the air moves down (NED +z)
    return _air.as_channels(_air.air_change_delta(ctx, wind), ctx)


def _sim_config(theta: Mapping[str, float], rotor: int | None = None) -> dict[str, Any]:
    n, e, d = PLAN_START_NED
    return {
        "effects": "+overhead_downwash",
        "vehicle": {
            "overhead_downwash": {
                "position_ned": [n, e, d - SOURCE_HEIGHT],
                "mass": equivalent_mass(float(theta["wake_speed"])),
                "t_start": float(theta["t_start"]),
                "t_end": float(theta["t_end"]),
                "ramp": RAMP_S,
            }
        },
    }


# ------------------------------------------------------------------ finding the span
def _scan_one(result, model, step_s: float, min_span_s: float, w_ref: float):
    """Best box window of one replayed flight: ``(explained, t0, t1, wake_speed)`` or None."""
    chs = [result.channels[c] for c in _air.FORCE_CHANNELS if c in result.channels]
    if len(chs) < 3:
        return None
    t = chs[0].t
    ctx = _air.context(result.flight, model, t)
    air = ctx.airborne & chs[0].valid
    if air.sum() < 10:
        return None
    wind = np.zeros((len(t), 3))
    wind[:, 2] = wake(ctx, {"wake_speed": w_ref, "t_start": 0.0, "t_end": 0.0}, always_on=True)
    d = _air.air_change_delta(ctx, wind)
    r = np.stack([c.residual for c in chs], axis=1)
    d = np.where(air[:, None], d, 0.0)
    r = np.where(air[:, None], r - r[air].mean(axis=0), 0.0)
    n_air = float(air.sum())
    ta, tb = t[air][0], t[air][-1]
    edges = np.arange(ta, tb + step_s, step_s)
    idx = np.searchsorted(t, edges)
    # the window's signature d 1_W less its flight mean, against the demeaned residual:
    # sum (d 1_W - c) r = sum_W d r, and |d 1_W - c|^2 = sum_W d^2 - (sum_W d)^2 / N per channel
    c_dr = np.concatenate([[0.0], np.cumsum(np.sum(d * r, axis=1))])
    c_dd = np.concatenate([[0.0], np.cumsum(np.sum(d * d, axis=1))])
    c_d = np.concatenate([np.zeros((1, 3)), np.cumsum(d, axis=0)])
    best = None
    k_min = max(1, int(round(min_span_s / step_s)))
    for i in range(len(edges)):
        for j in range(i + k_min, len(edges)):
            dr = c_dr[idx[j]] - c_dr[idx[i]]
            dd = c_dd[idx[j]] - c_dd[idx[i]] - float(np.sum((c_d[idx[j]] - c_d[idx[i]]) ** 2)) / n_air
            if dd <= 0 or dr <= 0:
                continue
            gain = dr * dr / dd
            if best is None or gain > best[0]:
                best = (gain, float(edges[i]), float(edges[j]), w_ref * dr / dd)
    if best is None:
        return None
    total = float(np.sum(r * r))
    return (best[0] / total if total > 0 else 0.0, best[1], best[2], best[3])


def find_spans(
    results: Sequence[Any],
    model: Any = None,
    reference: Sequence[Any] = (),
    step_s: float = 0.25,
    min_span_s: float = 1.0,
    w_ref: float = 3.0,
) -> list[dict[str, Any]]:
    """Where the wake acts, per flight (:class:`eval.gap.replay.ReplayResult`): ``{"flight",
    "t_start", "t_end", "method", ...}``. With the force channels: the box window (on a
    ``step_s`` grid, at least ``min_span_s`` long) whose signature, scaled by least squares,
    explains most of the residual (``explained``: its share of the residual energy, each channel's
    flight mean removed; ``wake_speed``: the scale, a linearisation at ``w_ref``). Without them
    (no motors) and with ``reference`` flights: the localisation's departure spans on the channels
    the log has (``method`` ``"localise"``, the longest span of the strongest channel first)."""
    out: list[dict[str, Any]] = []
    no_force = []
    for r in results:
        best = _scan_one(r, model, step_s, min_span_s, w_ref) if model is not None else None
        if best is None:
            no_force.append(r)
            continue
        expl, t0, t1, w = best
        out.append(
            {
                "flight": r.name,
                "t_start": t0,
                "t_end": t1,
                "wake_speed": w,
                "explained": expl,
                "method": "scan",
            }
        )
    if no_force and reference:
        from ..localise import localise

        loc = localise(no_force, list(reference))
        for r in no_force:
            sp = sorted((s for s in loc.spans if s.flight == r.name), key=lambda s: -s.peak)
            for s in sp:
                out.append(
                    {
                        "flight": r.name,
                        "t_start": s.t_start,
                        "t_end": s.t_end,
                        "channel": s.channel,
                        "band": s.band,
                        "peak": s.peak,
                        "method": "localise",
                    }
                )
    return out


def initial_theta(results: Sequence[Any], model: Any) -> dict[str, float]:
    """A starting point of the fit from :func:`find_spans` (the flights must share a clock: a
    span in the first flight that has the force channels)."""
    spans = [s for s in find_spans(results, model) if s["method"] == "scan"]
    if not spans:
        return {p.name: p.initial for p in PARAMS}
    s = max(spans, key=lambda s: s["explained"])
    w = float(np.clip(s["wake_speed"], 0.1, PARAMS[0].hi))
    return {"wake_speed": w, "t_start": float(s["t_start"]), "t_end": float(s["t_end"])}


CANDIDATE = register_candidate(
    Candidate(
        name="overhead_downwash",
        params=PARAMS,
        channels=(*_air.FORCE_CHANNELS, _air.NORM_CHANNEL),
        delta=_delta,
        sim_config=_sim_config,
        needs=_needs,
        linear=False,
        description="a second vehicle's wake from above: drag and rotor thrust in the downward jet, "
        "during a span",
        tags=("dynamics", "air"),
    )
)
