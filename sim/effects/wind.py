"""Wind: a precomputed wind series (constant, 1-cos gust, Dryden turbulence) and its interpolation.

Effect registered here: ``wind`` (``default_on=False``: the paper flies indoors, without wind; off:
exactly zero wind).

Frame: the simulator's world frame, x and y horizontal, **z up** (MuJoCo's world, ENU-like). The
simulator converts to NED for the ``truth`` stream (``flightlog.frames.ned_from_enu``).

Modes
-----
``"off"``: zero. ``"constant"``: the mean wind ``V_0``. ``"gust"``: ``V_0`` plus one full-period
1-cos gust of amplitude vector ``A``, start ``t_0`` and duration ``T_g``
(the discrete-gust shape of MIL-F-8785C and of CS-25.341, here rising and falling):

    V_g(t) = A/2 (1 - cos(2 pi (t - t_0) / T_g))    for t_0 <= t <= t_0 + T_g,   0 otherwise

``"dryden"``: ``V_0`` plus Dryden turbulence, MIL-F-8785C (1980), with Taylor's frozen
turbulence at the airspeed ``V`` (time scale ``L/V``). Components: ``u`` along the horizontal
mean-wind direction (x when there is no mean wind), ``v`` horizontal and lateral, ``w`` vertical.
Spectra (one-sided, per rad/s) and their shaping filters driven by unit white noise:

    Phi_u = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u w / V)^2),
        H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u/V) s)
    Phi_v = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v w / V)^2) / (1 + (L_v w / V)^2)^2,
        H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v/V) s) / (1 + (L_v/V) s)^2

and ``w`` like ``v``. Their autocorrelations are ``sigma_u^2 exp(-tau / T_u)`` and
``sigma_v^2 (1 - tau / (2 T_v)) exp(-tau / T_v)`` with ``T = L / V``. The series is generated
*exactly* at the sample times (no Euler discretisation): the sampled first-order process is the AR(1)
``u_k = a u_{k-1} + sigma_u sqrt(1 - a^2) e_k``, ``a = exp(-dt / T_u)``; the sampled second-order
process is the ARMA(2,1) whose autocovariance equals the continuous one at every lag (double pole
``exp(-dt/T)``, moving-average coefficient from the spectral factorisation of the lag-0 and lag-1
covariances of the filtered sequence), run with ``scipy.signal.lfilter`` after a burn-in of 20
correlation times so that the output starts stationary. Deterministic for a seed
(``numpy.random.default_rng``).

Low-altitude intensities and scales (MIL-F-8785C, h in feet, h clamped to [10, 1000] ft since the
formulas degenerate at the floor, an assumption for indoor heights):

    sigma_w = 0.1 W_20,   sigma_u / sigma_w = sigma_v / sigma_w = 1 / (0.177 + 0.000823 h)^0.4
    L_w = h,   L_u = L_v = h / (0.177 + 0.000823 h)^1.2

``spec="MIL-HDBK-1797"`` halves the lateral and vertical scales (``L_v = L_u / 2``, ``L_w = h / 2``)
as that handbook does. ``W_20`` is the wind speed at 20 ft (6.1 m); light turbulence 15 kt
(7.7 m/s), moderate 30 kt, severe 45 kt (MIL-F-8785C). Explicit ``sigma`` and ``length``
override the formulas.

Implementation: the lookup is the compiled core :func:`wind_at_core` (``@njit``, one time);
:func:`wind_at` broadcasts, flattens and loops it, and ``Simulator.step`` calls the core directly.
The series generation stays in numpy/scipy (once per flight).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from flightlog.errors import ValidationError

from ..jit import core
from .registry import register_effect

__all__ = ["WindParams", "wind_series", "wind_at", "dryden_scales", "gust_profile"]

MODES = ("off", "constant", "gust", "dryden")
SPECS = ("MIL-F-8785C", "MIL-HDBK-1797")
_FT = 0.3048


@dataclass(frozen=True)
class WindParams:
    """Wind configuration (world frame, z up, SI units)."""

    mode: str = "off"
    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s, V_0
    gust_amplitude: tuple[float, float, float] = (2.0, 0.0, 0.0)  # m/s, peak of the 1-cos gust
    gust_start: float = 1.0  # s
    gust_duration: float = 1.0  # s
    # Dryden turbulence
    spec: str = "MIL-F-8785C"
    altitude: float = 1.0  # m, height used for the low-altitude scales
    wind_speed_20ft: float = 7.7  # m/s (15 kt: light turbulence)
    sigma: tuple[float, float, float] | None = None  # (sigma_u, sigma_v, sigma_w) m/s, overrides
    length: tuple[float, float, float] | None = None  # (L_u, L_v, L_w) m, overrides
    min_airspeed: float = 1.0  # m/s, floor of V in L/V when hovering in light wind
    seed: int = 0

    def __post_init__(self) -> None:
        def bad(field: str, why: str) -> None:
            raise ValidationError(f"WindParams: field '{field}' {why}")

        if self.mode not in MODES:
            bad("mode", f"must be one of {MODES}, got {self.mode!r}")
        if self.spec not in SPECS:
            bad("spec", f"must be one of {SPECS}, got {self.spec!r}")
        for name in ("mean", "gust_amplitude"):
            if len(getattr(self, name)) != 3:
                bad(name, "needs 3 components (world x, y, z up)")
        if not self.gust_duration > 0:
            bad("gust_duration", f"must be > 0 s, got {self.gust_duration}")
        if self.wind_speed_20ft < 0 or self.altitude < 0 or not self.min_airspeed > 0:
            bad("wind_speed_20ft/altitude/min_airspeed", "must be >= 0 (min_airspeed > 0)")
        if self.sigma is not None and (len(self.sigma) != 3 or min(self.sigma) < 0):
            bad("sigma", f"needs 3 values >= 0, got {self.sigma}")
        if self.length is not None and (len(self.length) != 3 or min(self.length) <= 0):
            bad("length", f"needs 3 values > 0, got {self.length}")


def dryden_scales(params: WindParams) -> tuple[np.ndarray, np.ndarray]:
    """``(sigma_uvw, L_uvw)`` in m/s and m from the low-altitude model (or the overrides)."""
    h_ft = min(max(params.altitude / _FT, 10.0), 1000.0)
    den = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * params.wind_speed_20ft
    sigma_uv = sigma_w / den**0.4
    l_u = h_ft / den**1.2 * _FT
    if params.spec == "MIL-F-8785C":
        lengths = np.array([l_u, l_u, h_ft * _FT])
    else:
        lengths = np.array([l_u, 0.5 * l_u, 0.5 * h_ft * _FT])
    sigmas = np.array([sigma_uv, sigma_uv, sigma_w])
    if params.sigma is not None:
        sigmas = np.asarray(params.sigma, dtype=np.float64)
    if params.length is not None:
        lengths = np.asarray(params.length, dtype=np.float64)
    return sigmas, lengths


def gust_profile(t: np.ndarray, start: float, duration: float) -> np.ndarray:
    """The 1-cos shape ``(1 - cos(2 pi (t - t0) / T)) / 2`` on ``[t0, t0 + T]``, 0 outside."""
    t = np.asarray(t, dtype=np.float64)
    inside = (t >= start) & (t <= start + duration)
    return np.where(inside, 0.5 * (1.0 - np.cos(2.0 * math.pi * (t - start) / duration)), 0.0)


def _first_order(n: int, a: float, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Exact samples of a stationary Gauss-Markov process with lag-1 correlation ``a``."""
    e = rng.standard_normal(n)
    y = lfilter([sigma * math.sqrt(max(1.0 - a * a, 0.0))], [1.0, -a], e)
    # start in the stationary distribution: the state before the first sample is N(0, sigma^2)
    y_init = sigma * rng.standard_normal()
    return y + y_init * a ** np.arange(1, n + 1)


def _second_order(n: int, dt: float, tau: float, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Exact samples of the Dryden lateral/vertical process, correlation time ``tau = L / V``."""

    def cov(lag: np.ndarray) -> np.ndarray:
        x = np.abs(lag) * dt / tau
        return sigma**2 * (1.0 - 0.5 * x) * np.exp(-x)

    a = math.exp(-dt / tau)
    phi = np.array([1.0, -2.0 * a, a * a])  # AR part: double pole at a
    gam = cov(np.arange(-2, 4))  # lags -2..3

    def g(k: int) -> float:
        return float(gam[k + 2])

    # autocovariance of w_k = phi(B) y_k at lags 0 and 1 (it vanishes beyond lag 1)
    c = [sum(phi[i] * phi[j] * g(k + i - j) for i in range(3) for j in range(3)) for k in (0, 1)]
    rho1 = c[1] / c[0] if c[0] > 0 else 0.0
    rho1 = float(np.clip(rho1, -0.5, 0.5))
    theta = 0.0 if abs(rho1) < 1e-15 else (1.0 - math.sqrt(max(1.0 - 4.0 * rho1 * rho1, 0.0))) / (2.0 * rho1)
    var_e = c[0] / (1.0 + theta * theta)
    burn = int(math.ceil(20.0 * tau / dt)) + 3
    e = rng.standard_normal(n + burn) * math.sqrt(max(var_e, 0.0))
    y = lfilter([1.0, theta], phi, e)
    return y[burn:]


def wind_series(
    t: np.ndarray, params: WindParams, seed: int | None = None, airspeed: float | None = None
) -> np.ndarray:
    """Wind velocity (m/s, world frame, z up) at the uniform clock ``t``, shape ``(n, 3)``.

    ``seed`` overrides ``params.seed``; ``airspeed`` (m/s) is the speed used in the Dryden time
    scales ``L / V`` (default: the mean-wind speed, at least ``params.min_airspeed``).
    """
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValidationError(f"wind_series: 't' must be a non-empty 1-D clock, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValidationError("wind_series: 't' has non-finite values")
    n = t.size
    if params.mode == "off":
        return np.zeros((n, 3))
    mean = np.asarray(params.mean, dtype=np.float64)
    out = np.broadcast_to(mean, (n, 3)).copy()
    if params.mode == "gust":
        out += gust_profile(t, params.gust_start, params.gust_duration)[:, None] * np.asarray(
            params.gust_amplitude
        )
    elif params.mode == "dryden":
        if n < 2:
            raise ValidationError("wind_series: Dryden turbulence needs at least 2 samples")
        dt_all = np.diff(t)
        dt = float(dt_all.mean())
        if not dt > 0 or np.max(np.abs(dt_all - dt)) > 1e-6 * dt + 1e-12:
            raise ValidationError(
                "wind_series: 't' must be a uniform, increasing clock for Dryden turbulence"
            )
        speed = float(np.hypot(mean[0], mean[1]))
        v_air = airspeed if airspeed is not None else max(float(np.linalg.norm(mean)), params.min_airspeed)
        if not v_air > 0:
            raise ValidationError(f"wind_series: 'airspeed' must be > 0 m/s, got {v_air}")
        sigmas, lengths = dryden_scales(params)
        rng = np.random.default_rng(params.seed if seed is None else seed)
        u = _first_order(n, math.exp(-dt * v_air / lengths[0]), float(sigmas[0]), rng)
        v = _second_order(n, dt, lengths[1] / v_air, float(sigmas[1]), rng)
        w = _second_order(n, dt, lengths[2] / v_air, float(sigmas[2]), rng)
        if speed > 1e-9:
            ex = np.array([mean[0], mean[1], 0.0]) / speed
        else:
            ex = np.array([1.0, 0.0, 0.0])
        ey = np.array([-ex[1], ex[0], 0.0])
        out += u[:, None] * ex + v[:, None] * ey + w[:, None] * np.array([0.0, 0.0, 1.0])
    return out


@core
def wind_at_core(t, t_grid, series, out):  # pragma: no cover - compiled
    """Wind (3,) at one time ``t`` into ``out``: linear in ``series`` (n, 3) on ``t_grid`` (n,),
    held beyond the ends (the compiled core of :func:`wind_at`)."""
    n = t_grid.shape[0]
    if n == 1:
        out[0] = series[0, 0]
        out[1] = series[0, 1]
        out[2] = series[0, 2]
        return
    lo = 0
    hi = n
    while lo < hi:  # searchsorted(t_grid, t, side="right")
        mid = (lo + hi) >> 1
        if t_grid[mid] <= t:
            lo = mid + 1
        else:
            hi = mid
    i = min(max(lo - 1, 0), n - 2)
    t0 = t_grid[i]
    frac = min(max((t - t0) / (t_grid[i + 1] - t0), 0.0), 1.0)
    for c in range(3):
        out[c] = series[i, c] * (1.0 - frac) + series[i + 1, c] * frac


@core
def _wind_batch(tq, t_grid, series, out):  # pragma: no cover - compiled
    for k in range(tq.shape[0]):
        wind_at_core(tq[k], t_grid, series, out[k])


def wind_at(t_query: np.ndarray | float, t_grid: np.ndarray, series: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``series`` (n, 3) on ``t_grid`` (n,) at ``t_query`` (...,): (..., 3).

    Held constant beyond the ends of the grid.
    """
    tq = np.asarray(t_query, dtype=np.float64)
    tg = np.asarray(t_grid, dtype=np.float64)
    s = np.asarray(series, dtype=np.float64)
    if tg.ndim != 1 or s.shape != (tg.size, 3):
        raise ValidationError(f"wind_at: need t_grid (n,) and series (n, 3), got {tg.shape} and {s.shape}")
    out = np.empty(tq.shape + (3,))
    _wind_batch(
        np.array(tq, dtype=np.float64, order="C").reshape(-1),
        np.array(tg, dtype=np.float64, order="C"),
        np.array(s, dtype=np.float64, order="C"),
        out.reshape(-1, 3),
    )
    return out


register_effect(
    "wind",
    "dynamics",
    WindParams,
    "wind at the vehicle: constant, 1-cos gust or Dryden turbulence (MIL-F-8785C), world z up; "
    "off: exactly 0",
    default_on=False,
)
