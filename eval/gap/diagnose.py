"""The gap diagnosis as a library (issue 17): read, split, calibrate, replay, localise, attribute,
shrink. ``aio gap`` (:mod:`eval.cli_gap`) is a thin command over :func:`diagnose`.

Stages (:data:`STAGES`, each reported to ``progress``):

1. **read** -- every PATH (a log any :func:`flightlog.readers.read_flight` format takes, or a folder
   of them; a folder that is itself one log, a ulog2csv export or a DIDO sequence, is one flight),
   the diagnosed flights (``--real``) and the reference flights (``--reference``, known nominal).
   Files of a folder that are no flight log are skipped and listed; a PATH given by name that is no
   log is an error. The vehicle preset is loaded (an unknown name is an error).
2. **split** -- the diagnosed flights into a *fit* split and a *held-out* split, by flight: sorted
   by their path, the flights at odd positions (2nd, 4th, ...) are held out, the others fitted, so
   two flights give one of each and the split never depends on the data. With one diagnosed flight
   it is cut in time at the middle of its airborne part: the first half is fitted, the second held
   out (:attr:`Diagnosis.split_note` says so). ``heldout=`` overrides the rule with explicit names.
   Flights without the motor stream the model needs are kept out of both (listed with the reason).
3. **calibrate** -- the nominal model (:func:`eval.gap.replay.fit_nominal`: thrust coefficient per
   unit mass ``k_T``, linear drag, motor shares) fitted on the reference flights, or on the fit
   split when there are none, *before* any gap is claimed (:func:`calibrate`), with its
   uncertainty: a bootstrap over the calibration flights (``n_boot`` refits on flights drawn with
   replacement: standard error and 5-95 % interval of each parameter) and the per-flight spread
   (each flight fitted alone). With one calibration flight the bootstrap runs over four time blocks
   of it (a lower bound: blocks of one flight share its battery and day). Also estimated where the
   logs tell them: the thrust response lag (a first-order lag between the commanded and the
   measured thrust: the motor time constant plus any filtering of the measured force) and the
   noise levels (each channel's high-passed residual, and the IMU on the floor with the motors
   off). Not separable from these logs: the mass (the force is fitted per unit mass) and the torque
   coefficient (no yaw-moment channel); both are said so in the calibration's ``not_fitted``.
   Without reference flights, the motor shares stay at the preset's ``1 / K`` (its rotors are
   identical): a per-rotor deviation fitted on the diagnosed flights themselves would absorb the
   very effect the diagnosis looks for.
4. **replay** -- every channel of :data:`eval.gap.replay.CHANNELS` along every flight.
5. **localise** -- :func:`eval.gap.localise.localise`, diagnosed (both splits) against the
   reference (else the held-out against the fit split).
6. **attribute** -- :func:`eval.gap.attribute.attribute` on the fit / held-out splits, with the
   reference replays for the noise levels and the rotor labels of the logs
   (:func:`eval.gap.rotors.rotor_map`). When that module is not importable, the stage is skipped
   and :attr:`Diagnosis.notes` says "attribution unavailable"; no claim is made. Flights without
   a motor stream have no nominal model to replay: their strongest departure spans are compared
   with the span candidates' simulated signatures instead (:mod:`eval.gap.signature`, the vehicle
   preset flown in the simulator).
7. **shrink** -- the held-out residual before and after subtracting the claimed effects' deltas
   (:func:`eval.gap.attribute.subtract`, :func:`eval.gap.attribute.shrink`); per channel in
   :attr:`Diagnosis.shrink_per_channel`; without motors the span signatures' distance
   (:func:`eval.gap.signature.shrink_of`).

:meth:`Diagnosis.summary` is the ``summary.json`` of issue 17 item 8, exactly the keys
``calibration, localisation, attribution, unexplained, shrink``.

Not done here: the downstream half of item 6 (a network pretrained on simulated flights without
and with the claimed effect, evaluated on the real flights). The pieces exist: each claim's
:meth:`Candidate.sim_config` is the ``aio generate --config`` fragment that flies the effect with
the fitted parameters (a per-rotor claim's ``rotor_index`` is the simulator's index); ``aio train
--features motors=...,attitude=mocap,anemometer=none,battery=none`` trains on a log's inputs; and
``aio predict`` runs a model on a real log (its ``network`` stream, scored against the log's
``mocap``). The step would generate two datasets of the vehicle
preset (nominal, and nominal plus the claims), train the same network on each, and report both
errors on the held-out real flights.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightlog import Flight
from flightlog.errors import FlightLogError, FormatError
from flightlog.readers import detect_format, read_flight

from ..json_safe import json_safe
from .localise import Localisation, band_filter, localise
from .phases import motor_input, segment_phases
from .replay import (
    NominalModel,
    ReplayResult,
    _input_values,
    _needs_force,
    fit_nominal,
    measured_specific_force,
    measured_specific_force_norm,
    replay,
)
from .rotors import RotorMap, log_labels, rotor_map

STAGES = ("read", "split", "calibrate", "replay", "localise", "attribute", "shrink")
SUMMARY_KEYS = ("calibration", "localisation", "attribution", "unexplained", "shrink")
#: localisation entries written to the summary: every claimed cell (at most this many) ...
MAX_SUMMARY_CELLS = 200
#: ... or, when no cell is claimed, the top cells (their scores show they are below the threshold)
MIN_SUMMARY_CELLS = 10


class GapInputError(FlightLogError):
    """Bad input to the gap diagnosis (no flight in a folder, unknown vehicle, no usable flight)."""


# --------------------------------------------------------------------------------------------
# read
# --------------------------------------------------------------------------------------------
@dataclass
class LoadedFlight:
    name: str  # the path it was read from
    flight: Flight


def _log_format(path: Path) -> str:
    """The reader format of ``path``, or "unknown" (a probe: anything unreadable is not a log)."""
    try:
        return detect_format(path)
    except Exception:  # a folder's file no reader recognises (or cannot open) is skipped, listed
        return "unknown"


def _scan(folder: Path, depth: int) -> tuple[list[Path], list[str]]:
    """Logs in ``folder`` down to ``depth`` levels: files any reader takes, and folders that are one
    log (a ulog2csv export, a DIDO sequence); files no reader takes are returned as skipped."""
    logs: list[Path] = []
    skipped: list[str] = []
    for child in sorted(folder.iterdir()):
        if child.name.startswith("."):
            continue
        if child.is_dir():
            if _log_format(child) != "unknown":
                logs.append(child)
            elif depth > 1:
                sub, sk = _scan(child, depth - 1)
                logs += sub
                skipped += sk
            continue
        kind = _log_format(child)
        if kind == "unknown":
            skipped.append(str(child))
        elif kind != "px4-csv":  # a ulog2csv file alone: read with its folder, never by itself
            logs.append(child)
    return logs, skipped


def read_paths(
    paths: Sequence[str | os.PathLike[str]], what: str = "--real"
) -> tuple[list[LoadedFlight], list[str]]:
    """Flights of ``paths`` (module docstring, stage 1) and the files of folders that were skipped.

    A PATH that does not exist, or a file given by name that no reader takes, raises the reader's
    :class:`~flightlog.errors.FormatError`; a folder holding no flight raises
    :class:`GapInputError`."""
    out: list[LoadedFlight] = []
    skipped: list[str] = []
    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise FormatError(f"{raw}: no such file or folder ({what})")
        if p.is_file() or _log_format(p) != "unknown":
            out.append(LoadedFlight(str(p), read_flight(p)))
            continue
        logs, sk = _scan(p, depth=2)
        if not logs:
            raise GapInputError(f"{raw}: no flight log in this folder or its subfolders ({what})")
        out += [LoadedFlight(str(x), read_flight(x)) for x in logs]
        skipped += sk
    return out, skipped


def check_vehicle(name: str) -> Any:
    """The vehicle preset (or TOML file) ``name``; :class:`GapInputError` naming the presets."""
    from sim.vehicle import load_vehicle, vehicle_presets

    try:
        return load_vehicle(name)
    except FlightLogError as exc:
        text = " ".join(str(exc).split())
        if "known:" not in text:
            text += f" (presets: {', '.join(vehicle_presets())})"
        raise GapInputError(f"--vehicle {name}: {text}") from None


# --------------------------------------------------------------------------------------------
# split
# --------------------------------------------------------------------------------------------
@dataclass
class Split:
    fit: list[LoadedFlight]
    heldout: list[LoadedFlight]
    excluded: dict[str, str]  # name -> reason
    note: str


def _airborne_span(flight: Flight) -> tuple[float, float]:
    ph = segment_phases(flight)
    air = ph.labels != "floor"
    if not air.any():
        return flight.t_start, flight.t_end
    return float(ph.t[air][0]), float(ph.t[air][-1])


def split_flights(flights: Sequence[LoadedFlight], heldout: Sequence[str] | None = None) -> Split:
    """Fit / held-out split by flight (module docstring, stage 2)."""
    order = sorted(flights, key=lambda lf: lf.name)
    if heldout:
        keys = [str(h) for h in heldout]

        def held(name: str) -> bool:
            return any(k == name or k in name for k in keys)

        fit = [lf for lf in order if not held(lf.name)]
        ho = [lf for lf in order if held(lf.name)]
        if not ho or not fit:
            raise GapInputError(f"held-out selection {keys} leaves an empty fit or held-out split")
        return Split(fit, ho, {}, f"held out as asked: {', '.join(lf.name for lf in ho)}")
    if len(order) == 1:
        lf = order[0]
        a0, a1 = _airborne_span(lf.flight)
        tm = 0.5 * (a0 + a1)
        first = LoadedFlight(f"{lf.name}[t<{tm:.2f}s]", lf.flight.slice(None, tm))
        second = LoadedFlight(f"{lf.name}[t>={tm:.2f}s]", lf.flight.slice(tm, None))
        return Split(
            [first],
            [second],
            {},
            f"one diagnosed flight: split in time at t = {tm:.2f} s (the middle of its airborne part); "
            "the first half is fitted, the second held out",
        )
    fit = [lf for i, lf in enumerate(order) if i % 2 == 0]
    ho = [lf for i, lf in enumerate(order) if i % 2 == 1]
    return Split(
        fit,
        ho,
        {},
        f"{len(order)} diagnosed flights sorted by path: odd positions (2nd, 4th, ...) held out "
        f"({len(ho)}), the others fitted ({len(fit)})",
    )


# --------------------------------------------------------------------------------------------
# calibrate
# --------------------------------------------------------------------------------------------
@dataclass
class Calibration:
    """The calibrated nominal model and the uncertainty of each fitted parameter."""

    model: NominalModel | None
    params: dict[str, dict[str, Any]]  # name -> value, unit, std (bootstrap), ci, per_flight, per_flight_std
    noise: dict[str, dict[str, Any]]  # channel -> std (and per flight)
    not_fitted: dict[str, str]  # parameter -> why
    fitted_on: list[str]
    method: str
    n_boot: int

    def to_summary(self) -> dict[str, Any]:
        return {
            "model": None if self.model is None else json_safe(self.model.to_dict()),
            "params": json_safe(self.params),
            "noise": json_safe(self.noise),
            "not_fitted": dict(self.not_fitted),
            "fitted_on": list(self.fitted_on),
            "uncertainty": self.method,
            "n_boot": self.n_boot,
        }


def _model_vector(m: NominalModel, labels: Sequence[str]) -> dict[str, float]:
    """The fitted parameters by name; a motor share is named by the log's label of its column."""
    out = {"thrust_coefficient": m.thrust_coefficient}
    for ax, d in zip("xyz", m.linear_drag, strict=True):
        out[f"linear_drag_{ax}"] = d
    for i, s in enumerate(m.motor_share):
        out[f"motor_share_{labels[i] if i < len(labels) else i + 1}"] = s
    for unit, shares in sorted(m.motor_share_by_airframe.items()):  # each airframe's own nominal
        for i, s in enumerate(shares):
            out[f"motor_share_{labels[i] if i < len(labels) else i + 1}_{unit}"] = s
    return out


def _units(m: NominalModel, labels: Sequence[str]) -> dict[str, str]:
    u = "m/s^2 per (rad/s)^2" if m.input == "esc.rpm" else f"m/s^2 per ({m.input})^2"
    out = {"thrust_coefficient": u}
    for ax in "xyz":
        out[f"linear_drag_{ax}"] = "1/s"
    for i in range(len(m.motor_share)):
        out[f"motor_share_{labels[i] if i < len(labels) else i + 1}"] = "1"
    for unit, shares in sorted(m.motor_share_by_airframe.items()):
        for i in range(len(shares)):
            out[f"motor_share_{labels[i] if i < len(labels) else i + 1}_{unit}"] = "1"
    return out


def _time_blocks(flight: Flight, n: int = 4) -> list[Flight]:
    a0, a1 = _airborne_span(flight)
    edges = np.linspace(a0, a1, n + 1)
    return [flight.slice(float(edges[i]), float(edges[i + 1])) for i in range(n)]


def _fit_quiet(flights: Sequence[Flight], vehicle: str | None) -> NominalModel | None:
    try:
        return fit_nominal(flights, vehicle=vehicle)
    except ValueError:
        return None


def _reference_channels_only(fit_r, ho_r, ref_r):
    """``(fit_r, ho_r, dropped)``: the diagnosed flights' replays without the channels that no
    reference flight replays (e.g. the moment channels of a log whose gyro its reference logs do
    not carry): with reference flights the noise, the flight-to-flight offsets and the gap's
    departure are all measured against them, so a channel they lack has no nominal to depart
    from. Each dropped channel goes to the replay's ``skipped`` with the reason."""
    from .replay import ReplayResult

    have = set().union(*(r.channels for r in ref_r))
    dropped = sorted({c for r in list(fit_r) + list(ho_r) for c in r.channels} - have)
    if not dropped:
        return fit_r, ho_r, []
    why = "replayed on no reference flight (no nominal flight to compare with)"

    def strip(r):
        return ReplayResult(
            r.name,
            r.flight,
            {c: v for c, v in r.channels.items() if c in have},
            {**r.skipped, **{c: why for c in r.channels if c not in have}},
        )

    return [strip(r) for r in fit_r], [strip(r) for r in ho_r], dropped


def _t0(name: str, sp) -> float:
    """The start time of the diagnosed flight ``name`` (for times in a note), 0 when not found."""
    for lf in sp.fit + sp.heldout:
        if lf.name == name:
            return float(lf.flight.t_start)
    return 0.0


def _per_channel_shrink(mod, before, after, reference) -> list[dict[str, Any]]:
    """The shrink's metric channel by channel, over every channel of the held-out flights (not
    only the claims' signature channels the headline figure pools): where the claims leave a
    residual above the noise, e.g. a channel the claimed effect does not touch. Largest
    ``after`` first."""
    if not before:
        return []
    chans = sorted(set.intersection(*[set(r.channels) for r in list(before) + list(after)]))
    rows = []
    for ch in chans:
        r = mod.shrink(before, after, channels=[ch], reference=reference)
        if not np.isfinite(r["before"]):
            continue
        # whether the claims' signature reaches this channel at all (else after == before: e.g.
        # the motor shares, which are the replay's inputs, or a moment a wind does not predict)
        acts = any(
            not np.array_equal(b.channels[ch].residual, a.channels[ch].residual)
            for b, a in zip(before, after, strict=True)
        )
        rows.append(
            {"channel": ch, "before": r["before"], "after": r["after"], "ratio": r["ratio"], "acts": acts}
        )
    return sorted(rows, key=lambda r: (not r["acts"], -r["after"]))


def thrust_lag(
    flight: Flight, model: NominalModel, taus: np.ndarray | None = None
) -> tuple[float, float] | None:
    """The first-order lag ``tau`` (s) between ``k_T sum u_i^2`` and the measured thrust per mass
    (``-f_z`` with a full attitude, else ``|f|``) that fits best on the airborne samples, and the
    relative improvement of the residual variance over ``tau = 0``; None without the streams.

    Model: ``T_meas(t) = k LP_tau[sum u^2](t) + c`` (``k``, ``c`` by least squares for each ``tau``
    of the grid, default 0..0.3 s in 5 ms; LP the exact discretisation of ``1 / (tau s + 1)`` on the
    measured clock). The lag holds the motor time constant and any filtering of the measured force
    (a state estimate's acceleration is filtered; an IMU's much less)."""
    if motor_input(flight) is None or model.input.split(".")[0] != "esc":
        return None
    if _needs_force(flight) is None:
        t, f, _ = measured_specific_force(flight)
        y = -f[:, 2]
    else:
        m = measured_specific_force_norm(flight)
        if m is None:
            return None
        t, y = m
    if len(t) < 100:
        return None
    fs = (len(t) - 1) / (t[-1] - t[0])
    tu = t[0] + np.arange(len(t)) / fs
    yu = np.interp(tu, t, y)
    try:
        u = _input_values(flight, model.input, tu)
    except KeyError:
        return None
    s = np.sum(u * u, axis=1)
    air = segment_phases(flight, tu).labels != "floor"
    if air.sum() < 100:
        return None
    # the measured force is noisy well above the motor bandwidth: compare below 10 Hz
    if fs > 25:
        yu = band_filter(yu, fs, 0.0, min(10.0, 0.45 * fs))
    grid = np.arange(0.0, 0.3001, 0.005) if taus is None else taus
    best = (0.0, np.inf)
    var0 = None
    for tau in grid:
        if tau <= 0:
            sf = s
        else:
            a = np.exp(-1.0 / (fs * tau))
            from scipy.signal import lfilter

            sf = lfilter([1 - a], [1, -a], s - s[0]) + s[0]
        A = np.stack([sf[air], np.ones(int(air.sum()))], 1)
        sol, *_ = np.linalg.lstsq(A, yu[air], rcond=None)
        r = yu[air] - A @ sol
        v = float(np.mean(r * r))
        if var0 is None:
            var0 = v
        if v < best[1]:
            best = (float(tau), v)
    return best[0], (1.0 - best[1] / var0) if var0 else 0.0


def _floor_noise(flight: Flight) -> dict[str, float]:
    """Std of the IMU on the floor with the motors off, per axis (its white noise plus quantisation)."""
    if "imu" not in flight:
        return {}
    imu = flight["imu"]
    ph = segment_phases(flight, imu.t)
    floor = ph.labels == "floor"
    mot = motor_input(flight)
    if mot is not None:
        _, tm, u = mot
        floor &= np.interp(imu.t, tm, np.max(u, axis=1)) <= 1e-6
    out = {}
    if floor.sum() < 50:
        return out
    for fname in ("accel", "gyro"):
        if fname in imu.fields:
            x = np.asarray(imu.fields[fname], float)[floor]
            for j, ax in enumerate("xyz"):
                out[f"imu.{fname}_{ax}"] = float(np.std(x[:, j]))
    return out


def calibrate(
    flights: Sequence[LoadedFlight],
    vehicle: str | None,
    *,
    fit_shares: bool = True,
    n_boot: int = 100,
    seed: int = 0,
) -> Calibration:
    """The nominal model with its uncertainty (module docstring, stage 3)."""
    usable = [lf for lf in flights if motor_input(lf.flight) is not None]
    not_fitted: dict[str, str] = {
        "mass": "not separable from force and motor logs: the thrust is fitted per unit mass (k_T); "
        "the preset's mass only scales the parasitic drag",
        "torque_coefficient": "not fitted: no yaw-moment channel in the replay",
    }
    if not usable:
        names = ", ".join(lf.name for lf in flights)
        not_fitted["thrust_coefficient"] = f"no motor stream (esc.command/rpm/pwm) in {names}"
        noise = {}
        for lf in flights:
            for k, v in _floor_noise(lf.flight).items():
                noise.setdefault(k, {"per_flight": []})["per_flight"].append(v)
        for v in noise.values():
            v["std"] = float(np.median(v["per_flight"]))
            v["source"] = "IMU on the floor, motors off"
        return Calibration(None, {}, noise, not_fitted, [lf.name for lf in flights], "none", 0)
    base = fit_nominal([lf.flight for lf in usable], vehicle=vehicle)
    k = len(base.motor_share)
    if not fit_shares:
        base.motor_share = tuple([1.0 / k] * k)
        base.motor_share_by_airframe = {}
        base.notes.append("motor shares kept at the preset's 1/K (no reference flights)")
        not_fitted["motor_share"] = (
            "kept at the preset's 1/K: without reference flights, shares fitted on the diagnosed "
            "flights would absorb a per-rotor effect"
        )
    base.fitted_on = [lf.name for lf in usable]
    labels = log_labels(usable[0].flight)[0]
    vec = _model_vector(base, labels)
    units = _units(base, labels)
    rng = np.random.default_rng(seed)
    # units of resampling: the flights, or time blocks of a single flight
    if len(usable) >= 2:
        units_fl = [[lf.flight] for lf in usable]
        method = f"bootstrap over the {len(usable)} calibration flights ({n_boot} refits)"
    else:
        units_fl = [[b] for b in _time_blocks(usable[0].flight, 4)]
        method = (
            f"bootstrap over 4 time blocks of the one calibration flight ({n_boot} refits; a lower "
            "bound: the blocks share one battery and day)"
        )
    boots: dict[str, list[float]] = {n: [] for n in vec}
    for _ in range(n_boot if len(units_fl) >= 2 else 0):
        pick = rng.integers(0, len(units_fl), len(units_fl))
        m = _fit_quiet([f for i in pick for f in units_fl[i]], vehicle)
        if m is None or len(m.motor_share) != k:
            continue
        for n_, v in _model_vector(m, labels).items():
            boots[n_].append(v)
    per_flight: dict[str, list[float]] = {n: [] for n in vec}
    for u in units_fl:
        m = _fit_quiet(u, vehicle)
        if m is None or len(m.motor_share) != k:
            continue
        for n_, v in _model_vector(m, labels).items():
            per_flight[n_].append(v)
    params: dict[str, dict[str, Any]] = {}
    for n_, v in vec.items():
        if n_.startswith("motor_share") and not fit_shares:
            continue
        b = np.asarray(boots[n_])
        pf = np.asarray(per_flight[n_])
        entry = {
            "value": float(v),
            "unit": units[n_],
            "std": float(np.std(b, ddof=1)) if len(b) > 1 else None,
            "ci": [float(np.percentile(b, 5)), float(np.percentile(b, 95))] if len(b) > 1 else None,
            "per_flight": pf.tolist(),
            "per_flight_std": float(np.std(pf, ddof=1)) if len(pf) > 1 else None,
        }
        if n_.startswith("linear_drag") and v == 0.0 and (len(b) == 0 or np.all(b == 0)):
            entry["note"] = "0: the calibration flights are too slow along this axis to tell it"
        elif n_ == f"linear_drag_{base.drag_by_symmetry}":
            other = "yx"["xy".index(base.drag_by_symmetry)]
            entry["note"] = (
                f"not flown along this axis: linear_drag_{other}'s value, by the airframe's symmetry "
                "(a quad-x's rotor drag is the same along x and y)"
            )
        params[n_] = entry
    # thrust response lag
    lags = [thrust_lag(lf.flight, base) for lf in usable]
    lags = [x for x in lags if x is not None]
    if lags:
        tl = np.array([x[0] for x in lags])
        params["thrust_lag"] = {
            "value": float(np.median(tl)),
            "unit": "s",
            "std": float(np.std(tl, ddof=1)) if len(tl) > 1 else None,
            "ci": [float(np.percentile(tl, 5)), float(np.percentile(tl, 95))] if len(tl) > 1 else None,
            "per_flight": tl.tolist(),
            "per_flight_std": float(np.std(tl, ddof=1)) if len(tl) > 1 else None,
            "variance_explained_gain": float(np.median([x[1] for x in lags])),
            "note": "first-order lag between commanded and measured thrust (motor time constant plus "
            "any filtering of the measured force); reported, not applied in the replay",
        }
        if vehicle:
            try:
                from sim.vehicle import load_vehicle

                params["thrust_lag"]["preset_tau_up"] = float(load_vehicle(vehicle).motor.tau_up)
            except Exception:  # a preset without a motor section: nothing to compare with
                pass
    else:
        not_fitted["thrust_lag"] = "no airborne samples with both the motor input and a measured force"
    # noise levels: the calibration replays' high-passed residual; the IMU on the floor
    noise: dict[str, dict[str, Any]] = {}
    for lf in usable:
        r = replay(lf.flight, base)
        for cname, ch in r.channels.items():
            if ch.valid.sum() < 100:
                continue
            fs = (len(ch.t) - 1) / (ch.t[-1] - ch.t[0])
            if fs < 12:
                continue
            hp = band_filter(np.where(ch.valid, ch.residual, 0.0), fs, 5.0, 0.45 * fs)
            noise.setdefault(cname, {"unit": ch.unit, "per_flight": []})["per_flight"].append(
                float(np.std(hp[ch.valid]))
            )
        for k2, v in _floor_noise(lf.flight).items():
            noise.setdefault(k2, {"unit": "m/s^2" if "accel" in k2 else "rad/s", "per_flight": []})[
                "per_flight"
            ].append(v)
    for k2, v in noise.items():
        v["std"] = float(np.median(v["per_flight"]))
        v["source"] = "IMU on the floor, motors off" if k2.startswith("imu.") else "residual above 5 Hz"
    return Calibration(base, params, noise, not_fitted, base.fitted_on, method, n_boot)


# --------------------------------------------------------------------------------------------
# the pipeline
# --------------------------------------------------------------------------------------------
@dataclass
class Diagnosis:
    vehicle: str | None
    real: list[str]
    reference: list[str]
    split: Split
    calibration: Calibration
    fit: list[ReplayResult]
    heldout: list[ReplayResult]
    references: list[ReplayResult]
    localisation: Localisation | None
    attribution: Any  # eval.gap.attribute.Attribution or None
    shrink: dict[str, Any]
    rotors: RotorMap | None
    skipped_files: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    stage_seconds: dict[str, float] = field(default_factory=dict)
    # the shrink's metric channel by channel (_per_channel_shrink): the report's, not summary.json's
    # (whose "shrink" keys are a contract)
    shrink_per_channel: list[dict[str, Any]] = field(default_factory=list)

    @property
    def split_note(self) -> str:
        return self.split.note

    def localisation_summary(self) -> list[dict[str, Any]]:
        if self.localisation is None:
            return []
        claimed = self.localisation.summary(top=MAX_SUMMARY_CELLS, claimed_only=True)
        return claimed if claimed else self.localisation.summary(top=MIN_SUMMARY_CELLS)

    def summary(self) -> dict[str, Any]:
        """``summary.json`` (issue 17 item 8): exactly :data:`SUMMARY_KEYS`."""
        attr = self.attribution.to_summary() if self.attribution is not None else []
        unexplained = bool(self.attribution.unexplained) if self.attribution is not None else True
        return {
            "calibration": self.calibration.to_summary(),
            "localisation": json_safe(self.localisation_summary()),
            "attribution": json_safe(attr),
            "unexplained": unexplained,
            "shrink": json_safe(self.shrink),
        }

    def skipped_channels(self) -> dict[str, str]:
        out: dict[str, str] = {}
        for r in self.fit + self.heldout + self.references:
            for k, v in r.skipped.items():
                out.setdefault(k, f"{r.name}: {v}")
        return out


def _with_vehicle(lf: LoadedFlight, vehicle: str) -> LoadedFlight:
    """``lf`` with ``metadata["vehicle_preset"]`` set to ``vehicle`` (a new Flight; the streams are
    shared), unless the flight names its preset already."""
    if lf.flight.metadata.get("vehicle_preset"):
        return lf
    return LoadedFlight(
        lf.name, Flight(lf.flight.streams, {**lf.flight.metadata, "vehicle_preset": str(vehicle)})
    )


def _attribution_api():
    try:
        from . import attribute as mod
    except ImportError as exc:
        return None, f"attribution unavailable (eval.gap.attribute not importable: {exc})"
    missing = [n for n in ("attribute", "subtract", "shrink") if not hasattr(mod, n)]
    if missing:
        return None, f"attribution unavailable (eval.gap.attribute lacks {', '.join(missing)})"
    return mod, None


def _weighted_rms(results: Sequence[ReplayResult], noise: dict[str, dict[str, Any]]) -> tuple[str, float]:
    """Fallback gap metric without the attribution module: the rms of the held-out residual over
    the channels replayed, each divided by its noise level (the calibration's)."""
    tot, n = 0.0, 0
    for r in results:
        for cname, ch in r.channels.items():
            s = (noise.get(cname) or {}).get("std")
            if not s or ch.valid.sum() == 0:
                continue
            x = ch.residual[ch.valid] / s
            tot += float(np.sum(x * x))
            n += int(x.size)
    return "heldout_residual_rms_over_noise", float(np.sqrt(tot / n)) if n else float("nan")


def diagnose(
    real: Sequence[str | os.PathLike[str]],
    reference: Sequence[str | os.PathLike[str]] = (),
    vehicle: str | None = None,
    *,
    heldout: Sequence[str] | None = None,
    n_boot: int = 100,
    attribution_boot: int = 100,
    seed: int = 0,
    candidates: Sequence[str] | None = None,
    progress: Callable[[str], None] | None = None,
    flights: tuple[Sequence[LoadedFlight], Sequence[LoadedFlight]] | None = None,
    skipped_files: Sequence[str] = (),
    vehicle_params: Any = None,
) -> Diagnosis:
    """Run the diagnosis (module docstring). ``flights`` = (diagnosed, reference) already read by
    :func:`read_paths` (stage 1's reading is then skipped; ``skipped_files`` its skipped files,
    ``vehicle_params`` the loaded preset)."""

    seconds: dict[str, float] = {}
    clock = {"name": None, "t": time.perf_counter()}

    def stage(name: str) -> None:
        now = time.perf_counter()
        if clock["name"] is not None:
            seconds[clock["name"]] = now - clock["t"]
        clock.update(name=name, t=now)
        if progress is not None:
            progress(name)

    notes: list[str] = []
    if candidates is not None:
        from .candidates import CANDIDATES

        unknown = [c for c in candidates if c not in CANDIDATES]
        if unknown:
            raise GapInputError(
                f"--candidates: unknown candidate {', '.join(unknown)} (known: {', '.join(CANDIDATES)})"
            )
    stage("read")
    vparams = vehicle_params if vehicle_params is not None else check_vehicle(vehicle) if vehicle else None
    if flights is not None:
        diag, refs = list(flights[0]), list(flights[1])
        skipped = list(skipped_files)
    else:
        diag, s1 = read_paths(real, "--real")
        refs, s2 = read_paths(reference, "--reference") if reference else ([], [])
        skipped = s1 + s2
    if not diag:
        raise GapInputError("no diagnosed flight (--real)")
    if vehicle:
        # the channels that need the preset's geometry and inertia read it from the flight
        # (eval.gap.channels_rot.flight_vehicle)
        diag = [_with_vehicle(lf, vehicle) for lf in diag]
        refs = [_with_vehicle(lf, vehicle) for lf in refs]
    stage("split")
    has_motor = [lf for lf in diag if motor_input(lf.flight) is not None]
    excluded: dict[str, str] = {}
    if has_motor and len(has_motor) < len(diag):
        for lf in diag:
            if motor_input(lf.flight) is None:
                excluded[lf.name] = (
                    "no motor stream (esc.command/rpm/pwm): the nominal model cannot be replayed"
                )
        diag = has_motor
    ref_motor = [lf for lf in refs if motor_input(lf.flight) is not None]
    if ref_motor and len(ref_motor) < len(refs):
        for lf in refs:
            if motor_input(lf.flight) is None:
                excluded[lf.name] = "reference without a motor stream"
        refs = ref_motor
    sp = split_flights(diag, heldout)
    sp.excluded = excluded
    stage("calibrate")
    cal_flights = refs if refs else sp.fit
    cal = calibrate(cal_flights, vehicle, fit_shares=bool(refs), n_boot=n_boot, seed=seed)
    model = cal.model
    if not refs:
        notes.append(
            "no reference flights: the nominal model is the preset calibrated on the fit split, and "
            "the localisation compares the held-out flights with the fit split"
        )
    stage("replay")
    fit_r = [replay(lf.flight, model, name=lf.name) for lf in sp.fit]
    ho_r = [replay(lf.flight, model, name=lf.name) for lf in sp.heldout]
    ref_r = [replay(lf.flight, model, name=lf.name) for lf in refs]
    if ref_r:
        fit_r, ho_r, dropped = _reference_channels_only(fit_r, ho_r, ref_r)
        if dropped:
            notes.append(
                "not compared (replayed on diagnosed flights only, on no reference flight: no "
                "nominal flight to take their noise and offsets from): " + ", ".join(dropped)
            )
    stage("localise")
    loc_ref = ref_r if ref_r else fit_r
    loc_diag = (fit_r + ho_r) if ref_r else ho_r
    loc = localise(loc_diag, loc_ref) if loc_ref and loc_diag else None
    rmap = None
    with_esc = [lf.flight for lf in sp.fit + sp.heldout if motor_input(lf.flight) is not None]
    if with_esc:
        rmap = rotor_map(with_esc[0], vparams)
        others = {tuple(rotor_map(f, vparams).labels) for f in with_esc}
        if len(others) > 1:
            notes.append(f"the diagnosed logs label their motors differently: {sorted(others)}")
    stage("attribute")
    mod, why = _attribution_api()
    attribution = None
    span_shrink: dict[str, Any] = {}
    if mod is None:
        notes.append(why)
    elif model is None:
        from sim.vehicle import vehicle_presets

        spans = None
        if loc is not None and vehicle in vehicle_presets():
            from . import signature as sig

            spans = sig.attribute_spans(
                sig.span_inputs(fit_r, loc.spans),
                sig.span_inputs(ho_r, loc.spans),
                vehicle,
                candidates=candidates,
                seed=seed,
            )
        if spans is None or not (spans.fit or spans.heldout):
            notes.append(
                "attribution not run: no nominal model (no motor stream to replay), and no departure "
                "span on the gyro or accelerometer to compare with simulated ones"
                + ("" if vehicle in vehicle_presets() else f" (no vehicle preset {vehicle!r} to fly)")
            )
        else:
            attribution = sig.as_attribution(spans)
            span_shrink = sig.shrink_of(spans)
            notes.append(
                "attribution by the departure spans' signatures against simulated ones (no motor "
                "stream to replay; eval.gap.signature): "
                + "; ".join(
                    f"{s.flight} {s.t_start - _t0(s.flight, sp):.1f}-{s.t_end - _t0(s.flight, sp):.1f} s"
                    for s in spans.fit + spans.heldout
                )
            )
            notes.extend(spans.notes)
    else:
        kwargs: dict[str, Any] = {"reference": ref_r, "seed": seed, "n_boot": attribution_boot}
        if rmap is not None:
            kwargs["rotor_labels"] = rmap.labels
        if candidates is not None:
            kwargs["candidates"] = list(candidates)
        attribution = mod.attribute(fit_r, ho_r, model, **kwargs)
    stage("shrink")
    per_channel: list[dict[str, Any]] = []
    if attribution is not None and model is None:
        shrink = span_shrink
    elif attribution is not None:
        after = mod.subtract(ho_r, attribution.claims, model)
        # the claims' signature channels (Attribution.shrink_channels, decided on the fit split),
        # else the gap's channels (Attribution.gap_channels), not every candidate's
        chans = list(
            getattr(attribution, "shrink_channels", None)
            or getattr(attribution, "gap_channels", None)
            or attribution.channels
        ) or (list(loc.channels) if loc is not None else None)
        shrink = dict(mod.shrink(ho_r, after, channels=chans, reference=ref_r))
        per_channel = _per_channel_shrink(mod, ho_r, after, ref_r)
    elif mod is not None and ho_r:
        # nothing attributed (no nominal model): the held-out gap as it stands, nothing subtracted
        chans = list(loc.channels) if loc is not None else None
        shrink = dict(mod.shrink(ho_r, ho_r, channels=chans, reference=ref_r))
        per_channel = _per_channel_shrink(mod, ho_r, ho_r, ref_r)
    else:
        metric, before = _weighted_rms(ho_r, cal.noise)
        shrink = {"metric": metric, "before": before, "after": None, "ratio": None}
    seconds[clock["name"]] = time.perf_counter() - clock["t"]
    return Diagnosis(
        vehicle=vehicle,
        real=[str(p) for p in real],
        reference=[str(p) for p in reference],
        split=sp,
        calibration=cal,
        fit=fit_r,
        heldout=ho_r,
        references=ref_r,
        localisation=loc,
        attribution=attribution,
        shrink=shrink,
        rotors=rmap,
        skipped_files=skipped,
        notes=notes,
        stage_seconds=seconds,
        shrink_per_channel=per_channel,
    )


__all__ = [
    "STAGES",
    "SUMMARY_KEYS",
    "Calibration",
    "Diagnosis",
    "GapInputError",
    "LoadedFlight",
    "calibrate",
    "check_vehicle",
    "diagnose",
    "read_paths",
    "split_flights",
    "thrust_lag",
]
