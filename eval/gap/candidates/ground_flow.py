r"""Candidate ``ground_flow``: the near-floor flow of the rotors' slipstreams at the anemometers and
the barometer's static-pressure disturbance (:mod:`sim.effects.induced_flow`, effect
``ground_flow``).

The simulator's effect adds, near the floor, the radial wall jet (outwash, coefficient ``c_w``),
the stagnation of the slipstreams and the recirculating fountain under the body (coefficient
``c_f``) to the flow at the anemometer sites, and the stagnation pressure rise (coefficient
``C_s``) less the propwash suction (``C_pw``) to the static pressure at the barometer. The three
coefficients of the near-floor flow have no cited value (the module's docstring: assumptions to be
fitted); the fitted parameter is their common **strength** ``s``:

    c_w = s c_w0,   c_f = s c_f0,   C_s = s C_s0

with ``c_w0 = 2.0``, ``c_f0 = 0.3``, ``C_s0 = 0.2`` the paper vehicle's values
(``assets/quadrotor.toml``, :class:`sim.effects.induced_flow.InducedFlowParams`); the stagnation
thickness ``c_st`` (Beltaos & Rajaratnam 1974) and the suction ``C_pw`` keep those values. ``s = 1``
is the simulator's default ground flow; ``s = 0`` leaves the stagnation and the suction only.

``delta`` on ``anemometer_flow_j`` (:mod:`eval.gap.channels_sensor`): the channel's reading computed
exactly as the channel's nominal prediction (:func:`sim.simulator.evaluate_effects` along the
mocap state and rotor speeds, then :func:`sim.sensors.anemometer.true_channel_flow`), with the
nominal vehicle's ``ground_flow`` switched on at strength ``s``, minus the channel's nominal
prediction itself. Against a nominal model without the near-floor flow (a vehicle whose ground
flow is withheld: :func:`withheld_vehicle_toml`) this is the whole ground flow at ``s``; against
the simulator's default (ground flow at ``s = 1``) it is the change from the default. Every term
is linear in its coefficient and the channel equation is linear in the flow, so the delta is affine
in ``s`` (evaluated twice per flight, at ``s = 0`` and ``s = 1``; ``linear``).

``delta`` on ``baro_height``: the pressure altitude of the channel's nominal pressure plus the
change of the simulator's disturbance (``baro_pressure_disturbance`` of
:func:`sim.simulator.evaluate_effects`, counted where the barometer model's ``ground_effect`` is on,
as the channel counts it), minus the nominal pressure altitude; for a log without a barometer
reference (the channel then anchors the prediction on the floor before the first takeoff) less
its median over the same samples.

Ranges: ``s`` in 0 .. 5 (a fountain of up to 1.5 times the mean floor-normal jet speed); the
selftest draws ``s`` in 2 .. 4, clearly away from the simulator's default ``s = 1``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from flightlog import Flight
from flightlog.pressure_altitude import altitude_from_pressure, pressure_from_altitude

from ..channels_sensor import (
    ANEMOMETER_CHANNELS,
    BARO_CHANNEL,
    N_ANEMOMETER_CHANNELS,
    _anemometer_needs,
    _baro_meta,
    _cached,
    _first_floor,
    _nominal_terms,
    _tkey,
    anemometer_reading,
    baro_pressure_errors,
    baro_reference,
    baro_site_height,
    nominal_anemometer_flow,
)
from .base import Candidate, ParamSpec, register_candidate

__all__ = ["CANDIDATE", "SCALED", "reference_params", "withheld_vehicle_toml"]

#: the coefficients scaled by the strength (module docstring)
SCALED = ("outwash_coefficient", "fountain_coefficient", "baro_stagnation_coefficient")
#: the ground-flow coefficients kept at the paper vehicle's values while the effect is on
KEPT = ("stagnation_height", "baro_propwash_coefficient")

PARAMS = (ParamSpec("strength", "1", 0.0, 5.0, (2.0, 4.0), initial=0.0),)


def reference_params():
    """The paper vehicle's ground-flow coefficients (``s = 1``): its ``InducedFlowParams``."""
    from sim.vehicle import load_vehicle

    return load_vehicle("paper").induced_flow


def _vehicle_at(vehicle, strength: float):
    ref = reference_params()
    kw = {k: float(strength) * getattr(ref, k) for k in SCALED}
    kw.update({k: getattr(ref, k) for k in KEPT})
    return dataclasses.replace(vehicle, induced_flow=dataclasses.replace(vehicle.induced_flow, **kw))


def _terms_at(flight: Flight, model, t: np.ndarray, strength: float):
    """``(ok, flow (n_ok, A), baro disturbance (n_ok,))`` of the nominal vehicle with ground flow on
    at ``strength``, along the same state as the channel's nominal prediction."""

    def compute():
        from sim.simulator import evaluate_effects
        from sim.vehicle import SimConfig

        ok, arrays, _terms, vehicle = _nominal_terms(flight, model, t)
        if not ok.any():
            return ok, np.zeros((0, N_ANEMOMETER_CHANNELS)), np.zeros(0)
        veh = _vehicle_at(vehicle, strength)
        terms = evaluate_effects(arrays, SimConfig(vehicle=veh).with_effects(ground_flow=True))
        flow = anemometer_reading(t[ok], arrays, terms, veh)
        return ok, flow, np.asarray(terms["baro_pressure_disturbance"], float)

    key = ("ground_flow_terms", getattr(model, "vehicle", None), float(strength), *_tkey(t))
    return _cached(flight, key, compute)


def _needs(flight: Flight) -> str | None:
    return _anemometer_needs(N_ANEMOMETER_CHANNELS - 1)(flight)


def _anemometer_delta(flight: Flight, model, t: np.ndarray, s: float) -> np.ndarray:
    ok, f0, _ = _terms_at(flight, model, t, 0.0)
    _, f1, _ = _terms_at(flight, model, t, 1.0)
    out = np.zeros((len(t), N_ANEMOMETER_CHANNELS))
    if ok.any():
        nominal = nominal_anemometer_flow(flight, model, t)[ok]
        out[ok] = f0 + s * (f1 - f0) - nominal
    return out


def _baro_delta(flight: Flight, model, t: np.ndarray, s: float) -> np.ndarray:
    out = np.zeros(len(t))
    meta = _baro_meta(flight) or {}
    if not meta.get("ground_effect", True):
        return out
    ok, _, b0 = _terms_at(flight, model, t, 0.0)
    _, _, b1 = _terms_at(flight, model, t, 1.0)
    if not ok.any():
        return out
    _, _, nom_terms, _ = _nominal_terms(flight, model, t)
    ref = baro_reference(flight)
    p_nom = pressure_from_altitude(baro_site_height(flight, t), ref["p1"], ref["t1"], ref["h1"])
    p_nom = p_nom + baro_pressure_errors(flight, model, t)
    dp = np.zeros(len(t))
    dp[ok] = b0 + s * (b1 - b0) - np.asarray(nom_terms["baro_pressure_disturbance"], float)
    h = altitude_from_pressure(p_nom + dp, ref["p1"], ref["t1"], ref["h1"])
    h_nom = altitude_from_pressure(p_nom, ref["p1"], ref["t1"], ref["h1"])
    d = np.where(np.isfinite(h) & np.isfinite(h_nom), h - h_nom, 0.0)
    if ref["h0"] is None:  # the channel anchors its prediction on the first floor samples
        first = _first_floor(flight, t, np.isfinite(h_nom))
        d = d - float(np.median(d[first]))
    return d


def delta(flight: Flight, model, t: np.ndarray, theta: Mapping[str, float], rotor: int | None = None):
    t = np.asarray(t, float)
    s = float(theta.get("strength", 0.0))
    out: dict[str, np.ndarray] = {}
    # one call per channel clock: the anemometer channels share theirs, the barometer has its own
    a = flight["anemometer"] if "anemometer" in flight else None
    if a is not None and len(a.t) == len(t) and np.array_equal(np.asarray(a.t, float), t):
        d = _anemometer_delta(flight, model, t, s)
        out.update({c: d[:, j] for j, c in enumerate(ANEMOMETER_CHANNELS)})
    b = flight["baro"] if "baro" in flight else None
    if (
        b is not None
        and "pressure" in b.fields
        and len(b.t) == len(t)
        and np.array_equal(np.asarray(b.t, float), t)
    ):
        out[BARO_CHANNEL] = _baro_delta(flight, model, t, s)
    if not out:  # a clock of neither stream: the anemometer channels' form
        d = _anemometer_delta(flight, model, t, s)
        out.update({c: d[:, j] for j, c in enumerate(ANEMOMETER_CHANNELS)})
    return out


def sim_config(theta: Mapping[str, float], rotor: int | None = None) -> dict:
    ref = reference_params()
    s = float(theta.get("strength", 0.0))
    table = {k: s * float(getattr(ref, k)) for k in SCALED}
    table.update({k: float(getattr(ref, k)) for k in KEPT})
    return {"effects": "+ground_flow", "vehicle": {"induced_flow": table}}


def withheld_vehicle_toml(path: str | Path, preset: str = "paper") -> Path:
    """Write a vehicle TOML (``aio gap --vehicle PATH``, :func:`sim.vehicle.load_vehicle`) that is
    ``preset`` with its ground flow withheld: outwash, fountain, stagnation rise and propwash
    suction at 0 and the stagnation thickness at 1e-9 of the jet radius, so that the near-floor
    flow at every point above the floor and the barometer disturbance are 0, as with the effect
    ``ground_flow`` switched off (a nominal model without the effect, for the replay's channels,
    which evaluate the vehicle with its default effects)."""
    import tomllib

    from assets import asset_path
    from flightlog.storage import write_bytes_atomic

    d = tomllib.loads(asset_path("quadrotor.toml").read_text())
    if preset != "paper":
        own = tomllib.loads((asset_path("quadrotor.toml").parent / "vehicles" / f"{preset}.toml").read_text())
        for k, v in own.items():
            if isinstance(v, dict) and isinstance(d.get(k), dict):
                d[k].update(v)
            else:
                d[k] = v
    d.setdefault("induced_flow", {}).update(
        {
            "outwash_coefficient": 0.0,
            "fountain_coefficient": 0.0,
            "baro_stagnation_coefficient": 0.0,
            "baro_propwash_coefficient": 0.0,
            "stagnation_height": 1e-9,
        }
    )
    path = Path(path)
    write_bytes_atomic(path, _toml_text(d).encode())
    return path


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {v!r}")


def _toml_text(d: Mapping) -> str:
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]

    def table(prefix: str, t: Mapping) -> None:
        lines.append(f"\n[{prefix}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in t.items() if not isinstance(v, dict))
        for k, v in t.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}", v)

    for k, v in d.items():
        if isinstance(v, dict):
            table(k, v)
    return "\n".join(lines) + "\n"


CANDIDATE = register_candidate(
    Candidate(
        name="ground_flow",
        params=PARAMS,
        channels=(*ANEMOMETER_CHANNELS, BARO_CHANNEL),
        delta=delta,
        sim_config=sim_config,
        needs=_needs,
        linear=True,
        description="near-floor outwash, stagnation and fountain at the anemometers and the "
        "barometer's disturbance (strength of the outwash, fountain and stagnation-rise coefficients)",
        tags=("dynamics", "anemometer", "barometer"),
    )
)
