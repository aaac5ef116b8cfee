"""Parasitic (airframe) drag: quadratic, per body axis.

Effect registered here: ``parasitic_drag`` (off: exactly zero force).

Equation (the paper's ``F_a ~ |V_a| V_a``, Letalenet et al. 2020; Hoerner 1965 for the form):

    F_i = -1/2 rho C_D,i A_i |V_a| V_a,i        i = x, y, z of the body frame

with ``V_a`` the velocity of the body relative to the air (``R^T (V - V_w)``), so the force opposes
the air velocity component by component and scales with its square. The function is
frame-agnostic: the axes are those of whatever body frame ``V_a`` is given in (FLU in the
simulator, FRD at the boundary; the reference areas are symmetric under that change).

Reference areas (the paper's frame, 15 x 20 x 20 cm, height x length x width):
``A_x = 0.15 * 0.20 = 0.030 m^2`` (front face), ``A_y = 0.15 * 0.20 = 0.030 m^2`` (side face),
``A_z = 0.20 * 0.20 = 0.040 m^2`` (plan). Coefficients, referred to those bounding-box faces:
a solid cube has ``C_D ~ 1.05`` and a flat plate normal to the flow ``~1.17`` (Hoerner 1965,
Fluid-Dynamic Drag, ch. 3); the open frame (arms, flight-controller stack, battery, legs) fills a
fraction of each face, assumed 0.35 horizontally and 0.45 vertically (props and arms fill more of the
plan view), giving ``C_D,x = C_D,y = 0.35 * 1.05 ~ 0.37`` and ``C_D,z = 0.45 * 1.17 ~ 0.53``
(assumptions, to be fitted by the gap diagnosis). At 5 m/s forward this is 0.17 N, 3.5 % of the
weight of the 0.5 kg vehicle; the rotor H-force (:mod:`sim.effects.rotor`) adds the larger, linear
part of a small quadrotor's drag.

Implementation: compiled per-sample cores (``*_core``, ``@njit``) over float64 scalars and the
parameters packed once by ``pack_params``; the public functions broadcast, flatten and loop them,
and the simulator's kernel (:mod:`sim.kernel`) calls the same cores inside the step.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from flightlog.errors import ValidationError

from ..jit import core
from .registry import register_effect

__all__ = ["ParasiticDragParams", "parasitic_drag", "terminal_speed"]


@dataclass(frozen=True)
class ParasiticDragParams:
    """Reference areas (m^2) and drag coefficients per body axis."""

    area_x: float = 0.15 * 0.20
    area_y: float = 0.15 * 0.20
    area_z: float = 0.20 * 0.20
    cd_x: float = 0.37
    cd_y: float = 0.37
    cd_z: float = 0.53

    def __post_init__(self) -> None:
        for name in ("area_x", "area_y", "area_z", "cd_x", "cd_y", "cd_z"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValidationError(f"ParasiticDragParams: field '{name}' must be finite and >= 0, got {v}")

    @property
    def cda(self) -> np.ndarray:
        """``C_D,i A_i`` per axis, m^2."""
        return np.array([self.cd_x * self.area_x, self.cd_y * self.area_y, self.cd_z * self.area_z])


@functools.lru_cache(maxsize=64)
def pack_params(params: ParasiticDragParams) -> np.ndarray:
    """``C_D,i A_i`` (3,) as a read-only float64 array for :func:`parasitic_drag_core`."""
    arr = params.cda
    arr.setflags(write=False)
    return arr


@core
def parasitic_drag_core(va, rho, cda, out):  # pragma: no cover - compiled
    """Drag force (3,) of one air velocity ``va`` (3,) into ``out`` (compiled core)."""
    speed = math.sqrt(va[0] * va[0] + va[1] * va[1] + va[2] * va[2])
    for i in range(3):
        out[i] = -0.5 * rho * cda[i] * speed * va[i]


@core
def _drag_batch(va, rho, cda, out):  # pragma: no cover - compiled
    for b in range(va.shape[0]):
        parasitic_drag_core(va[b], rho[b], cda, out[b])


def parasitic_drag(
    air_velocity_body: np.ndarray,
    rho: np.ndarray | float,
    params: ParasiticDragParams | None = None,
    on: bool = True,
) -> np.ndarray:
    """Drag force (N) on the airframe, ``(..., 3)`` in the frame of ``air_velocity_body``.

    ``air_velocity_body`` (..., 3) is the body's velocity relative to the air (m/s), ``rho``
    (...,) the air density. Exactly zero when ``on`` is False.
    """
    va = np.asarray(air_velocity_body, dtype=np.float64)
    if va.ndim == 0 or va.shape[-1] != 3:
        raise ValidationError(f"parasitic_drag: 'air_velocity_body' needs shape (..., 3), got {va.shape}")
    if not on:
        return np.zeros_like(va)
    params = params or ParasiticDragParams()
    rho_a = np.asarray(rho, dtype=np.float64)
    shape = np.broadcast_shapes(va.shape[:-1], rho_a.shape)
    vb = np.array(np.broadcast_to(va, shape + (3,)), dtype=np.float64, order="C").reshape(-1, 3)
    rb = np.array(np.broadcast_to(rho_a, shape), dtype=np.float64, order="C").reshape(-1)
    out = np.empty(vb.shape)
    _drag_batch(vb, rb, pack_params(params), out)
    return out.reshape(shape + (3,))


def terminal_speed(force: float, axis: int, rho: float, params: ParasiticDragParams | None = None) -> float:
    """Air speed along body ``axis`` (0, 1, 2) at which the drag equals ``force`` (N): analytic inverse.

    ``V = sqrt(2 F / (rho C_D A))`` for a velocity along one axis.
    """
    params = params or ParasiticDragParams()
    if axis not in (0, 1, 2):
        raise ValidationError(f"terminal_speed: 'axis' must be 0, 1 or 2, got {axis}")
    cda = float(params.cda[axis])
    if cda <= 0 or rho <= 0 or force < 0:
        raise ValidationError(
            f"terminal_speed: needs C_D A > 0, rho > 0 and force >= 0 (got {cda}, {rho}, {force})"
        )
    return float(np.sqrt(2.0 * force / (rho * cda)))


register_effect(
    "parasitic_drag",
    "dynamics",
    ParasiticDragParams,
    "quadratic airframe drag -1/2 rho C_D,i A_i |V_a| V_a,i per body axis; off: exactly 0",
)
