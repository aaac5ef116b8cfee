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

Linear drag (optional, default 0): ``F_i -= c_i V_a,i`` (N per m/s, per body axis), the drag of
a small multirotor that grows with its speed rather than its square: the rotors' induced drag and
blade flapping (Faessler, Franchi and Scaramuzza 2018, "Differential flatness of quadrotor
dynamics subject to rotor drag", RA-L 3(2), model ``-R D R^T v`` with ``D`` diagonal and constant).
The simulator's BEMT H-force (:mod:`sim.effects.rotor`) already gives a part of it; ``c_i`` adds
what a calibration on real flights finds beyond it (e.g. Neural-Fly's quadrotor: the nominal model
calibrated on its logs has 0.235 1/s along body x, the preset's own flights 0.05 1/s:
``bench/gap_downstream_real.py``). ``c_i = m d_i`` for a linear drag ``d_i`` (1/s) of a vehicle
of mass ``m``.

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

LINEAR = ("linear_x", "linear_y", "linear_z")


@dataclass(frozen=True)
class ParasiticDragParams:
    """Reference areas (m^2) and drag coefficients per body axis."""

    area_x: float = 0.15 * 0.20
    area_y: float = 0.15 * 0.20
    area_z: float = 0.20 * 0.20
    cd_x: float = 0.37
    cd_y: float = 0.37
    cd_z: float = 0.53
    linear_x: float = 0.0  # N per m/s (module docstring "Linear drag")
    linear_y: float = 0.0
    linear_z: float = 0.0

    def __post_init__(self) -> None:
        for name in ("area_x", "area_y", "area_z", "cd_x", "cd_y", "cd_z", *LINEAR):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValidationError(f"ParasiticDragParams: field '{name}' must be finite and >= 0, got {v}")

    @property
    def cda(self) -> np.ndarray:
        """``C_D,i A_i`` per axis, m^2."""
        return np.array([self.cd_x * self.area_x, self.cd_y * self.area_y, self.cd_z * self.area_z])

    @property
    def linear(self) -> np.ndarray:
        """``c_i`` per axis, N per m/s."""
        return np.array([self.linear_x, self.linear_y, self.linear_z])


@functools.lru_cache(maxsize=64)
def pack_params(params: ParasiticDragParams) -> np.ndarray:
    """``C_D,i A_i`` then ``c_i`` (6,) as a read-only float64 array for :func:`parasitic_drag_core`."""
    arr = np.concatenate([params.cda, params.linear])
    arr.setflags(write=False)
    return arr


@core
def parasitic_drag_core(va, rho, cda, out):  # pragma: no cover - compiled
    """Drag force (3,) of one air velocity ``va`` (3,) into ``out`` (compiled core); ``cda`` is
    :func:`pack_params`' (6,): ``C_D,i A_i`` then the linear ``c_i``."""
    speed = math.sqrt(va[0] * va[0] + va[1] * va[1] + va[2] * va[2])
    for i in range(3):
        out[i] = -0.5 * rho * cda[i] * speed * va[i] - cda[3 + i] * va[i]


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

    ``V = sqrt(2 F / (rho C_D A))`` for a velocity along one axis; with a linear term ``c`` the
    positive root of ``rho C_D A V^2 / 2 + c V = F``.
    """
    params = params or ParasiticDragParams()
    if axis not in (0, 1, 2):
        raise ValidationError(f"terminal_speed: 'axis' must be 0, 1 or 2, got {axis}")
    cda = float(params.cda[axis])
    c = float(params.linear[axis])
    if c > 0 and rho > 0 and force >= 0:
        a = 0.5 * rho * cda
        return float(force / c) if a == 0 else float((-c + np.sqrt(c * c + 4.0 * a * force)) / (2.0 * a))
    if cda <= 0 or rho <= 0 or force < 0:
        raise ValidationError(
            f"terminal_speed: needs C_D A > 0, rho > 0 and force >= 0 (got {cda}, {rho}, {force})"
        )
    return float(np.sqrt(2.0 * force / (rho * cda)))


register_effect(
    "parasitic_drag",
    "dynamics",
    ParasiticDragParams,
    "quadratic airframe drag -1/2 rho C_D,i A_i |V_a| V_a,i per body axis, plus an optional linear "
    "-c_i V_a,i (default 0); off: exactly 0",
)
