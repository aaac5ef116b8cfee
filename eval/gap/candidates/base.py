"""What a candidate effect is to the gap diagnosis: its parameters and its replay signature.

A *candidate* is an effect of the simulator's registry (:mod:`sim.effects.registry`, the same name)
seen from the replay (:mod:`eval.gap.replay`): given a flight, the calibrated nominal model and a
parameter vector ``theta``, :meth:`Candidate.delta` says how much each replayed channel's
*measured* value would change if the effect were present with those parameters, i.e. the part of
the residual (measured - nominal prediction) the effect explains. Attribution
(:mod:`eval.gap.attribute`) fits ``theta`` to the residuals of the fit split and scores the
held-out residual it explains; the selftest (:mod:`eval.gap.selftest`) simulates flights with the
effect at known parameters (:meth:`Candidate.sim_config`) and checks that the diagnosis finds them.

Adding a candidate is one module under ``eval/gap/candidates/`` (a :class:`Candidate` and a call to
:func:`register_candidate`), its import in ``eval/gap/candidates/__init__.py`` and its test.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flightlog import Flight

__all__ = ["CANDIDATES", "Candidate", "ParamSpec", "register_candidate"]


@dataclass(frozen=True)
class ParamSpec:
    """One fitted parameter: ``name`` (as in the report), SI ``unit``, the physical range
    ``lo..hi`` the fit is bounded to, and ``selftest`` (lo, hi): the range a selftest draws the
    withheld strength from (a clearly non-nominal part of the physical range)."""

    name: str
    unit: str
    lo: float
    hi: float
    selftest: tuple[float, float]
    initial: float = 0.0  # starting value of the fit (the nominal: effect absent)


@dataclass(frozen=True)
class Candidate:
    """A candidate effect (module docstring).

    * ``name``: the registry's effect name (``aio effects``), e.g. ``rotor_thrust_loss``;
    * ``params``: the fitted parameters; for ``per_rotor`` candidates the parameters of one rotor,
      fitted once per rotor, the rotor reported by the log's own label;
    * ``channels``: the replay channels (:data:`eval.gap.replay.CHANNELS`) the effect acts on;
    * ``needs(flight) -> None | reason``: whether a flight carries what the signature needs;
    * ``delta(flight, model, t, theta, rotor) -> {channel: array on t}``: the change of each
      channel's measured value, ``theta`` a mapping ``param name -> value``, ``rotor`` the 0-based
      rotor index (simulator order) or None; ``t`` is the channel's own clock (the ``t`` of its
      :class:`eval.gap.replay.ChannelResidual`), one call per channel clock;
    * ``sim_config(theta, rotor) -> {"effects": "+name", "vehicle": {...}}``: the ``--config``
      fragment that switches the effect on in the simulator with these parameters (the selftest
      flies it, the shrink re-simulates with it);
    * ``linear``: ``delta`` is linear in ``theta`` (the fit is then a least-squares solve).
    """

    name: str
    params: tuple[ParamSpec, ...]
    channels: tuple[str, ...]
    delta: Callable[[Flight, Any, np.ndarray, Mapping[str, float], int | None], dict[str, np.ndarray]]
    sim_config: Callable[[Mapping[str, float], int | None], dict[str, Any]]
    needs: Callable[[Flight], str | None] = lambda flight: None
    per_rotor: bool = False
    linear: bool = False
    description: str = ""
    tags: tuple[str, ...] = field(default_factory=tuple)  # e.g. ("dynamics",), ("sensor", "imu")

    def param_names(self) -> list[str]:
        return [p.name for p in self.params]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([p.lo for p in self.params]), np.array([p.hi for p in self.params])

    def theta(self, values: Sequence[float]) -> dict[str, float]:
        return {p.name: float(v) for p, v in zip(self.params, values, strict=True)}


CANDIDATES: dict[str, Candidate] = {}


def register_candidate(candidate: Candidate) -> Candidate:
    """Add ``candidate`` to :data:`CANDIDATES`; its name must be an effect of the registry."""
    from sim.effects import registry

    if candidate.name not in registry.import_effect_modules():
        raise ValueError(f"candidate {candidate.name!r} is not an effect of sim.effects.registry")
    CANDIDATES[candidate.name] = candidate
    return candidate
