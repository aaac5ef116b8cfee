r"""Attribution where nothing can be replayed: a departure span's signature against the candidates'
simulated ones (issue 17 items 3 and 5, "compare distributions instead").

A log without a motor stream (NeuroMHE's PX4 exports: gyro, accelerometer, attitude, position) has
no nominal force model, so no candidate's replayed delta can be fitted to its residual. What it has
is the localisation's departure spans: the time spans where a channel's band departs from the
reference flights (:func:`eval.gap.localise.departure_spans`). The span's **signature** is, per
channel ``c`` of the model-free channels and band ``B`` of :data:`SIGNATURE_BANDS`,

    r_cB = sign(P_in - P_out) sqrt(|P_in - P_out|)

with ``P_in`` and ``P_out`` the mean squares of the band-filtered raw sensor inside the span and
airborne outside it (:func:`eval.gap.localise.band_filter`; the gyro, and the accelerometer rather
than its residual against the log's kinematics: that reference, an EKF's position fused with
motion capture in NeuroMHE's logs, filters the motion above ~1 Hz, which the simulator's mocap does
not, so the residual would not compare like for like): the RMS the span *adds* to the band. An
excess rather than a ratio, because the simulator's sensor floor (its vibration and noise) is not
the log's, and a ratio would carry the difference of the floors; the floors cancel in the excess.
The vehicle preset is then flown in the simulator (a hover, :func:`sim.dataset.fly_one`) with a
candidate switched on over a span of the same length, and the same statistic on its flight gives
the candidate's simulated signature ``s_cB(theta)``. Each cell is weighed by the measured flight's
own ``sqrt(P_out)`` (gyro and accelerometer in one sum, each in units of its band's level), and the
match is

    explained = 1 - sum w^2 (r - s)^2 / sum w^2 r^2,    w = 1 / sqrt(P_out,measured)

over the cells (1: the simulated signature is the measured one; 0: no better than no effect).

* Only a candidate that acts over a span can make one: the candidates with the parameters
  ``t_start`` and ``t_end`` (``overhead_downwash``). Every other acts alike inside and outside any
  span, so its simulated signature is 0 and it explains nothing (reported, not simulated).
* The wake is flown with its turbulence (:data:`TURBULENCE_INTENSITY`, a round jet's measured
  axial intensity; the lateral part at :data:`sim.effects.extension.LATERAL_RATIO` of it): the
  steady mean wake changes the force, which these logs cannot replay, and leaves the gyro and the
  accelerometer's bands as they are (its simulated signature is ~0).
* Strength: ``wake_speed`` from a grid (:data:`WAKE_SPEEDS`), refined by a bounded scalar search,
  fitted on the fit split's flights; ``heldout_explained`` is the match on the held-out flights
  with the fitted speed, each at its own span. A claim needs ``heldout_explained >=``
  :data:`MIN_EXPLAINED` (else: unexplained, and the spans still stand). When no fit flight has a
  usable span (one that leaves airborne time outside it), the held-out flights are fitted and
  nothing is held out: ``heldout_explained`` is then NaN and the notes say so.
* Measured: pseudo-real flights of the ``neuromhe`` preset without motors under a 4.0 m/s wake
  (``tests/test_gap_signature.py``): named, 4.28 m/s, held-out explained 0.97. NeuroMHE's
  DMHE_downwash: explained 0.80 at 13.6 m/s, nothing held out (``bench/gap_real.py``).
* The parameters are the simulator's (the preset's mass and inertia, its controller, the wake's
  turbulence model): ``wake_speed`` is the speed that reproduces the measured roll and pitch
  excitation *through that model*, not a measurement of the other vehicle's wake.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flightlog.errors import FlightLogError

from .localise import band_filter
from .phases import segment_phases
from .replay import ReplayResult, replay

__all__ = [
    "MIN_EXPLAINED",
    "SIGNATURE_BANDS",
    "SIGNATURE_CHANNELS",
    "SpanAttribution",
    "SpanSignature",
    "as_attribution",
    "attribute_spans",
    "shrink_of",
    "signature",
    "span_inputs",
]

#: the bands a 50 Hz export and the simulator's 400 Hz IMU both resolve (the localisation's
#: bands below 20 Hz)
SIGNATURE_BANDS: tuple[tuple[str, float, float], ...] = (("1-5", 1.0, 5.0), ("5-20", 5.0, 20.0))
#: the model-free channels a log without motors carries (:mod:`eval.gap.replay`)
SIGNATURE_CHANNELS = ("gyro_x", "gyro_y", "gyro_z", "imu_kinematic_x", "imu_kinematic_y", "imu_kinematic_z")
TURBULENCE_INTENSITY = 0.27  # Hussein, Capp and George 1994: a round jet's centreline u'/U_c
#: m/s, the grid over the candidate's fit range, refined after around its best point
WAKE_SPEEDS = (0.5, 1.0, 2.0, 3.0, 4.5, 6.0, 8.0, 11.0, 15.0, 20.0)
MIN_EXPLAINED = 0.5
SIM_LEAD_S = 12.0  # s of simulated hover before the span (takeoff at ~5 s, settled by ~8 s)
SIM_TAIL_S = 8.0  # s after it
EDGE_S = 1.0  # s left out at either side of a span edge (the ramps and the filters' transients)


@dataclass
class SpanSignature:
    """The signature of one span of one flight: ``cells`` ``(channel, band) -> r`` (module
    docstring), the span ``(t_start, t_end)`` on the flight's clock."""

    flight: str
    t_start: float
    t_end: float
    cells: dict[tuple[str, str], float]
    #: the band's RMS outside the span, per cell: the unit a match weighs the cell in
    scale: dict[tuple[str, str], float] = field(default_factory=dict)


@dataclass
class SpanAttribution:
    """What :func:`attribute_spans` found: ``claims`` (``effect``, ``params``, ``fit_explained``,
    ``heldout_explained``, ``decided_by``), ``tried`` (every candidate, with why it could not make
    a span where so), the signatures, and ``unexplained``."""

    claims: list[dict[str, Any]]
    tried: list[dict[str, Any]]
    fit: list[SpanSignature]
    heldout: list[SpanSignature]
    unexplained: bool
    notes: list[str] = field(default_factory=list)


def signature(result: ReplayResult, t_start: float, t_end: float) -> SpanSignature | None:
    """The span ``[t_start, t_end]``'s signature on the replayed flight ``result`` (module
    docstring); None when inside or outside have too few airborne samples."""
    cells: dict[tuple[str, str], float] = {}
    scale: dict[tuple[str, str], float] = {}
    for ch in SIGNATURE_CHANNELS:
        c = result.channels.get(ch)
        if c is None:
            continue
        t = c.t
        if len(t) < 100:
            continue
        fs = (len(t) - 1) / (t[-1] - t[0])
        ph = segment_phases(result.flight, t)
        air = np.isin(ph.labels, ("hover", "cruise")) & c.valid
        inside = air & (t > t_start + EDGE_S) & (t < t_end - EDGE_S)
        outside = air & ((t < t_start - EDGE_S) | (t > t_end + EDGE_S))
        if inside.sum() < 2 * fs or outside.sum() < 2 * fs:
            continue
        # the raw sensor (the channel's measured side): the kinematic reference of a log (NeuroMHE's
        # EKF position, fused with motion capture) is filtered as the simulator's mocap is not
        x = np.where(c.valid, c.measured - np.mean(c.measured[c.valid]), 0.0)
        for band, lo, hi in SIGNATURE_BANDS:
            if hi > 0.9 * fs / 2.0:
                continue
            y = band_filter(x, fs, lo, hi)
            p_in, p_out = float(np.mean(y[inside] ** 2)), float(np.mean(y[outside] ** 2))
            d = p_in - p_out
            cells[(ch, band)] = math.copysign(math.sqrt(abs(d)), d)
            scale[(ch, band)] = math.sqrt(p_out)
    if not cells:
        return None
    return SpanSignature(result.name, float(t_start), float(t_end), cells, scale)


def _match(real: SpanSignature, sim: SpanSignature | None) -> tuple[float, float]:
    """``(sum (r - s)^2, sum r^2)`` over the cells both have, weighted by the measured flight's
    band RMS outside the span; ``sim`` None: against no effect (``s = 0``)."""
    if sim is None:
        sim = SpanSignature(real.flight, real.t_start, real.t_end, dict.fromkeys(real.cells, 0.0))
    keys = [k for k in real.cells if k in sim.cells and real.scale.get(k, 0.0) > 0.0]
    w = np.array([1.0 / real.scale[k] for k in keys])  # the measured flight's own level outside
    r = np.array([real.cells[k] for k in keys]) * w
    s = np.array([sim.cells[k] for k in keys]) * w
    return float(np.sum((r - s) ** 2)), float(np.sum(r * r))


def _explained(pairs: Sequence[tuple[float, float]]) -> float:
    num = sum(p[0] for p in pairs)
    den = sum(p[1] for p in pairs)
    return 1.0 - num / den if den > 0 else float("nan")


def _simulate(cand, vehicle: str, span_s: float, wake_speed: float, seed: int) -> SpanSignature | None:
    from sim.dataset import GenerateConfig, fly_one

    from .selftest import _deep_merge

    t0 = SIM_LEAD_S
    theta = {"wake_speed": float(wake_speed), "t_start": t0, "t_end": t0 + span_s}
    frag = cand.sim_config(theta, None)
    turb = {"turbulence_intensity": TURBULENCE_INTENSITY, "turbulence_seed": seed}
    frag = _deep_merge(frag, {"vehicle": {cand.name: turb}})
    cfg = GenerateConfig(
        flights=1,
        duration=t0 + span_s + SIM_TAIL_S,
        seed=seed,
        plan="hover",
        effects=frag["effects"],
        vehicle=frag["vehicle"],
        vehicle_preset=vehicle,
    )
    try:
        f = fly_one(cfg, 0, overlap_sensors=False)
    except (ValueError, RuntimeError, FlightLogError):
        return None  # a strength the preset cannot fly (e.g. a wake that pins it to the floor)
    return signature(replay(f, None, list(SIGNATURE_CHANNELS), name="simulated"), t0, t0 + span_s)


def _fit_candidate(
    cand, fit_sig: list[SpanSignature], ho_sig: list[SpanSignature], vehicle: str, seed: int
) -> dict[str, Any]:
    """The strength of span candidate ``cand`` fitted on ``fit_sig``, checked on ``ho_sig``."""
    from scipy.optimize import minimize_scalar

    memo: dict[tuple[int, float], SpanSignature | None] = {}

    def sim(i: int, sigs: list[SpanSignature], w: float) -> SpanSignature | None:
        key = (id(sigs[i]), round(float(w), 4))
        if key not in memo:
            memo[key] = _simulate(cand, vehicle, sigs[i].t_end - sigs[i].t_start, w, seed + i)
        return memo[key]

    def cost(w: float) -> float:
        pairs = [_match(s, m) for i, s in enumerate(fit_sig) if (m := sim(i, fit_sig, w)) is not None]
        return 1.0 - _explained(pairs) if pairs else 1.0

    grid = [(cost(w), w) for w in WAKE_SPEEDS]
    j = int(np.argmin([g[0] for g in grid]))
    lo = WAKE_SPEEDS[max(j - 1, 0)]
    hi = WAKE_SPEEDS[min(j + 1, len(WAKE_SPEEDS) - 1)]
    opts = {"xatol": 0.05, "maxiter": 12}
    best = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options=opts)
    w_fit = float(best.x) if best.fun <= grid[j][0] else float(grid[j][1])
    fit_expl = 1.0 - cost(w_fit)
    pairs, per = [], []
    for i, s in enumerate(ho_sig):
        m = sim(i, ho_sig, w_fit)
        if m is not None:
            pairs.append(_match(s, m))
            per.append((s, m))
    ho_expl = _explained(pairs) if pairs else float("nan")
    fit_pairs = [_match(s, sim(i, fit_sig, w_fit)) for i, s in enumerate(fit_sig)]
    per_flight = [_explained([p]) for p in (pairs or []) + fit_pairs]
    # the cells that decided: the measured ones largest in size, with the simulated beside (both in
    # units of the measured band's RMS outside the span)
    real, simulated = per[0] if per else (fit_sig[0], sim(0, fit_sig, w_fit))
    unit = {k: v for k, v in real.scale.items() if v > 0.0}
    top = sorted(unit, key=lambda k: -abs(real.cells[k] / unit[k]))[:4]
    nan = float("nan")
    decided = [
        f"{c} {b}: measured {real.cells[(c, b)] / unit[(c, b)]:+.2f}, simulated "
        f"{(simulated.cells.get((c, b), nan) if simulated else nan) / unit[(c, b)]:+.2f}"
        for c, b in top
    ]
    entry = {
        "effect": cand.name,
        "params": {"wake_speed": w_fit, "turbulence_intensity": TURBULENCE_INTENSITY},
        "fit_explained": fit_expl,
        "heldout_explained": ho_expl,
        "decided_by": decided,
        "grid": [{"wake_speed": w, "fit_explained": 1.0 - c} for c, w in grid],
        "per_flight": per_flight,
        "pairs": pairs or fit_pairs,
        # every cell of the flight the figures name: (channel, band, measured, simulated), in units
        # of the measured band's RMS outside the span (the report's signature figure)
        "cells": [
            (
                c,
                b,
                real.cells[(c, b)] / unit[(c, b)],
                (simulated.cells.get((c, b), nan) if simulated else nan) / unit[(c, b)],
            )
            for c, b in sorted(unit)
        ],
        "cells_flight": real.flight,
    }
    return entry


def attribute_spans(
    fit: Sequence[tuple[ReplayResult, float, float]],
    heldout: Sequence[tuple[ReplayResult, float, float]],
    vehicle: str,
    candidates: Sequence[str] | None = None,
    seed: int = 0,
    log: Callable[[str], None] | None = None,
) -> SpanAttribution:
    """Match the departure spans ``(result, t_start, t_end)`` of the fit and held-out flights
    against the candidates' simulated signatures (module docstring)."""

    from .candidates import CANDIDATES

    fit_sig = [s for s in (signature(r, a, b) for r, a, b in fit) if s is not None]
    ho_sig = [s for s in (signature(r, a, b) for r, a, b in heldout) if s is not None]
    tried: list[dict[str, Any]] = []
    claims: list[dict[str, Any]] = []
    notes: list[str] = []
    swapped = not fit_sig and bool(ho_sig)
    if swapped:
        # e.g. a span that covers the whole airborne time: the fit split has no signature, so the
        # held-out flights are fitted instead, and nothing is held out (said in the notes)
        notes.append(
            "no fit flight has a span with airborne time inside and outside it: fitted on the "
            f"held-out flights ({', '.join(s.flight for s in ho_sig)}), nothing held out"
        )
        fit_sig, ho_sig = ho_sig, []
    if not fit_sig:
        notes.append("no flight has a span with airborne time inside and outside it")
        return SpanAttribution([], [], fit_sig, ho_sig, True, notes)
    names = list(candidates) if candidates is not None else list(CANDIDATES)
    for name in names:
        cand = CANDIDATES[name]
        pnames = {p.name for p in cand.params}
        if not {"t_start", "t_end", "wake_speed"} <= pnames:
            why = (
                "acts alike inside and outside any span (no t_start, t_end): its simulated signature is 0"
                if not {"t_start", "t_end"} <= pnames
                else "a span candidate without a wake_speed strength"
            )
            tried.append({"effect": name, "why": why})
            continue
        entry = _fit_candidate(cand, fit_sig, ho_sig, vehicle, seed)
        tried.append(entry)
        ho_expl, fit_expl = entry["heldout_explained"], entry["fit_explained"]
        if log:
            log(
                f"span signature {name}: wake_speed {entry['params']['wake_speed']:.2f} m/s, "
                f"fit {fit_expl:.3f}, held out {ho_expl:.3f}"
            )
        score = ho_expl if np.isfinite(ho_expl) else fit_expl
        if score >= MIN_EXPLAINED:
            claims.append(entry)
    claims.sort(key=lambda c: -(c["heldout_explained"] if np.isfinite(c["heldout_explained"]) else -1))
    if not ho_sig and not swapped:
        notes.append("no held-out flight with a usable span: the figures rest on the fit flights")
    return SpanAttribution(claims[:1], tried, fit_sig, ho_sig, not claims, notes)


def span_inputs(results: Sequence[ReplayResult], spans) -> list[tuple[ReplayResult, float, float]]:
    """Per flight of ``results``, its strongest departure span (largest CUSUM peak) on a
    signature channel (:data:`SIGNATURE_CHANNELS`) of the localisation's ``spans``."""
    out = []
    for r in results:
        mine = [s for s in spans if s.flight == r.name and s.channel in SIGNATURE_CHANNELS]
        if mine:
            s = max(mine, key=lambda s: s.peak)
            out.append((r, float(s.t_start), float(s.t_end)))
    return out


def as_attribution(sa: SpanAttribution):
    """The :class:`eval.gap.attribute.Attribution` of a span attribution (the claims as
    :class:`~eval.gap.attribute.Claim`; ``confidence``: the share of the flights whose own match
    with the fitted strength reaches :data:`MIN_EXPLAINED`; ``heldout_explained`` NaN when no
    flight was held out, the claim then resting on ``fit_explained``)."""
    from .attribute import Attribution, Claim

    claims = []
    for c in sa.claims:
        per = c.get("per_flight", [])
        conf = float(np.mean([x >= MIN_EXPLAINED for x in per])) if per else float("nan")
        claims.append(
            Claim(
                effect=c["effect"],
                params=dict(c["params"]),
                rotor=None,
                rotor_index=None,
                # NaN (null in summary.json) when nothing was held out: the fit's figure is not one
                heldout_explained=float(c["heldout_explained"]),
                confidence=conf,
                param_ci={},
                decided_by=list(c["decided_by"]),
                runner_up=None,
                fit_explained=float(c["fit_explained"]),
            )
        )
    tried = [t for t in sa.tried if "why" not in t]
    skipped = {t["effect"]: t["why"] for t in sa.tried if "why" in t}
    return Attribution(
        claims=claims,
        unexplained=sa.unexplained,
        tried=tried,
        channels=[f"{c} (span signature)" for c in SIGNATURE_CHANNELS],
        skipped=skipped,
    )


def shrink_of(sa: SpanAttribution) -> dict[str, Any]:
    """The shrink (``metric, before, after, ratio``) of a span attribution: the weighted distance
    of the held-out spans' signatures (the fit ones when nothing is held out) from no effect
    (before) and from the claim's simulated signature (after)."""
    which = "held-out" if sa.heldout else "fit"
    best = sa.claims[0] if sa.claims else None
    before = after = float("nan")
    if best is not None and best.get("pairs"):
        before = math.sqrt(sum(p[1] for p in best["pairs"]))
        after = math.sqrt(sum(p[0] for p in best["pairs"]))
    elif sa.heldout or sa.fit:
        sigs = sa.heldout or sa.fit
        before = after = math.sqrt(sum(_match(s, None)[1] for s in sigs))
    return {
        "metric": f"span signature distance of the {which} flights (band RMS excess inside the span "
        "over outside, in units of the band's RMS outside; gyro and accelerometer, 1-5 and 5-20 Hz)",
        "before": before,
        "after": after,
        "ratio": after / before if before > 0 else float("nan"),
    }
