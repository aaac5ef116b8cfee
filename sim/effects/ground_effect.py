"""Ground effect: thrust ratio ``T_IGE / T_OGE`` of a rotor at height ``z`` above the floor.

Effect registered here: ``ground_effect`` (off: the ratio is exactly 1 and the induced velocity is
unchanged).

Models (``z`` is the height of the rotor hub above the floor, ``R`` the rotor radius)
-----------------------------------------------------------------------------------
``"cheeseman_bennett"`` -- single rotor, method of images (Cheeseman & Bennett 1955, ARC R&M 3021;
Leishman 2006, Principles of Helicopter Aerodynamics, ch. 5):

    T_IGE / T_OGE = 1 / (1 - g),   g = (R / 4z)^2

``"sanchez_cuevas"`` (default) -- the same image construction for a multirotor, with the images of
the neighbouring rotors and an empirical term for the lift of the body (the fountain between the
rotors pushing on the fuselage), Sanchez-Cuevas, Heredia & Ollero 2017, "Characterization of the
aerodynamic ground effect and its influence in multirotor control", Int. J. Aerospace Eng. 2017,
1823056:

    g = (R/4z)^2 + R^2 z / (d^2 + 4 z^2)^(3/2) + (R^2 / 2) z / (2 d^2 + 4 z^2)^(3/2)
        + 2 R^2 z K_b / (b^2 + 4 z^2)^(3/2)

with ``d`` the distance between adjacent rotors and ``b`` the distance from a rotor to the centre
of the vehicle. Why this one: the paper's vehicle is a quadrotor whose landing gear keeps the
rotors at ``z/R ~ 1.7`` when landed, where a single-rotor formula gives only 2 % while multirotor
measurements show several times more (the paper above); the body term is what
the gap diagnosis can fit. Defaults: our geometry (rotors at +-0.075 m in an X, R = 0.0635 m) gives
``d/R = 2.362`` and ``b/R = 1.670``; ``K_b = 2`` is the order of the value fitted in that paper for
its quadrotor (assumption; re-fit it for another frame). The model assumes all rotors at the same
height; with per-rotor heights (tilt, partial ground effect) each rotor uses its own.

Bound near the floor. ``g`` grows without bound as ``z -> 0`` (the formula gives infinite thrust at
``z = R/4``). Above a knee ``g_k`` it is replaced by a smooth saturation to ``g_max``:

    g_s = g                                             for g <= g_k
    g_s = g_k + (g_max - g_k) tanh((g - g_k) / (g_max - g_k))   for g > g_k

(continuous with its first derivative at the knee), ``g_max = 1 - 1 / ratio_max``. Defaults:
``ratio_max = 2.0`` (assumption: a bound above the ratios reported for rotors close to a floor, so
that it only acts where the formula itself diverges), knee at 80 % of ``g_max``, i.e. the exact
formula up to a ratio of 1.67.
Heights ``z <= 0`` are clamped to 0 (ratio = ``ratio_max``).

Interpretation in the rotor model: constant induced power (Cheeseman & Bennett): the BEMT thrust is
multiplied by the ratio and the induced velocity divided by it (:func:`sim.effects.rotor.rotor_forces`).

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

__all__ = ["GroundEffectParams", "thrust_ratio", "rotor_heights", "ground_effect_g"]

MODELS = ("sanchez_cuevas", "cheeseman_bennett")

#: height over radius below which heights are clamped (avoids 1/0; the saturation caps the ratio)
_Z_MIN = 1e-6


@dataclass(frozen=True)
class GroundEffectParams:
    """Ground-effect model and its geometry (distances as multiples of the rotor radius)."""

    model: str = "sanchez_cuevas"
    adjacent_distance_over_radius: float = 0.15 / 0.0635  # d / R, neighbouring rotors 0.15 m apart
    centre_distance_over_radius: float = math.hypot(0.075, 0.075) / 0.0635  # b / R
    body_coefficient: float = 2.0  # K_b, empirical (Sanchez-Cuevas et al. 2017)
    ratio_max: float = 2.0  # bound of T_IGE / T_OGE as z -> 0
    knee_fraction: float = 0.8  # saturation starts at this fraction of g_max

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValidationError(
                f"GroundEffectParams: field 'model' must be one of {MODELS}, got {self.model!r}"
            )
        if not self.ratio_max > 1.0:
            raise ValidationError(f"GroundEffectParams: field 'ratio_max' must be > 1, got {self.ratio_max}")
        if not 0.0 < self.knee_fraction < 1.0:
            raise ValidationError(
                f"GroundEffectParams: field 'knee_fraction' must be in (0, 1), got {self.knee_fraction}"
            )
        if self.adjacent_distance_over_radius <= 0 or self.centre_distance_over_radius <= 0:
            raise ValidationError("GroundEffectParams: rotor distances over radius must be > 0")
        if self.body_coefficient < 0:
            raise ValidationError(
                f"GroundEffectParams: field 'body_coefficient' must be >= 0, got {self.body_coefficient}"
            )


@functools.lru_cache(maxsize=64)
def pack_params(params: GroundEffectParams) -> np.ndarray:
    """Read-only float64 array for :func:`thrust_ratio_core`: ``[model (0 = sanchez_cuevas,
    1 = cheeseman_bennett), (d/R)^2, (b/R)^2, 2 K_b, g_knee, width]``."""
    g_max = 1.0 - 1.0 / params.ratio_max
    g_knee = params.knee_fraction * g_max
    arr = np.array(
        [
            float(MODELS.index(params.model)),
            params.adjacent_distance_over_radius**2,
            params.centre_distance_over_radius**2,
            2.0 * params.body_coefficient,
            g_knee,
            g_max - g_knee,
        ]
    )
    arr.setflags(write=False)
    return arr


@core
def ground_g_core(height_over_radius, prm):  # pragma: no cover - compiled
    """The unsaturated image term ``g(z/R)`` at one height (compiled core)."""
    z = max(height_over_radius, _Z_MIN)
    g = 1.0 / (16.0 * z * z)
    if prm[0] == 0.0:
        d2 = prm[1]
        b2 = prm[2]
        four_z2 = 4.0 * z * z
        a1 = d2 + four_z2  # x ** 1.5 as x * sqrt(x): a square root, not a call of pow
        a2 = 2.0 * d2 + four_z2
        a3 = b2 + four_z2
        g = g + z / (a1 * math.sqrt(a1)) + 0.5 * z / (a2 * math.sqrt(a2)) + prm[3] * z / (a3 * math.sqrt(a3))
    return g


@core
def thrust_ratio_core(height_over_radius, prm, on):  # pragma: no cover - compiled
    """``T_IGE / T_OGE`` at one height over radius (compiled core; exactly 1 when off)."""
    if not on:
        return 1.0
    g = ground_g_core(height_over_radius, prm)
    g_knee = prm[4]
    width = prm[5]
    if g > g_knee:
        g = g_knee + width * math.tanh((g - g_knee) / width)
    return 1.0 / (1.0 - g)


@core
def _g_batch(z, prm, out):  # pragma: no cover - compiled
    for k in range(z.shape[0]):
        out[k] = ground_g_core(z[k], prm)


@core
def _ratio_batch(z, prm, out):  # pragma: no cover - compiled
    for k in range(z.shape[0]):
        out[k] = thrust_ratio_core(z[k], prm, True)


def ground_effect_g(height_over_radius: np.ndarray | float, params: GroundEffectParams) -> np.ndarray:
    """The unsaturated image term ``g(z/R)`` of the chosen model (``T_IGE/T_OGE = 1/(1-g)``)."""
    z = np.asarray(height_over_radius, dtype=np.float64)
    out = np.empty(z.shape)
    _g_batch(np.array(z, dtype=np.float64, order="C").reshape(-1), pack_params(params), out.reshape(-1))
    return out


def thrust_ratio(
    height_over_radius: np.ndarray | float, params: GroundEffectParams | None = None, on: bool = True
) -> np.ndarray:
    """``T_IGE / T_OGE`` at rotor height ``z / R`` (any shape); exactly 1 when ``on`` is False.

    Tends to 1 far from the floor, bounded by ``params.ratio_max`` for ``z -> 0`` and ``z < 0``.
    """
    z = np.asarray(height_over_radius, dtype=np.float64)
    if not on:
        return np.ones_like(z)
    if not np.all(np.isfinite(z)):
        raise ValidationError("thrust_ratio: argument 'height_over_radius' has non-finite values")
    params = params or GroundEffectParams()
    out = np.empty(z.shape)
    _ratio_batch(np.array(z, dtype=np.float64, order="C").reshape(-1), pack_params(params), out.reshape(-1))
    return out


def rotor_heights(
    height: np.ndarray | float, rotor_positions_flu: np.ndarray, down_flu: np.ndarray
) -> np.ndarray:
    """Height of each rotor hub above the floor, ``(..., K)`` metres.

    ``height`` (...,) of the body origin above the floor, ``rotor_positions_flu`` (K, 3) hub
    positions in body FLU, ``down_flu`` (..., 3) the unit world-down vector in body FLU:
    ``z_k = height - down . p_k``.
    """
    h = np.asarray(height, dtype=np.float64)
    p = np.asarray(rotor_positions_flu, dtype=np.float64)
    d = np.asarray(down_flu, dtype=np.float64)
    drop = d[..., None, 0] * p[:, 0] + d[..., None, 1] * p[:, 1] + d[..., None, 2] * p[:, 2]
    return h[..., None] - drop


register_effect(
    "ground_effect",
    "dynamics",
    GroundEffectParams,
    "rotor thrust increase near the floor (multirotor image model of Sanchez-Cuevas et al. 2017, "
    "smoothly bounded), constant induced power; off: ratio exactly 1",
)
