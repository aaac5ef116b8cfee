"""The nominal model calibrated on real logs, carried into the simulator's vehicle preset.

The diagnosis calibrates a nominal force model on the logs (:func:`eval.gap.replay.fit_nominal`:
thrust per command squared ``k_T``, linear drag ``d`` per body axis; and
:func:`eval.gap.diagnose.thrust_lag`: the lag between commanded and measured thrust). A network
pretrained on the simulator (item 6 of the issue: the downstream half of the shrink) learns the
preset's figures instead, unless the preset is made to agree: :func:`match_preset` flies the preset
on a plan, calibrates the same model on its flights (the same functions, so the same biases of the
method on both sides) and corrects the preset's parameters until the figures agree:

* ``k_T``: the motor's ``kv_rpm_per_volt`` times ``sqrt(k_T,logs / k_T,sim)`` (thrust ~ speed^2 ~
  (KV u)^2; the DC motor model makes it not quite so, hence the iterations);
* ``d``: the drag's linear terms ``linear_x/y/z`` (N per m/s, :mod:`sim.effects.drag`) moved by
  ``m (d_logs - d_sim)``, not below 0, on the axes the logs' model identified (``d != 0``). The
  preset's BEMT H-force keeps its share; the linear term adds what the logs show beyond it.

The thrust lag is reported, not matched: on the ``neural-fly`` preset it is entangled with ``d_z``
(a vertical damping ``linear_z`` of 1.38 N per m/s alone moves the preset's measured lag from
60 ms to 0, the logs' value, and its ``d_z`` from -0.30 to +0.30 1/s), and shortening the motor's
time constants instead (``tau_up`` 5 ms) made the preset's controller lose the flight (it climbed
away at full command: its rate gains are tuned once, for the preset's nominal 60 ms motors, with the
derivative raised for that lag, :func:`sim.control.px4.rate_gain_scale`); measured, the rule that
moved both at once did not converge.

Measured on Neural-Fly (``bench/gap_downstream_real.py``, 4 flights of 60 s on ``figure8_yz``):
the ``neural-fly`` preset as written gives ``k_T`` 5.72 against the logs' 8.96, ``d`` (0.05, 0.05,
-0.34) against (0.235, 0.235, 0.17) 1/s and a 72 ms lag against 0; after 3 corrections 8.88,
(0.235, 0.235, 0.175) and 0 (KV 670 -> 897 rpm/V; linear drag 0.49, 0.49, 1.07 N per m/s).

The result is a configuration fragment for ``aio generate --config`` (``{"vehicle": {"motor":
{...}, "drag": {...}}}``) and the figures of every iteration.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flightlog import Flight

from .replay import NominalModel, fit_nominal

__all__ = [
    "PresetMatch",
    "calibration_figures",
    "figures_of",
    "figures_of_calibration",
    "match_preset",
    "simulator_config",
    "with_claim",
]


@dataclass
class PresetMatch:
    """What :func:`match_preset` reached: ``fragment`` (for ``aio generate --config``), the logs'
    figures ``target``, the preset's after the last correction ``reached``, and ``history`` (the
    preset's figures and parameters at every iteration, the first as the preset is written)."""

    fragment: dict[str, Any]
    target: dict[str, Any]
    reached: dict[str, Any]
    history: list[dict[str, Any]] = field(default_factory=list)


def calibration_figures(flights: Sequence[Flight], vehicle: str | None) -> dict[str, Any]:
    """``k_T``, ``d`` (3) and the median thrust lag (s, None without it) of ``flights``: the
    figures :func:`match_preset` matches."""
    from .diagnose import thrust_lag

    model = fit_nominal(list(flights), vehicle=vehicle)
    lags = [x[0] for x in (thrust_lag(f, model) for f in flights) if x is not None]
    return figures_of(model, float(np.median(lags)) if lags else None)


def figures_of(model: NominalModel, lag: float | None) -> dict[str, Any]:
    """The figures of an already calibrated ``model`` and a thrust lag (s, or None)."""
    return {
        "thrust_coefficient": float(model.thrust_coefficient),
        "linear_drag": [float(x) for x in model.linear_drag],
        "thrust_lag": None if lag is None else float(lag),
    }


def figures_of_calibration(cal) -> dict[str, Any]:
    """The figures of a diagnosis' :class:`~eval.gap.diagnose.Calibration` (its model and its
    fitted ``thrust_lag``)."""
    return figures_of(cal.model, (cal.params.get("thrust_lag") or {}).get("value"))


def _fly(vehicle: str, plan: str, overrides: dict[str, Any], flights: int, duration: float, seed: int):
    from sim.dataset import GenerateConfig, fly_one

    cfg = GenerateConfig(
        flights=flights, duration=duration, seed=seed, plan=plan, vehicle=overrides, vehicle_preset=vehicle
    )
    return [fly_one(cfg, i, overlap_sensors=False) for i in range(flights)]


def match_preset(
    target: dict[str, Any],
    vehicle: str,
    plan: str,
    *,
    flights: int = 4,
    duration: float = 60.0,
    seed: int = 107,
    iterations: int = 3,
    log: Callable[[str], None] | None = None,
) -> PresetMatch:
    """Correct the preset ``vehicle`` until its flights on ``plan`` calibrate to ``target`` (the
    logs' :func:`calibration_figures`); module docstring (``k_T`` and ``d`` are matched, the lag
    reported). ``iterations`` corrections, each judged
    on ``flights`` fresh flights of ``duration`` s (the same seeds every time)."""
    from sim.vehicle import load_vehicle

    veh = load_vehicle(vehicle)
    mass = float(veh.mass)
    kv = float(veh.motor.kv_rpm_per_volt)
    lin = [float(x) for x in veh.drag.linear]
    d_axes = [j for j in range(3) if target["linear_drag"][j] != 0.0]

    def fragment() -> dict[str, Any]:
        motor = {"kv_rpm_per_volt": kv}
        drag = {f"linear_{'xyz'[j]}": lin[j] for j in d_axes}
        return {"vehicle": {"motor": motor, **({"drag": drag} if drag else {})}}

    history: list[dict[str, Any]] = []
    figs: dict[str, Any] = {}
    for it in range(iterations + 1):
        frag = fragment()
        figs = calibration_figures(_fly(vehicle, plan, frag["vehicle"], flights, duration, seed), vehicle)
        history.append({"iteration": it, "parameters": frag["vehicle"], **figs})
        if log:
            log(
                f"preset match {it}: k_T {figs['thrust_coefficient']:.3f} (logs "
                f"{target['thrust_coefficient']:.3f}), d {np.round(figs['linear_drag'], 3).tolist()} "
                f"(logs {np.round(target['linear_drag'], 3).tolist()}), lag {figs['thrust_lag']} s "
                f"(logs {target.get('thrust_lag')})"
            )
        if it == iterations:
            break
        kv *= float(np.sqrt(target["thrust_coefficient"] / figs["thrust_coefficient"]))
        for j in d_axes:
            lin[j] = max(0.0, lin[j] + mass * (target["linear_drag"][j] - figs["linear_drag"][j]))
    return PresetMatch(fragment=frag, target=dict(target), reached=figs, history=history)


def with_claim(
    base: dict[str, Any], vehicle: str, effect: str, theta: dict[str, float], rotor: int | None
) -> tuple[dict[str, Any], str]:
    """``base`` (a matched preset's fragment) with the candidate ``effect`` at ``theta`` on top,
    and the ``--effects`` spec that switches it on. A candidate that scales the drag coefficients
    (the wind's ``drag_gain``) scales ``base``'s linear drag terms by the same factor: the replay's
    drag gain acts on its whole drag, parasitic and linear."""
    from sim.vehicle import load_vehicle

    from .candidates import CANDIDATES
    from .selftest import _deep_merge

    part = json.loads(json.dumps(CANDIDATES[effect].sim_config(theta, rotor)))
    drag = part.get("vehicle", {}).get("drag", {})
    linear = (base.get("vehicle") or {}).get("drag", {})
    cd0 = float(load_vehicle(vehicle).drag.cd_x)
    if "cd_x" in drag and cd0 > 0:
        gain = float(drag["cd_x"]) / cd0
        drag.update({k: gain * float(v) for k, v in linear.items() if k.startswith("linear_")})
    spec = part.pop("effects", "")
    if not isinstance(spec, str):
        spec = ",".join(e if e[:1] in "+-" else f"+{e}" for e in spec)
    return _deep_merge(base, part), spec


def simulator_config(
    diag,
    plan: str,
    *,
    flights: int = 4,
    duration: float = 60.0,
    seed: int = 107,
    log: Callable[[str], None] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """What a diagnosis gives the simulator: ``(config, info)``.

    ``config`` is a fragment for ``aio generate --config`` and ``--vehicle diag.vehicle``. It
    holds the preset matched to the diagnosis' calibration on ``plan`` (:func:`match_preset`),
    with every claimed effect switched on at its fitted parameters (the candidate's
    ``sim_config``). A claim that scales the drag coefficients (the wind's ``drag_gain``) scales
    the matched linear terms by the same factor: the replay's drag gain acts on its whole drag,
    parasitic and linear. ``info`` holds the match's figures (``target``, ``reached``, ``history``)
    and the claims carried or left out, with why.

    Raises ValueError without a nominal model (no motor stream: nothing to match) or when the
    vehicle is not a preset name (the generator flies presets)."""
    from sim.vehicle import vehicle_presets

    model = diag.calibration.model
    if model is None:
        raise ValueError(
            "no nominal model (the flights have no motor stream): nothing to match the preset to"
        )
    if diag.vehicle not in vehicle_presets():
        raise ValueError(f"--vehicle {diag.vehicle}: the simulator configuration needs a preset name")
    target = figures_of_calibration(diag.calibration)
    match = match_preset(target, diag.vehicle, plan, flights=flights, duration=duration, seed=seed, log=log)
    config = json.loads(json.dumps(match.fragment))
    effects, carried, left = [], [], []
    for c in diag.attribution.claims if diag.attribution is not None else []:
        try:
            config, spec = with_claim(config, diag.vehicle, c.effect, dict(c.params), c.rotor_index)
        except (KeyError, ValueError) as exc:
            left.append({"effect": c.effect, "why": f"its simulator configuration cannot be made: {exc}"})
            continue
        if spec:
            effects.append(spec)
        carried.append({"effect": c.effect, "rotor": c.rotor, "params": dict(c.params)})
    if effects:
        config["effects"] = ",".join(effects)
    info = {
        "plan": plan,
        "target": match.target,
        "reached": match.reached,
        "history": match.history,
        "claims": carried,
        "left_out": left,
    }
    return config, info
