"""Rotor thrust, torque and in-plane H-force from blade-element momentum theory (BEMT).

Effects registered here: ``rotor_inflow`` (the dependence of thrust and torque on the air velocity
through and across the disc) and ``rotor_drag`` (the in-plane H-force).

Frames and signs (per rotor, independent of the body frame)
-----------------------------------------------------------
``v_axial`` is the component of the hub's velocity *relative to the air* along the rotor axis
(the thrust direction): positive when climbing into the air above the disc. ``v_inplane >= 0`` is
the magnitude of the in-plane part of that velocity. ``thrust`` acts along the axis; ``torque``
is the aerodynamic torque about the axis, positive when it resists the rotation (it turns
negative only when the air drives the rotor, windmilling); ``h_force >= 0`` is the in-plane force
opposing ``v_inplane`` (the caller applies the direction); ``induced_velocity`` is the uniform
induced velocity at the disc, positive in the slipstream direction (opposite to the thrust).

Blade element (uniform inflow, rigid blades)
--------------------------------------------
At radius ``r`` and azimuth ``psi`` (``psi = 90 deg`` on the advancing side) the section sees

    U_T = Omega r + V_ip sin(psi)         tangential, along the blade motion
    U_P = v_axial + v_i                   through the disc, against the thrust
    U_R = V_ip cos(psi)                   radial (only its profile drag is kept)
    W   = sqrt(U_T^2 + U_P^2),  phi = atan2(U_P, U_T),  alpha = theta(r) - phi

with a linear chord ``c(r)`` and pitch ``theta(r)`` from the root cut-out to the tip. Per unit span
of one blade (lift ``L = 1/2 rho W^2 c c_l F``, drag ``D = 1/2 rho W^2 c c_d``):

    dT/dr = 1/2 rho c W (c_l F U_T - c_d U_P)         (= L cos phi - D sin phi)
    dF_x/dr = 1/2 rho c W (c_l F U_P + c_d U_T)       (= L sin phi + D cos phi, resists motion)
    dQ/dr = r dF_x/dr,     dH/dr = dF_x/dr sin(psi) + 1/2 rho c c_d W U_R cos(psi)

summed over ``N_b`` blades and averaged over azimuth (Gauss-Legendre in ``r``, uniform ``psi``).
``F`` is Prandtl's tip-loss factor ``F = (2/pi) arccos(exp(-N_b (R - r) / (2 r |sin phi|)))``
(Leishman 2006, Principles of Helicopter Aerodynamics, ch. 3; helix angle as below), applied to
the lift.

Airfoil: ``c_l = c_l,max x / (1 + x^4)^(1/4)`` with ``x = a (alpha - alpha_0) / c_l,max`` (linear
at small angles, saturating smoothly), tapered as ``cos^2(|alpha| - pi/2)`` to 0 at ``|alpha| = pi``
(reverse flow); ``c_d = c_d0 + c_d2 (alpha - alpha_md)^2``, blended with a ``tanh`` weight into the
flat-plate law ``c_d0 + 2 sin^2(alpha)`` (Hoerner 1965, normal-force coefficient ~2) beyond
``alpha_stall``, so that any angle of attack (descent, reverse flow, windmilling) gives bounded
forces.

Momentum side (Glauert, with an empirical vortex-ring-state branch)
-------------------------------------------------------------------
The uniform induced velocity ``v_i`` solves ``T_BE(v_i) = T_MT(v_i)`` with

    T_MT = 2 rho A v_i sqrt(V_ip^2 + U_a^2)

Glauert's forward-flight momentum relation (Leishman 2006, ch. 2; wake skew included) with the
axial mass-flow velocity ``U_a = |v_axial + v_i|`` in the normal working state (climb, hover) and in
the windmill-brake state (``v_axial < -2 v_i``). In between (``-2 <= v_axial / v_i <= 0``, the
vortex-ring and turbulent-wake states, where momentum theory has no solution), ``U_a = v_i G(r)``,
``r = v_axial / v_i``, where ``G`` is the image of Leishman's empirical fit of measured induced
velocities in axial descent (Leishman 2006, ch. 2, axial descent):

    v_i / v_h = kappa + k1 x + k2 x^2 + k3 x^3 + k4 x^4,   x = V_c / v_h in [-2, 0],
    kappa = 1.15, k1 = -1.125, k2 = -1.372, k3 = -1.718, k4 = -0.655

divided by ``kappa`` (the fit includes the real rotor's induced-power factor, our momentum side is
ideal) plus a linear correction of 2 % at most so that it meets the ideal branches exactly at
``x = 0`` and ``x = -2``: the result is continuous through all states, and with ``V_ip > 0`` the
vortex-ring effect fades as the in-plane flow dominates ``sqrt(V_ip^2 + U_a^2)``. For ``v_i < 0``
(negative thrust) the relation is applied with the axis reversed, ``T_MT(-v; V_c) = -T_MT(v; -V_c)``.
``T_MT`` is non-decreasing in ``v_i`` in every state and, with the monotone lift law below, the
blade-element thrust decreases with it (outside deep reverse flow), so the root is unique. It is
bracketed by ``[0, 1.02 sqrt(T_BE(0) / (2 rho A G))]`` for positive thrust (``G = 1`` when the
hub moves along the thrust, ``G = min G`` otherwise; mirrored for negative thrust), or by a tight
bracket around a warm-start guess, and found on all samples at once by the Anderson-Bjorck variant
of regula falsi started with one Newton step (superlinear; it never leaves the bracket; about six
blade-element evaluations per call).

Ground effect enters as ``ground_ratio = T_IGE / T_OGE`` from :mod:`sim.effects.ground_effect`:
the thrust is multiplied and the induced velocity divided by it at the same torque (the constant
power reading of Cheeseman & Bennett 1955).

``inflow_on=False`` gives the static law ``T = C_T0 rho n^2 D^4``, ``Q = C_Q0 rho n^2 D^5``
(``n`` in rev/s) with the coefficients that this BEMT gives at zero air velocity, the induced
velocity ``sqrt(T / (2 rho A))`` and the H-force evaluated at that static inflow.

Default propeller (assumption: a 5-inch, 2-blade, ~4.5-in pitch propeller such as a 5x4.5)
-----------------------------------------------------------------------------------------
Chord 15 mm at the 15 % root cut-out tapering linearly to 8 mm at the tip (10 mm at 0.75 R), pitch
27 deg at the root to 12 deg at the tip (15.8 deg at 0.75 R): with the zero-lift angle the thrust
vanishes at an advance ratio ``J = V / (n D)`` of 0.75, as in the UIUC measurements of propellers
with a pitch-to-diameter ratio near 0.9 (Brandt & Selig 2011, AIAA 2011-1255, UIUC Propeller Data
Site, e.g. GWS 5x4.3). Airfoil: lift slope 5.5 /rad, ``alpha_0 = -3.4 deg`` and a smooth lift
saturation at ``c_l,max = 1.4`` (a 3-4 % cambered thin section at Re ~ 5e4; Selig et al., Summary
of Low-Speed Airfoil Data, 1995-97), ``c_d0 = 0.04`` and ``c_d2 = 1.0`` (low-Reynolds profile drag;
McCrink & Gregory 2017, J. Aircraft, doi:10.2514/1.C033622). The lift law is monotone in the
angle of attack on purpose: with uniform inflow a post-stall lift drop makes the thrust balance
multi-valued in descent (a jump between branches), which a quasi-steady simulator must not show.

These defaults give ``C_T0 = 0.122`` and ``C_P0 = 2 pi C_Q0 = 0.050`` (figure of merit
``C_T^1.5 / (sqrt(pi/2) C_P) = 0.67``), inside the published static range ``C_T ~ 0.08-0.13``,
``C_P ~ 0.04-0.07`` of 5-10 inch propellers (Brandt & Selig 2011; Deters, Kleinke & Selig 2017,
AIAA 2017-3743). A 0.50 kg vehicle hovers at 1117 rad/s (10 670 rpm) with ``v_h = 6.3 m/s`` and
0.0102 N m of torque per rotor. The tests check the coefficients against that range.

Tip loss: the helix angle in Prandtl's factor is taken from the induced velocity alone,
``sin(phi_F) = |v_i| / sqrt(v_i^2 + (Omega r)^2)``, which equals the classical form in hover and
keeps the blade-element thrust monotone in ``v_i`` (a unique root) in climb and descent; it
under-predicts tip loss in fast climb.

Limitations: uniform inflow (no longitudinal inflow gradient, so no rotor-drag pitching moment or
inflow-driven rolling moment), no blade flapping or elasticity, no Reynolds or Mach effects, no
dynamic inflow (the inflow is quasi-steady).

Non-dimensional form and the precomputed table (``RotorParams.solver = "table"``, the default)
---------------------------------------------------------------------------------------------
With Reynolds-independent airfoil data and uniform inflow every velocity above scales with the tip
speed ``Omega R``: ``U_T / (Omega R) = r/R + mu sin(psi)``, ``U_P / (Omega R) = lambda_c + lambda_i``,
the angles ``phi``, ``alpha`` and the tip-loss helix depend on ratios only, and ``T_BE`` and ``T_MT``
are both ``rho A (Omega R)^2`` times a function of ratios (the VRS branch depends on ``v_axial / v_i``
only). The root ``lambda_i`` and the loads are therefore functions of the two advance ratios

    lambda_c = v_axial / (Omega R),    mu = v_inplane / (Omega R)

alone, for a given blade geometry and airfoil:

    C_T = T / (rho A (Omega R)^2),  C_Q = Q / (rho A (Omega R)^2 R),  C_H = H / (rho A (Omega R)^2),
    lambda_i = v_i / (Omega R)

(``ground_ratio`` then multiplies the thrust and divides ``v_i`` as above). The tests check this
claim with the exact solver at two rotor speeds and two densities.

The default solver tabulates ``C_T, C_Q, C_H, lambda_i`` once per distinct :class:`RotorParams`
with the exact vectorised solver (at ``Omega R = 1``, ``rho = 1`` and an induced-velocity
tolerance of ``1e-10 Omega R``) and evaluates them by piecewise bicubic Hermite interpolation in a
numba kernel (:func:`table_lookup`, :func:`table_rotor_forces`). The node derivatives are those of
cubic splines through the node values along each grid line (a tensor-product bicubic spline on
each smooth piece): not-a-knot ends, and at ``mu = 0`` the symmetry of each quantity, ``f' = 0``
for the even ``C_T, C_Q, lambda_i`` and ``f'' = 0`` for the odd ``C_H`` (set exactly to 0 at
``mu = 0``, so that axial flow gives exactly no H-force). Bicubic was chosen over bilinear by
measurement: on the default grid and the flight-like test set of tests/test_rotor_table.py it is
18-40 times more accurate (max error 2e-4 against 8e-3 of the hover value); bilinear would need
about 30 times the nodes for the same accuracy. The 16-term sum costs little next to the cell
search and coordinate map that both need (about 0.1 us per rotor in all).

The solution is not smooth everywhere, and the grid follows the places where it bends:

* at ``lambda_c = 0`` the momentum side switches from the climb branch to the vortex-ring branch
  (a kink at every ``mu``): a break of the grid (a doubled node line, a separate spline on each
  side);
* at the vortex-ring / windmill-brake boundary ``v_axial = -2 v_i`` (another kink, strong in axial
  flight and fading with ``mu``) whose position ``lambda_b(mu)`` moves from about -0.21 at ``mu = 0``
  to -0.05 at ``mu = 1``; on the windmill side of it the curvature is very large in a thin layer
  (momentum theory's ``dT_MT / dv_i = 0`` there). The table is therefore built on a mapped axial
  coordinate ``s(lambda_c, mu)``, piecewise: ``s = lambda_c`` in climb, ``s = s_b lambda_c / lambda_b(mu)``
  in the vortex-ring band, and ``s = s_b - (s_b - lambda_min) sqrt((lambda_b - lambda_c) / (lambda_b -
  lambda_min))`` on the windmill side, with ``s_b = lambda_b(0)``: the boundary is the grid line
  ``s = s_b`` (another break) at every ``mu``, the band is resolved equally at every ``mu``, and
  the square root packs nodes into the layer (there ``d/ds = 0`` at ``s_b`` is the spline's end
  condition: a quantity smooth in ``lambda_c`` has zero slope in ``s``). ``lambda_b(mu)`` is the root of
  ``C_T,BE(lambda_c = -2a, lambda_i = a, mu) = 2 a sqrt(mu^2 + a^2)`` (both momentum branches agree
  there), tabulated at the ``mu`` nodes and interpolated with the same cubic Hermite scheme. A rotor
  without that boundary (e.g. a lift-free blade) gets a constant ``lambda_b``.
* nodes are denser in the vortex-ring band than in climb and windmill states and denser below
  ``mu = 0.2`` (hover to forward-flight transition) than above.

The default grid, ``lambda_c`` in [-1, 1], ``mu`` in [0, 1] (161 x 57 nodes, 1.2 MB), reproduces the
exact solver within 0.1 % of the local value or 0.05 % of the hover value of the same quantity at
the same rotor speed and density (hover thrust for the H-force), whichever is larger: on the dense
random flight set of tests/test_rotor_table.py the largest errors are 0.3 of that bound (torque),
7.7e-5, 1.4e-4, 3.4e-5 and 2.1e-4 of the hover thrust, torque, thrust and induced velocity for
thrust, torque, H-force and induced velocity; on the line ``lambda_c = 0`` (level flight) the
relative error is about 1e-6. Samples outside the grid (a rotor spinning up, extreme descent or
edgewise flight) are solved exactly, those samples only, rather than clamped: clamping would
silently return the forces of a different flight state, and such samples are rare. The kernels
themselves can clamp instead (``clamp=True``) for use inside a compiled step, where the exact
solver is not available.
The table is built lazily with the exact solver (0.8 s on the project machine; see
:func:`rotor_table_info`), kept in memory per parameter set and cached on disk
(``$XDG_CACHE_HOME/aio-testbed`` or ``~/.cache/aio-testbed``, loaded in a few ms;
``AIO_TESTBED_NO_DISK_CACHE=1`` turns the disk cache off). The file name is a hash of the
parameters, the table format and this module's source, so that any change of the model rebuilds
it; files are written atomically, and a corrupt or foreign file is rebuilt. ``bench/bench_rotor.py``
measures the speed: about 130 times the exact solver for the 4 rotors of one step (8 us per call,
mostly Python overhead) and 800 times on a 10 000-sample trajectory.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import logging
import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.interpolate import CubicSpline

from flightlog.errors import ValidationError

from ..jit import core
from .registry import register_effect

__all__ = [
    "RotorParams",
    "RotorForces",
    "rotor_forces",
    "hover_induced_velocity",
    "thrust_coefficient",
    "torque_coefficient",
    "static_coefficients",
    "momentum_thrust",
    "vrs_induced_velocity_ratio",
    "blade_element_loads",
    "OMEGA_STOPPED",
    "RotorTable",
    "rotor_table",
    "rotor_table_info",
    "table_cache_dir",
    "table_lookup",
    "table_rotor_forces",
]

_TINY = 1e-12
#: rad/s; a rotor slower than this counts as stopped (all outputs exactly 0)
OMEGA_STOPPED = 1e-3

#: Leishman (2006) ch. 2: fit of measured v_i / v_h in axial descent, -2 <= V_c / v_h <= 0.
VRS_FIT_KAPPA = 1.15
VRS_FIT_COEFFS = (-1.125, -1.372, -1.718, -0.655)


@dataclass(frozen=True)
class RotorParams:
    """Blade geometry, airfoil and solver settings of one rotor (SI units, angles in rad)."""

    radius: float = 0.0635  # m, 5-inch propeller
    n_blades: int = 2
    root_cutout: float = 0.15  # fraction of the radius where the blade starts
    chord_root: float = 0.015  # m at the root cut-out
    chord_tip: float = 0.008  # m at the tip
    pitch_root: float = math.radians(27.0)  # blade pitch (twist) at the root cut-out
    pitch_tip: float = math.radians(12.0)  # blade pitch at the tip
    lift_slope: float = 5.5  # dc_l/dalpha, 1/rad
    alpha_zero_lift: float = math.radians(-3.4)
    cl_max: float = 1.4  # level at which the lift saturates smoothly
    cd0: float = 0.04  # minimum profile drag coefficient
    cd2: float = 1.0  # quadratic drag term, 1/rad^2
    alpha_min_drag: float = math.radians(3.0)  # angle of attack of minimum drag
    alpha_stall: float = 0.30  # rad from zero lift where the drag is half way to the flat-plate law
    stall_width: float = 0.06  # rad, width of that tanh blend
    tip_loss: bool = True  # Prandtl tip-loss factor on the lift
    n_elements: int = 12  # Gauss-Legendre points along the span
    n_azimuth: int = 8  # uniform azimuth points (used when v_inplane > 0)
    tolerance: float = 1e-6  # m/s, on the induced velocity
    max_iterations: int = 60
    # evaluation: "table" interpolates the tabulated non-dimensional BEMT (module docstring),
    # "exact" solves the inflow at every call
    solver: str = "table"
    table_lambda_min: float = -1.0  # table range of lambda_c = v_axial / (Omega R)
    table_lambda_max: float = 1.0
    table_mu_max: float = 1.0  # table range [0, table_mu_max] of mu = v_inplane / (Omega R)
    table_lambda_nodes: int = 161  # distinct nodes along lambda_c (denser in the vortex-ring band)
    table_mu_nodes: int = 57  # nodes along mu (denser below mu = 0.2)

    def __post_init__(self) -> None:
        def bad(field: str, why: str) -> None:
            raise ValidationError(f"RotorParams: field '{field}' {why}")

        if not self.radius > 0:
            bad("radius", f"must be > 0 m, got {self.radius}")
        if int(self.n_blades) != self.n_blades or self.n_blades < 1:
            bad("n_blades", f"must be a positive integer, got {self.n_blades}")
        if not 0.0 <= self.root_cutout < 1.0:
            bad("root_cutout", f"must be in [0, 1) (fraction of the radius), got {self.root_cutout}")
        if not (self.chord_root > 0 and self.chord_tip > 0):
            bad("chord_root/chord_tip", f"must be > 0 m, got {self.chord_root}, {self.chord_tip}")
        if self.lift_slope < 0 or self.cd0 < 0 or self.cd2 < 0:
            bad("lift_slope/cd0/cd2", "must be >= 0")
        if not self.cl_max > 0:
            bad("cl_max", f"must be > 0, got {self.cl_max}")
        if not self.stall_width > 0:
            bad("stall_width", f"must be > 0 rad, got {self.stall_width}")
        if self.n_elements < 2 or self.n_azimuth < 1:
            bad("n_elements/n_azimuth", f"need >= 2 and >= 1, got {self.n_elements}, {self.n_azimuth}")
        if not self.tolerance > 0 or self.max_iterations < 1:
            bad("tolerance/max_iterations", "must be > 0 and >= 1")
        if self.solver not in ("table", "exact"):
            bad("solver", f"must be 'table' or 'exact', got {self.solver!r}")
        if not (self.table_lambda_min < -0.05 and self.table_lambda_max > 0.05):
            bad(
                "table_lambda_min/table_lambda_max",
                f"need table_lambda_min < -0.05 and table_lambda_max > 0.05, "
                f"got {self.table_lambda_min}, {self.table_lambda_max}",
            )
        if not self.table_mu_max > 0.05:
            bad("table_mu_max", f"must be > 0.05, got {self.table_mu_max}")
        if int(self.table_lambda_nodes) != self.table_lambda_nodes or self.table_lambda_nodes < 16:
            bad("table_lambda_nodes", f"must be an integer >= 16, got {self.table_lambda_nodes}")
        if int(self.table_mu_nodes) != self.table_mu_nodes or self.table_mu_nodes < 6:
            bad("table_mu_nodes", f"must be an integer >= 6, got {self.table_mu_nodes}")

    @property
    def disc_area(self) -> float:
        """Disc area pi R^2, m^2."""
        return math.pi * self.radius**2

    @property
    def diameter(self) -> float:
        return 2.0 * self.radius

    @property
    def solidity(self) -> float:
        """Solidity ``N_b c_mean (1 - root_cutout) / (pi R)`` of the bladed span."""
        c_mean = 0.5 * (self.chord_root + self.chord_tip) * (1.0 - self.root_cutout)
        return self.n_blades * c_mean / (math.pi * self.radius)


@dataclass(frozen=True)
class RotorForces:
    """Loads and inflow of rotors, arrays of the broadcast input shape."""

    thrust: np.ndarray  # N, along the rotor axis
    torque: np.ndarray  # N m, aerodynamic torque, positive resisting the rotation
    h_force: np.ndarray  # N, in-plane force magnitude opposing v_inplane (>= 0)
    induced_velocity: np.ndarray  # m/s at the disc, positive along the slipstream
    inflow_ratio: np.ndarray  # (v_axial + v_i) / (Omega R)
    advance_ratio: np.ndarray  # v_inplane / (Omega R)


# ---------------------------------------------------------------------------------------------
# helpers that do not need the blade geometry
# ---------------------------------------------------------------------------------------------
def hover_induced_velocity(thrust: np.ndarray | float, rho: np.ndarray | float, radius: float) -> np.ndarray:
    """Momentum-theory hover induced velocity ``v_h = sqrt(|T| / (2 rho pi R^2))`` (m/s)."""
    t = np.abs(np.asarray(thrust, dtype=np.float64))
    return np.sqrt(t / (2.0 * np.asarray(rho, dtype=np.float64) * math.pi * radius**2))


def thrust_coefficient(
    thrust: np.ndarray | float, omega: np.ndarray | float, rho: np.ndarray | float, radius: float
) -> np.ndarray:
    """Propeller-convention ``C_T = T / (rho n^2 D^4)``, ``n = omega / 2 pi`` rev/s (0 where omega = 0)."""
    n = np.asarray(omega, dtype=np.float64) / (2.0 * math.pi)
    den = np.asarray(rho, dtype=np.float64) * n**2 * (2.0 * radius) ** 4
    return np.where(den > 0, np.asarray(thrust, dtype=np.float64) / np.where(den > 0, den, 1.0), 0.0)


def torque_coefficient(
    torque: np.ndarray | float, omega: np.ndarray | float, rho: np.ndarray | float, radius: float
) -> np.ndarray:
    """``C_Q = Q / (rho n^2 D^5)``; the power coefficient is ``C_P = 2 pi C_Q``."""
    n = np.asarray(omega, dtype=np.float64) / (2.0 * math.pi)
    den = np.asarray(rho, dtype=np.float64) * n**2 * (2.0 * radius) ** 5
    return np.where(den > 0, np.asarray(torque, dtype=np.float64) / np.where(den > 0, den, 1.0), 0.0)


def vrs_induced_velocity_ratio(x: np.ndarray | float) -> np.ndarray:
    """Ideal-rotor ``v_i / v_h`` in axial descent ``x = V_c / v_h`` in [-2, 0] (VRS branch).

    Leishman's fit divided by kappa, with the linear correction that makes it 1 at both ends.
    """
    x = np.asarray(x, dtype=np.float64)
    k1, k2, k3, k4 = VRS_FIT_COEFFS

    def fit(z: np.ndarray | float) -> np.ndarray:
        return (VRS_FIT_KAPPA + k1 * z + k2 * z**2 + k3 * z**3 + k4 * z**4) / VRS_FIT_KAPPA

    end = float(fit(-2.0))
    return fit(x) + 0.5 * x * (end - 1.0)


def _vrs_table(n: int = 401) -> tuple[np.ndarray, np.ndarray, float]:
    """Tabulate ``G(r) = (v_h / v_i)^2`` against ``r = V_c / v_i`` on the VRS branch."""
    x = np.linspace(-2.0, 0.0, n)
    f = vrs_induced_velocity_ratio(x)
    r = x / f
    if not np.all(np.diff(r) > 0):  # pragma: no cover - a property of the fit, checked once
        raise RuntimeError("VRS fit: V_c/v_i is not monotonic in V_c/v_h")
    g = 1.0 / f**2
    return r, g, float(g.min())


_VRS_R, _VRS_G, VRS_G_MIN = _vrs_table()


def momentum_thrust(
    v_i: np.ndarray, v_axial: np.ndarray, v_inplane: np.ndarray, rho: np.ndarray, area: float
) -> np.ndarray:
    """Thrust (N) that the momentum side assigns to induced velocity ``v_i`` (all states).

    ``T = sign(v) 2 rho A |v| sqrt(V_ip^2 + U_a^2)`` with ``U_a`` as in the module docstring.
    """
    v = np.asarray(v_i, dtype=np.float64)
    sgn = np.where(v < 0, -1.0, 1.0)
    a = np.abs(v)
    vc = sgn * v_axial
    ratio = vc / np.maximum(a, _TINY)
    in_vrs = (vc < 0.0) & (-vc < 2.0 * a)
    g = np.interp(np.clip(ratio, -2.0, 0.0), _VRS_R, _VRS_G)
    u_axial = np.where(in_vrs, a * g, np.abs(vc + a))
    return sgn * 2.0 * rho * area * a * np.sqrt(v_inplane**2 + u_axial**2)


# ---------------------------------------------------------------------------------------------
# blade geometry (cached per parameter set)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Grid:
    r: np.ndarray  # (1, 1, E) radii, m
    w: np.ndarray  # (1, 1, E) Gauss weights, m
    chord: np.ndarray  # (1, 1, E)
    pitch: np.ndarray  # (1, 1, E)
    tip_fac: np.ndarray  # (1, 1, E) N_b (R - r) / (2 r)
    sin_psi: np.ndarray  # (1, Z, 1)
    cos_psi: np.ndarray  # (1, Z, 1)


@functools.lru_cache(maxsize=64)
def _grid(params: RotorParams, n_azimuth: int) -> _Grid:
    x, w = np.polynomial.legendre.leggauss(int(params.n_elements))
    r0 = params.root_cutout * params.radius
    half = 0.5 * (params.radius - r0)
    r = r0 + (x + 1.0) * half
    frac = (r - r0) / (params.radius - r0)
    chord = params.chord_root + (params.chord_tip - params.chord_root) * frac
    pitch = params.pitch_root + (params.pitch_tip - params.pitch_root) * frac
    tip_fac = 0.5 * params.n_blades * (params.radius - r) / r
    psi = 2.0 * math.pi * (np.arange(n_azimuth) + 0.5) / n_azimuth
    shape_e = (1, 1, r.size)
    shape_z = (1, n_azimuth, 1)
    return _Grid(
        r.reshape(shape_e),
        (w * half).reshape(shape_e),
        chord.reshape(shape_e),
        pitch.reshape(shape_e),
        tip_fac.reshape(shape_e),
        np.sin(psi).reshape(shape_z),
        np.cos(psi).reshape(shape_z),
    )


def _airfoil(alpha: np.ndarray, p: RotorParams) -> tuple[np.ndarray, np.ndarray]:
    """Section c_l, c_d at any angle of attack (wrapped to [-pi, pi))."""
    a = np.mod(alpha + math.pi, 2.0 * math.pi) - math.pi
    x = p.lift_slope * (a - p.alpha_zero_lift) / p.cl_max
    ax = np.abs(x)
    ax2 = ax * ax
    cl = p.cl_max * x / np.sqrt(np.sqrt(1.0 + ax2 * ax2))  # linear, saturating smoothly at cl_max
    beyond = np.maximum(np.abs(a) - 0.5 * math.pi, 0.0)  # reverse flow: taper to 0 at +-pi
    cl = cl * np.cos(beyond) ** 2
    s = 0.5 * (1.0 + np.tanh((np.abs(a - p.alpha_zero_lift) - p.alpha_stall) / p.stall_width))
    sa = np.sin(a)
    cd = (1.0 - s) * (p.cd0 + p.cd2 * (a - p.alpha_min_drag) ** 2) + s * (p.cd0 + 2.0 * sa * sa)
    return cl, cd


def _section(g: _Grid, p: RotorParams, omega, u_p, v_ip, v_i):
    """Velocities and coefficients on the (N, Z, E) grid."""
    u_t = omega * g.r + v_ip * g.sin_psi
    w_rel = np.sqrt(u_t * u_t + u_p * u_p)
    phi = np.arctan2(u_p, u_t)
    cl, cd = _airfoil(g.pitch - phi, p)
    if p.tip_loss:
        # helix angle of the wake from the induced velocity (module docstring)
        sin_phi = np.abs(v_i) / np.maximum(np.sqrt(v_i * v_i + (omega * g.r) ** 2), _TINY)
        f = g.tip_fac / np.maximum(sin_phi, 1e-9)
        cl = cl * (2.0 / math.pi) * np.arccos(np.exp(-np.minimum(f, 700.0)))
    return u_t, w_rel, cl, cd


def _thrust_be(g: _Grid, p: RotorParams, omega, u_p, v_ip, rho, v_i) -> np.ndarray:
    u_t, w_rel, cl, cd = _section(g, p, omega, u_p, v_ip, v_i)
    dt = (0.5 * rho) * g.chord * w_rel * (cl * u_t - cd * u_p)
    return p.n_blades * np.mean(np.sum(dt * g.w, axis=-1), axis=-1)


def _loads_be(g: _Grid, p: RotorParams, omega, u_p, v_ip, rho, v_i):
    u_t, w_rel, cl, cd = _section(g, p, omega, u_p, v_ip, v_i)
    q = (0.5 * rho) * g.chord * w_rel
    dt = q * (cl * u_t - cd * u_p)
    dfx = q * (cl * u_p + cd * u_t)
    dh = dfx * g.sin_psi + q * cd * (v_ip * g.cos_psi) * g.cos_psi
    nb = p.n_blades
    thrust = nb * np.mean(np.sum(dt * g.w, axis=-1), axis=-1)
    torque = nb * np.mean(np.sum(dfx * g.r * g.w, axis=-1), axis=-1)
    h = nb * np.mean(np.sum(dh * g.w, axis=-1), axis=-1)
    return thrust, torque, h


def blade_element_loads(omega, v_axial, v_i, v_inplane, rho, params: RotorParams) -> tuple[np.ndarray, ...]:
    """Blade-element thrust, torque and H-force (N, N m, N) at a given uniform induced velocity.

    The flow through the disc is ``u_p = v_axial + v_i``; ``v_i`` also sets the tip-loss helix.
    Broadcasts; used by the solver and exposed for checks.
    """
    omega, v_ax, v_i, v_ip, rho = (
        np.asarray(a, dtype=np.float64) for a in (omega, v_axial, v_i, v_inplane, rho)
    )
    shape = np.broadcast_shapes(omega.shape, v_ax.shape, v_i.shape, v_ip.shape, rho.shape)
    om, va, vi, vp, rh = (np.broadcast_to(a, shape).reshape(-1, 1, 1) for a in (omega, v_ax, v_i, v_ip, rho))
    flat = [om, va + vi, vp, rh, vi]
    n_az = params.n_azimuth if np.any(flat[2] > 0) else 1
    t, q, h = _loads_be(_grid(params, n_az), params, *flat)
    return t.reshape(shape), q.reshape(shape), h.reshape(shape)


@functools.lru_cache(maxsize=64)
def static_coefficients(params: RotorParams) -> tuple[float, float]:
    """``(C_T0, C_Q0)`` that the BEMT gives at zero air velocity (propeller convention).

    Without Reynolds effects they do not depend on the rotor speed; evaluated at 1000 rad/s.
    """
    omega, rho = 1000.0, 1.225
    f = rotor_forces(omega, 0.0, 0.0, rho, _exact_params(params), inflow_on=True)
    return (
        float(thrust_coefficient(f.thrust, omega, rho, params.radius)),
        float(torque_coefficient(f.torque, omega, rho, params.radius)),
    )


# ---------------------------------------------------------------------------------------------
# the solver
# ---------------------------------------------------------------------------------------------
def _check(name: str, arr: np.ndarray, nonneg: bool = False, positive: bool = False) -> None:
    if not np.all(np.isfinite(arr)):
        raise ValidationError(f"rotor_forces: argument '{name}' has non-finite values (NaN or inf)")
    if nonneg and np.any(arr < 0):
        raise ValidationError(
            f"rotor_forces: argument '{name}' has negative values (min {arr.min():.6g}); "
            "it is a magnitude >= 0"
        )
    if positive and np.any(arr <= 0):
        raise ValidationError(f"rotor_forces: argument '{name}' must be > 0 (min {arr.min():.6g})")


def _solve_inflow(g: _Grid, p: RotorParams, omega, v_ax, v_ip, rho, v_guess=None) -> np.ndarray:
    """Induced velocity v_i (N,1,1) solving T_BE(v) = T_MT(v) (bracketed Anderson-Bjorck).

    ``v_guess`` (out-of-ground-effect v_i, e.g. the previous step's) first tries a tight bracket
    around it; samples where it does not bracket the root fall back to the global bracket.
    """
    area = p.disc_area

    def resid(v):
        return _thrust_be(g, p, omega, v_ax + v, v_ip, rho, v)[:, None, None] - momentum_thrust(
            v, v_ax, v_ip, rho, area
        )

    ok = np.zeros(v_ax.shape, dtype=bool)
    if v_guess is not None:
        half = 0.02 * np.abs(v_guess) + 0.02
        lo, hi = v_guess - half, v_guess + half
        f_lo, f_hi = resid(lo), resid(hi)
        ok = (f_lo >= 0.0) & (f_hi <= 0.0)
        x_prev, f_prev = hi, f_hi
        den = f_lo - f_hi
        x = np.where(den > 0.0, (lo * (-f_hi) + hi * f_lo) / np.where(den > 0.0, den, 1.0), v_guess)
    if not np.all(ok):
        w_lo, w_hi, w_flo, w_fhi, w_x, w_xp, w_fp = _global_bracket(resid, g, p, omega, v_ax, v_ip, rho)
        if v_guess is None:
            lo, hi, f_lo, f_hi, x, x_prev, f_prev = w_lo, w_hi, w_flo, w_fhi, w_x, w_xp, w_fp
        else:
            lo, hi = np.where(ok, lo, w_lo), np.where(ok, hi, w_hi)
            f_lo, f_hi = np.where(ok, f_lo, w_flo), np.where(ok, f_hi, w_fhi)
            x, x_prev, f_prev = np.where(ok, x, w_x), np.where(ok, x_prev, w_xp), np.where(ok, f_prev, w_fp)
    x = np.clip(x, lo, hi)
    # Anderson-Bjorck regula falsi from x: superlinear, never leaves [lo, hi]
    side = np.zeros(lo.shape)
    for it in range(p.max_iterations):
        if it > 0:
            den = f_lo - f_hi
            safe = np.abs(den) > 0.0
            x = np.where(safe, (lo * (-f_hi) + hi * f_lo) / np.where(safe, den, 1.0), 0.5 * (lo + hi))
            x = np.clip(x, lo, hi)
        f_x = resid(x)
        # error estimate |f| / |secant slope| of the last two iterates
        err = np.abs(f_x) * np.abs(x - x_prev) / np.maximum(np.abs(f_x - f_prev), _TINY)
        x_prev, f_prev = x, f_x
        to_hi = f_x <= 0.0  # the root is in [lo, x]: x replaces hi
        # when the same end is kept twice, scale its residual (Anderson-Bjorck factor, else 1/2)
        m_lo = 1.0 - f_x / np.where(f_hi != 0.0, f_hi, 1.0)
        m_lo = np.where(m_lo > 0.0, m_lo, 0.5)
        m_hi = 1.0 - f_x / np.where(f_lo != 0.0, f_lo, 1.0)
        m_hi = np.where(m_hi > 0.0, m_hi, 0.5)
        f_lo = np.where(to_hi & (side < 0), m_lo * f_lo, f_lo)
        f_hi = np.where(~to_hi & (side > 0), m_hi * f_hi, f_hi)
        hi = np.where(to_hi, x, hi)
        f_hi = np.where(to_hi, f_x, f_hi)
        lo = np.where(to_hi, lo, x)
        f_lo = np.where(to_hi, f_lo, f_x)
        side = np.where(to_hi, -1.0, 1.0)
        if np.all((err < 0.1 * p.tolerance) | (hi - lo < p.tolerance) | (f_x == 0.0)):
            break
    return x


def _global_bracket(resid, g: _Grid, p: RotorParams, omega, v_ax, v_ip, rho):
    """Bracket of the root from T_BE(0) and the first (Newton) point inside it."""
    area = p.disc_area
    t0 = _thrust_be(g, p, omega, v_ax, v_ip, rho, np.zeros_like(v_ax))[:, None, None]
    pos = t0 >= 0.0
    # |M(v)| >= 2 rho A |v| max(G |v|, V_ip) with G = 1 when the flow through the disc cannot be
    # in the vortex-ring branch (moving along the thrust), G_min otherwise; T_BE is monotone in
    # v, so M(bound) >= |T_BE(0)| puts the root inside.
    scale = 2.0 * rho * area
    g_low = np.where((v_ax >= 0.0) == pos, 1.0, VRS_G_MIN)
    bound = np.sqrt(np.abs(t0) / (scale * g_low))
    bound = np.minimum(bound, np.abs(t0) / np.maximum(scale * v_ip, _TINY))
    bound = 1.02 * bound + 1e-9
    lo = np.where(pos, 0.0, -bound)
    hi = np.where(pos, bound, 0.0)
    f_outer = resid(np.where(pos, hi, lo))
    f_lo = np.where(pos, t0, f_outer)
    f_hi = np.where(pos, f_outer, t0)
    # safeguard: widen where the sign change is not bracketed (not seen with a monotone T_BE)
    for _ in range(8):
        bad_hi = f_hi > 0.0
        bad_lo = f_lo < 0.0
        if not (np.any(bad_hi) or np.any(bad_lo)):
            break
        width = hi - lo
        hi = np.where(bad_hi, hi + width, hi)
        lo = np.where(bad_lo, lo - width, lo)
        f_hi = np.where(bad_hi, resid(hi), f_hi)
        f_lo = np.where(bad_lo, resid(lo), f_lo)
    # first point: Newton from the outer end, F' ~ (secant of T_BE over the bracket) - M'(outer)
    outer = np.where(pos, hi, lo)
    f_outer = np.where(pos, f_hi, f_lo)
    m_outer = momentum_thrust(outer, v_ax, v_ip, rho, area)
    h_fd = 1e-6 * np.abs(outer) + 1e-9
    dm = (momentum_thrust(outer - h_fd, v_ax, v_ip, rho, area) - m_outer) / (-h_fd)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = (f_outer + m_outer - t0) / outer - dm
        x = outer - f_outer / slope
    x = np.where(np.isfinite(x), np.clip(x, lo, hi), 0.5 * (lo + hi))
    return lo, hi, f_lo, f_hi, x, outer, f_outer


def rotor_forces(
    omega: np.ndarray | float,
    v_axial: np.ndarray | float,
    v_inplane: np.ndarray | float,
    rho: np.ndarray | float,
    params: RotorParams,
    ground_ratio: np.ndarray | float = 1.0,
    inflow_on: bool = True,
    drag_on: bool = True,
    induced_velocity_guess: np.ndarray | float | None = None,
) -> RotorForces:
    """Thrust, torque, H-force and inflow of rotors (see the module docstring for the model).

    Parameters broadcast together (any leading shape):

    omega
        Rotor speed magnitude, rad/s, >= 0. ``omega <= OMEGA_STOPPED`` (1e-3 rad/s) gives all-zero
        outputs (a stopped rotor: no thrust, torque, H-force or induced velocity).
    v_axial
        Hub velocity relative to the air along the thrust axis, m/s (+ climbing).
    v_inplane
        Magnitude (>= 0) of the in-plane hub velocity relative to the air, m/s.
    rho
        Air density, kg/m^3.
    ground_ratio
        ``T_IGE / T_OGE`` (>= 1 near the floor, exactly 1 away from it or with the effect off).
    inflow_on
        ``rotor_inflow`` effect; off gives the static coefficients (module docstring).
    drag_on
        ``rotor_drag`` effect; off gives ``h_force`` exactly 0.
    induced_velocity_guess
        Optional warm start (e.g. the previous step's ``induced_velocity``, same shape): the
        exact solver first tries a tight bracket around it, which saves about a third of the work
        in a stepping simulation. The result does not depend on it beyond the tolerance. The table
        uses it only for the samples outside its grid.

    ``params.solver`` selects the evaluation: ``"table"`` (default) interpolates the tabulated
    non-dimensional solution (:func:`rotor_table`, module docstring) and solves exactly only the
    samples outside the table's grid; ``"exact"`` solves the inflow of every sample.
    """
    if params.solver == "table":
        return _rotor_forces_table(
            omega, v_axial, v_inplane, rho, params, ground_ratio, inflow_on, drag_on, induced_velocity_guess
        )
    omega_a = np.asarray(omega, dtype=np.float64)
    vax_a = np.asarray(v_axial, dtype=np.float64)
    vip_a = np.asarray(v_inplane, dtype=np.float64)
    rho_a = np.asarray(rho, dtype=np.float64)
    kg_a = np.asarray(ground_ratio, dtype=np.float64)
    _check_inputs(omega_a, vax_a, vip_a, rho_a, kg_a)
    return _rotor_forces_exact(
        omega_a, vax_a, vip_a, rho_a, kg_a, params, inflow_on, drag_on, induced_velocity_guess
    )


def _check_inputs(omega_a, vax_a, vip_a, rho_a, kg_a) -> None:
    _check("omega", omega_a, nonneg=True)
    _check("v_axial", vax_a)
    _check("v_inplane", vip_a, nonneg=True)
    _check("rho", rho_a, positive=True)
    _check("ground_ratio", kg_a, positive=True)


def _rotor_forces_exact(
    omega_a: np.ndarray,
    vax_a: np.ndarray,
    vip_a: np.ndarray,
    rho_a: np.ndarray,
    kg_a: np.ndarray,
    params: RotorParams,
    inflow_on: bool,
    drag_on: bool,
    induced_velocity_guess,
) -> RotorForces:
    """The exact solver on validated float64 arrays (``solver="exact"``, and the table's fallback)."""
    shape = np.broadcast_shapes(omega_a.shape, vax_a.shape, vip_a.shape, rho_a.shape, kg_a.shape)
    om, vax, vip, rh, kg = (
        np.broadcast_to(a, shape).reshape(-1, 1, 1) for a in (omega_a, vax_a, vip_a, rho_a, kg_a)
    )
    spinning = om > OMEGA_STOPPED
    om_s = np.where(spinning, om, 1.0)  # avoid 0/0 in ratios; outputs are masked below
    n_az = params.n_azimuth if np.any(vip > 0) else 1
    g = _grid(params, n_az)
    area = params.disc_area
    if inflow_on:
        guess = None
        if induced_velocity_guess is not None:
            gv = np.asarray(induced_velocity_guess, dtype=np.float64)
            _check("induced_velocity_guess", gv)
            guess = np.broadcast_to(gv, shape).reshape(-1, 1, 1) * kg  # back to out of ground effect
        v_i = _solve_inflow(g, params, om_s, vax, vip, rh, guess)
        thrust, torque, h = _loads_be(g, params, om_s, vax + v_i, vip, rh, v_i)
        thrust, torque, h = thrust[:, None, None], torque[:, None, None], h[:, None, None]
    else:
        ct0, cq0 = static_coefficients(params)
        n_rev = om_s / (2.0 * math.pi)
        thrust = ct0 * rh * n_rev**2 * params.diameter**4
        torque = cq0 * rh * n_rev**2 * params.diameter**5
        v_i = np.sqrt(np.abs(thrust) / (2.0 * rh * area))
        if np.any(vip > 0):
            h = _loads_be(g, params, om_s, v_i, vip, rh, v_i)[2][:, None, None]
        else:
            h = np.zeros_like(v_i)
    thrust = thrust * kg
    v_i = v_i / kg
    tip_speed = om_s * params.radius
    zero = np.zeros_like(thrust)

    def out(a: np.ndarray) -> np.ndarray:
        return np.where(spinning, a, zero).reshape(shape)

    h_out = out(np.maximum(h, 0.0)) if drag_on else np.zeros(shape)
    return RotorForces(
        thrust=out(thrust),
        torque=out(torque),
        h_force=h_out,
        induced_velocity=out(v_i),
        inflow_ratio=out((vax + v_i) / tip_speed),
        advance_ratio=out(vip / tip_speed),
    )


# ---------------------------------------------------------------------------------------------
# the precomputed non-dimensional table (solver="table", module docstring)
# ---------------------------------------------------------------------------------------------
#: version of the table construction and file layout (part of the disk-cache key)
_TABLE_FORMAT = 1
#: induced-velocity tolerance of the table build, as a fraction of the tip speed
_TABLE_TOLERANCE = 1e-10
_TABLE_MAX_ITERATIONS = 200
_TABLE_CHUNK = 2048  # samples per exact solve during the build (bounds the memory)
#: relative node spacing of the lambda segments: windmill side, vortex-ring band, climb, fast climb
_LAMBDA_SPACING = (2.0, 1.0, 2.0, 4.0)
_LAMBDA_FAST_CLIMB = 0.3  # lambda_c where the fast-climb segment starts
#: relative node spacing of the mu segments below and above _MU_KNEE
_MU_SPACING = (1.0, 2.0)
_MU_KNEE = 0.2
#: parity in mu of the tabulated quantities C_T, C_Q, C_H, lambda_i (H is odd, the rest even)
_MU_PARITY = np.array([1.0, 1.0, -1.0, 1.0])

_log = logging.getLogger(__name__)


class RotorTable(NamedTuple):
    """The tabulated non-dimensional BEMT of one :class:`RotorParams` (module docstring).

    Every field is a 1-D C-contiguous float64 array (read-only when it comes from
    :func:`rotor_table`), so that a compiled kernel receives them as they are:
    ``table_lookup(*table[:5], lambda_c, mu, clamp, c_t, c_q, c_h, lambda_i)``.
    """

    s_nodes: np.ndarray  # (n_s,) mapped axial coordinate, non-decreasing; the breaks s_b, 0 appear twice
    mu_nodes: np.ndarray  # (n_mu,) in-plane advance ratio, increasing from 0 to table_mu_max
    boundary: np.ndarray  # (2 n_mu,) lambda_b(mu) and d lambda_b / d mu at the mu nodes, interleaved
    coeffs: np.ndarray  # (n_s n_mu 16,) [i][j][C_T, C_Q, C_H, lambda_i][f, df/ds, df/dmu, d2f/ds dmu]
    limits: np.ndarray  # (4,) lambda_min, lambda_max, mu_max, s_b
    h_static: np.ndarray  # (2 n_mu,) C_H at the static inflow (inflow_on=False) and dC_H/dmu, interleaved


# ------------------------------------------------------------------------- compiled kernels
@core
def _cell(nodes, x):  # pragma: no cover - compiled
    """Index ``i`` with ``nodes[i] <= x < nodes[i + 1]`` (the last cell for ``x = nodes[-1]``).

    ``nodes[0] <= x <= nodes[-1]``; at a doubled node (a break) this is the cell above it.
    """
    hi = nodes.shape[0] - 1
    if x >= nodes[hi]:
        return hi - 1
    lo = 0
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if nodes[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo


@core
def _hermite_1d(nodes, data, x):  # pragma: no cover - compiled
    """Cubic Hermite interpolation of interleaved (value, derivative) ``data`` at ``x`` in range."""
    j = _cell(nodes, x)
    h = nodes[j + 1] - nodes[j]
    u = (x - nodes[j]) / h
    u2 = u * u
    u3 = u2 * u
    return (
        data[2 * j] * (2.0 * u3 - 3.0 * u2 + 1.0)
        + data[2 * j + 1] * (u3 - 2.0 * u2 + u) * h
        + data[2 * j + 2] * (3.0 * u2 - 2.0 * u3)
        + data[2 * j + 3] * (u3 - u2) * h
    )


@core
def _lookup_one(s_nodes, mu_nodes, boundary, coeffs, limits, lambda_c, mu, clamp):  # pragma: no cover
    """``(C_T, C_Q, C_H, lambda_i, inside)`` at one ``(lambda_c, mu)`` (bicubic Hermite).

    Outside the grid: NaNs and ``inside = False``, or with ``clamp`` the values at the nearest
    point of the grid's range (and still ``inside = False``).
    """
    lam_min = limits[0]
    lam_max = limits[1]
    mu_max = limits[2]
    s_b = limits[3]
    inside = lambda_c >= lam_min and lambda_c <= lam_max and mu >= 0.0 and mu <= mu_max
    if not inside:
        if not clamp:
            return np.nan, np.nan, np.nan, np.nan, False
        lambda_c = min(max(lambda_c, lam_min), lam_max)
        mu = min(max(mu, 0.0), mu_max)
    n_mu = mu_nodes.shape[0]
    j = _cell(mu_nodes, mu)
    hy = mu_nodes[j + 1] - mu_nodes[j]
    u = (mu - mu_nodes[j]) / hy
    u2 = u * u
    u3 = u2 * u
    a0 = 2.0 * u3 - 3.0 * u2 + 1.0
    a1 = (u3 - 2.0 * u2 + u) * hy
    a2 = 3.0 * u2 - 2.0 * u3
    a3 = (u3 - u2) * hy
    bj = 2 * j
    lam_b = boundary[bj] * a0 + boundary[bj + 1] * a1 + boundary[bj + 2] * a2 + boundary[bj + 3] * a3
    # mapped axial coordinate: the vortex-ring / windmill boundary is the grid line s = s_b
    if lambda_c >= 0.0:
        s = lambda_c
    elif lambda_c >= lam_b:
        s = s_b * (lambda_c / lam_b)
    else:
        s = s_b - (s_b - lam_min) * math.sqrt((lam_b - lambda_c) / (lam_b - lam_min))
    s = min(max(s, s_nodes[0]), s_nodes[s_nodes.shape[0] - 1])
    i = _cell(s_nodes, s)
    hx = s_nodes[i + 1] - s_nodes[i]
    t = (s - s_nodes[i]) / hx
    t2 = t * t
    t3 = t2 * t
    b0 = 2.0 * t3 - 3.0 * t2 + 1.0
    b1 = (t3 - 2.0 * t2 + t) * hx
    b2 = 3.0 * t2 - 2.0 * t3
    b3 = (t3 - t2) * hx
    r0 = 0.0
    r1 = 0.0
    r2 = 0.0
    r3 = 0.0
    for corner in range(4):
        di = corner >> 1
        dj = corner & 1
        wt0 = b2 if di else b0
        wt1 = b3 if di else b1
        wu0 = a2 if dj else a0
        wu1 = a3 if dj else a1
        w00 = wt0 * wu0
        w10 = wt1 * wu0
        w01 = wt0 * wu1
        w11 = wt1 * wu1
        k = ((i + di) * n_mu + (j + dj)) * 16
        r0 += coeffs[k] * w00 + coeffs[k + 1] * w10 + coeffs[k + 2] * w01 + coeffs[k + 3] * w11
        r1 += coeffs[k + 4] * w00 + coeffs[k + 5] * w10 + coeffs[k + 6] * w01 + coeffs[k + 7] * w11
        r2 += coeffs[k + 8] * w00 + coeffs[k + 9] * w10 + coeffs[k + 10] * w01 + coeffs[k + 11] * w11
        r3 += coeffs[k + 12] * w00 + coeffs[k + 13] * w10 + coeffs[k + 14] * w01 + coeffs[k + 15] * w11
    return r0, r1, r2, r3, inside


@core
def table_lookup(
    s_nodes, mu_nodes, boundary, coeffs, limits, lambda_c, mu, clamp, c_t, c_q, c_h, lambda_i
):  # pragma: no cover - compiled
    """Non-dimensional BEMT ``C_T, C_Q, C_H, lambda_i`` at ``(lambda_c[k], mu[k])`` from a table.

    The first five arguments are the fields of a :class:`RotorTable`; ``lambda_c``, ``mu`` and
    the four outputs are 1-D float64 arrays of one length. ``C_H`` is the raw blade-element
    H-force coefficient (the dimensional ``h_force`` is clipped at 0). Samples outside the grid
    get NaNs, or with ``clamp=True`` the values at the nearest point of the grid. Returns the
    number of samples outside the grid. A numba function: callable from Python and from other
    compiled code.
    """
    n_outside = 0
    for k in range(lambda_c.shape[0]):
        r = _lookup_one(s_nodes, mu_nodes, boundary, coeffs, limits, lambda_c[k], mu[k], clamp)
        c_t[k] = r[0]
        c_q[k] = r[1]
        c_h[k] = r[2]
        lambda_i[k] = r[3]
        if not r[4]:
            n_outside += 1
    return n_outside


@core
def table_rotor_forces(
    s_nodes,
    mu_nodes,
    boundary,
    coeffs,
    limits,
    h_static,
    radius,
    thrust_static,
    torque_static,
    omega,
    v_axial,
    v_inplane,
    rho,
    ground_ratio,
    inflow_on,
    drag_on,
    clamp,
    out,
):  # pragma: no cover - compiled
    """Dimensional rotor loads from a table, the compiled core of ``rotor_forces(solver="table")``.

    ``s_nodes .. h_static`` are the fields of a :class:`RotorTable`; ``radius`` in m;
    ``thrust_static = C_T0 D^4 / (2 pi)^2`` and ``torque_static = C_Q0 D^5 / (2 pi)^2`` give the
    static law ``T = thrust_static rho omega^2`` (``inflow_on=False``). The five inputs are 1-D
    float64 arrays, each of length 1 (broadcast) or ``n``; ``out`` is ``(6, n)``: thrust (N),
    torque (N m), h_force (N), induced_velocity (m/s), inflow_ratio, advance_ratio, with the
    conventions of :func:`rotor_forces`. Samples outside the grid get NaN in every row (or, with
    ``clamp``, the table's values at the nearest grid point); returns their number. Inputs are
    not validated here.
    """
    n = out.shape[1]
    area = math.pi * radius * radius
    s_om = 1 if omega.shape[0] > 1 else 0
    s_va = 1 if v_axial.shape[0] > 1 else 0
    s_vp = 1 if v_inplane.shape[0] > 1 else 0
    s_rh = 1 if rho.shape[0] > 1 else 0
    s_kg = 1 if ground_ratio.shape[0] > 1 else 0
    mu_max = limits[2]
    n_outside = 0
    for k in range(n):
        om = omega[k * s_om]
        vax = v_axial[k * s_va]
        vip = v_inplane[k * s_vp]
        rh = rho[k * s_rh]
        kg = ground_ratio[k * s_kg]
        if om <= OMEGA_STOPPED:
            for row in range(6):
                out[row, k] = 0.0
            continue
        tip = om * radius
        mu = vip / tip
        q = rh * area * tip * tip
        if inflow_on:
            c_t, c_q, c_h, lam_i, inside = _lookup_one(
                s_nodes, mu_nodes, boundary, coeffs, limits, vax / tip, mu, clamp
            )
            if not inside:
                n_outside += 1
                if not clamp:
                    for row in range(6):
                        out[row, k] = np.nan
                    continue
            thrust = c_t * q
            torque = c_q * q * radius
            h = c_h * q
            v_i = lam_i * tip
        else:
            thrust = thrust_static * rh * om * om
            torque = torque_static * rh * om * om
            v_i = math.sqrt(abs(thrust) / (2.0 * rh * area))
            h = 0.0
            if drag_on and mu > 0.0:
                if mu > mu_max:
                    n_outside += 1
                    if not clamp:
                        for row in range(6):
                            out[row, k] = np.nan
                        continue
                    mu = mu_max
                h = _hermite_1d(mu_nodes, h_static, mu) * q
        thrust *= kg
        v_i /= kg
        out[0, k] = thrust
        out[1, k] = torque
        out[2, k] = h if (drag_on and h > 0.0) else 0.0
        out[3, k] = v_i
        out[4, k] = (vax + v_i) / tip
        out[5, k] = vip / tip
    return n_outside


@core
def _inputs_valid(omega, v_axial, v_inplane, rho, ground_ratio):  # pragma: no cover - compiled
    """True when every input is finite and in its range (else the Python checks say which is not)."""
    for x in omega:
        if not (math.isfinite(x) and x >= 0.0):
            return False
    for x in v_axial:
        if not math.isfinite(x):
            return False
    for x in v_inplane:
        if not (math.isfinite(x) and x >= 0.0):
            return False
    for x in rho:
        if not (math.isfinite(x) and x > 0.0):
            return False
    for x in ground_ratio:
        if not (math.isfinite(x) and x > 0.0):
            return False
    return True


# ------------------------------------------------------------------------- table construction
def _exact_params(params: RotorParams) -> RotorParams:
    return params if params.solver == "exact" else dataclasses.replace(params, solver="exact")


_FIELD_DEFAULTS = {f.name: f.default for f in dataclasses.fields(RotorParams)}


def _table_key(params: RotorParams) -> RotorParams:
    """The parameters with the fields that do not change the table set to their defaults."""
    return dataclasses.replace(
        params,
        solver="table",
        tolerance=_FIELD_DEFAULTS["tolerance"],
        max_iterations=_FIELD_DEFAULTS["max_iterations"],
    )


def _segments(bounds: list[float], spacing: list[float], n_cells: int) -> list[np.ndarray]:
    """Uniform nodes in each segment ``[bounds[k], bounds[k+1]]``; ``n_cells`` cells in all, shared
    out in proportion to length / relative spacing (at least two per segment)."""
    lengths = np.diff(np.asarray(bounds, dtype=np.float64))
    raw = lengths / np.asarray(spacing, dtype=np.float64)
    raw = raw / raw.sum() * n_cells
    cells = np.maximum(np.floor(raw).astype(int), 2)
    while cells.sum() < n_cells:
        cells[int(np.argmax(raw - cells))] += 1
    while cells.sum() > n_cells:
        cells[int(np.argmax(np.where(cells > 2, cells - raw, -np.inf)))] -= 1
    return [np.linspace(bounds[k], bounds[k + 1], int(c) + 1) for k, c in enumerate(cells)]


def _mu_nodes(p: RotorParams) -> np.ndarray:
    n_cells = int(p.table_mu_nodes) - 1
    if p.table_mu_max > 1.5 * _MU_KNEE and n_cells >= 4:
        lo, hi = _segments([0.0, _MU_KNEE, p.table_mu_max], list(_MU_SPACING), n_cells)
        return np.concatenate([lo, hi[1:]])
    return np.linspace(0.0, p.table_mu_max, n_cells + 1)


def _lambda_branches(p: RotorParams, s_b: float) -> list[np.ndarray]:
    """Nodes of the three smooth pieces of the mapped axis: windmill, vortex-ring band, climb."""
    lam_max = p.table_lambda_max
    n_cells = int(p.table_lambda_nodes) - 1
    if lam_max > 1.5 * _LAMBDA_FAST_CLIMB:
        bounds = [p.table_lambda_min, s_b, 0.0, _LAMBDA_FAST_CLIMB, lam_max]
        segs = _segments(bounds, list(_LAMBDA_SPACING), n_cells)
        return [segs[0], segs[1], np.concatenate([segs[2], segs[3][1:]])]
    return _segments([p.table_lambda_min, s_b, 0.0, lam_max], list(_LAMBDA_SPACING[:3]), n_cells)


def _lambda_from_s(s: np.ndarray, lam_b: np.ndarray, s_b: float, lam_min: float) -> np.ndarray:
    """Inverse of the axial map of :func:`_lookup_one` (numpy, for the build)."""
    z = np.clip((s_b - s) / (s_b - lam_min), 0.0, None)
    windmill = lam_b - (lam_b - lam_min) * z * z
    return np.where(s >= 0.0, s, np.where(s >= s_b, lam_b * (s / s_b), windmill))


def _vrs_boundary(pe: RotorParams, mu: np.ndarray) -> np.ndarray | None:
    """``lambda_b(mu)``: the vortex-ring / windmill-brake boundary ``v_axial = -2 v_i`` (bisection).

    There both momentum branches give ``T_MT = 2 rho A a sqrt(V_ip^2 + a^2)`` with ``v_i = a``, so
    ``a`` solves ``C_T,BE(lambda_c = -2a, lambda_i = a, mu) = 2 a sqrt(mu^2 + a^2)`` without the
    inner inflow solve. None if that equation has no positive root at some ``mu``.
    """
    omega = 1.0 / pe.radius
    area = pe.disc_area

    def excess(a: np.ndarray) -> np.ndarray:
        t = blade_element_loads(omega, -2.0 * a, a, mu, 1.0, pe)[0] / area
        return t - 2.0 * a * np.sqrt(mu * mu + a * a)

    lo = np.zeros_like(mu)
    if not np.all(excess(lo) > 0.0):
        return None
    hi = np.full_like(mu, 0.25)
    for _ in range(8):
        above = excess(hi) >= 0.0
        if not np.any(above):
            break
        lo = np.where(above, hi, lo)
        hi = np.where(above, 2.0 * hi, hi)
    else:
        return None
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        above = excess(mid) >= 0.0
        lo = np.where(above, mid, lo)
        hi = np.where(above, hi, mid)
    return -(lo + hi)  # lambda_b = -2 a


def _solve_nodes(pe: RotorParams, lam_c: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """``(C_T, C_Q, C_H, lambda_i)`` of the exact solver at ``Omega R = 1``, ``rho = 1``."""
    radius, area = pe.radius, pe.disc_area
    g = _grid(pe, pe.n_azimuth)
    out = np.empty((lam_c.size, 4))
    for k in range(0, lam_c.size, _TABLE_CHUNK):
        lc = lam_c[k : k + _TABLE_CHUNK].reshape(-1, 1, 1)
        m = mu[k : k + _TABLE_CHUNK].reshape(-1, 1, 1)
        om = np.full_like(lc, 1.0 / radius)
        rh = np.ones_like(lc)
        v = _solve_inflow(g, pe, om, lc, m, rh)
        t, q, h = _loads_be(g, pe, om, lc + v, m, rh, v)
        balance = t - momentum_thrust(v, lc, m, rh, area).ravel()
        if not np.all(np.abs(balance) <= 1e-7 * area * np.maximum(np.abs(t) / area, 1e-3)):
            worst = int(np.argmax(np.abs(balance)))
            raise RuntimeError(
                "rotor table: the exact solver did not converge at lambda_c = "
                f"{float(lc.ravel()[worst]):.4g}, mu = {float(m.ravel()[worst]):.4g}; use "
                "solver='exact' or a smaller table range"
            )
        out[k : k + lc.shape[0]] = np.stack([t / area, q / (area * radius), h / area, v.ravel()], -1)
    return out


def _slopes(x: np.ndarray, f: np.ndarray, axis: int, flat_end: bool = False) -> np.ndarray:
    """Node derivatives along ``axis`` of the not-a-knot cubic spline through ``f`` on ``x``;
    ``flat_end`` imposes ``df/dx = 0`` at the last node instead."""
    end = (1, np.zeros(np.delete(f.shape, axis))) if flat_end else "not-a-knot"
    return CubicSpline(x, f, axis=axis, bc_type=("not-a-knot", end))(x, 1)


def _slopes_mu(mu: np.ndarray, f: np.ndarray, parity: np.ndarray | float) -> np.ndarray:
    """d/dmu (axis 1, or 0 for 1-D ``f``, quantities on the last axis) of the cubic spline with the
    symmetry of each quantity at ``mu = 0``: ``f' = 0`` for even ones, ``f'' = 0`` for odd ones."""
    if f.ndim == 1:
        start = (1, 0.0) if float(parity) > 0 else (2, 0.0)
        return CubicSpline(mu, f, bc_type=(start, "not-a-knot"))(mu, 1)
    out = np.empty_like(f)
    zeros = np.zeros(f.shape[0])
    for q, par in enumerate(np.asarray(parity, dtype=np.float64).ravel()):
        start = (1, zeros) if par > 0 else (2, zeros)
        out[..., q] = CubicSpline(mu, f[..., q], axis=1, bc_type=(start, "not-a-knot"))(mu, 1)
    return out


def _build_table(key: RotorParams) -> RotorTable:
    """Tabulate the exact solver for the parameters ``key`` (module docstring)."""
    pe = dataclasses.replace(
        key, solver="exact", tolerance=_TABLE_TOLERANCE, max_iterations=_TABLE_MAX_ITERATIONS
    )
    lam_min = key.table_lambda_min
    mu = _mu_nodes(key)
    lam_b = _vrs_boundary(pe, mu)
    span = -lam_min
    if lam_b is None or not np.all((lam_b > lam_min + 0.2 * span) & (lam_b < -0.02 * span)):
        lam_b = np.full_like(mu, 0.5 * lam_min)  # no usable boundary: a fixed break half way
    s_b = float(lam_b[0])
    branches = _lambda_branches(key, s_b)
    s_unique = np.concatenate([branches[0], branches[1][1:], branches[2][1:]])
    s_grid, mu_grid = np.meshgrid(s_unique, mu, indexing="ij")
    lam_grid = _lambda_from_s(s_grid, np.broadcast_to(lam_b, s_grid.shape), s_b, lam_min)
    values = _solve_nodes(pe, lam_grid.ravel(), mu_grid.ravel()).reshape(s_unique.size, mu.size, 4)
    values[:, 0, 2] = 0.0  # H is odd in mu: exactly 0 in axial flow
    d_mu = _slopes_mu(mu, values, _MU_PARITY)
    # slopes along s per smooth piece (a spline on each side of a break); doubled break nodes.
    # On the windmill side lambda_c - lambda_b ~ -(s - s_b)^2, so a quantity smooth in lambda_c
    # has zero slope in s at s_b: imposed there (it keeps the interpolant smooth in lambda_c).
    parts_f, parts_s, parts_mu, parts_smu, start = [], [], [], [], 0
    for k, nodes in enumerate(branches):
        sl = slice(start, start + nodes.size)
        parts_f.append(values[sl])
        parts_mu.append(d_mu[sl])
        parts_s.append(_slopes(nodes, values[sl], 0, flat_end=k == 0))
        parts_smu.append(_slopes(nodes, d_mu[sl], 0, flat_end=k == 0))
        start += nodes.size - 1
    coeffs = np.stack([np.concatenate(p) for p in (parts_f, parts_s, parts_mu, parts_smu)], axis=-1)
    # C_H at the static inflow of inflow_on=False (a function of mu alone)
    ct0, _ = static_coefficients(key)
    omega = 1.0 / key.radius
    thrust0 = ct0 * (omega / (2.0 * math.pi)) ** 2 * key.diameter**4
    v0 = np.full((mu.size, 1, 1), math.sqrt(thrust0 / (2.0 * key.disc_area)))
    h0 = _loads_be(_grid(pe, pe.n_azimuth), pe, omega, v0, mu.reshape(-1, 1, 1), 1.0, v0)[2] / key.disc_area
    h0[0] = 0.0
    table = RotorTable(
        s_nodes=np.concatenate(branches),
        mu_nodes=mu,
        boundary=np.stack([lam_b, _slopes_mu(mu, lam_b, 1.0)], -1).ravel(),
        coeffs=np.ascontiguousarray(coeffs).ravel(),
        limits=np.array([lam_min, key.table_lambda_max, key.table_mu_max, s_b]),
        h_static=np.stack([h0, _slopes_mu(mu, h0, -1.0)], -1).ravel(),
    )
    if not _table_consistent(table):
        raise RuntimeError("rotor table: the build produced non-finite or inconsistent arrays")
    return table


def _table_consistent(t: RotorTable) -> bool:
    """Shapes, dtypes and values of a table (used to reject corrupt cache files)."""
    arrays = tuple(t)
    if not all(isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 1 for a in arrays):
        return False
    n_s, n_mu = t.s_nodes.size, t.mu_nodes.size
    if n_s < 6 or n_mu < 3 or t.limits.size != 4:
        return False
    if t.boundary.size != 2 * n_mu or t.h_static.size != 2 * n_mu or t.coeffs.size != 16 * n_s * n_mu:
        return False
    if not all(np.all(np.isfinite(a)) for a in arrays):
        return False
    lam_min, lam_max, mu_max, s_b = (float(v) for v in t.limits)
    return bool(
        np.all(np.diff(t.s_nodes) >= 0.0)
        and np.all(np.diff(t.mu_nodes) > 0.0)
        and t.s_nodes[0] == lam_min
        and t.s_nodes[-1] == lam_max
        and t.mu_nodes[0] == 0.0
        and t.mu_nodes[-1] == mu_max
        and lam_min < s_b < 0.0
        and np.all(t.s_nodes[2:] > t.s_nodes[:-2])  # a node appears at most twice
    )


# ------------------------------------------------------------------------- caches
def table_cache_dir() -> Path | None:
    """Directory of the on-disk table cache: ``$XDG_CACHE_HOME/aio-testbed`` (default
    ``~/.cache/aio-testbed``); None when ``AIO_TESTBED_NO_DISK_CACHE`` is set to anything but 0."""
    if os.environ.get("AIO_TESTBED_NO_DISK_CACHE", "0") not in ("", "0"):
        return None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "aio-testbed"


@functools.lru_cache(maxsize=1)
def _source_digest() -> str:
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()


def _cache_text(key: RotorParams) -> str:
    from .registry import params_to_dict

    return json.dumps(
        {"format": _TABLE_FORMAT, "source": _source_digest(), "params": params_to_dict(key)}, sort_keys=True
    )


def _read_table(path: Path, text: str) -> RotorTable | None:
    """The table stored at ``path`` if it is intact and was made for ``text``, else None."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"][()]) != text:
                return None
            table = RotorTable(*(np.ascontiguousarray(z[name]) for name in RotorTable._fields))
    except Exception:  # noqa: BLE001 - any unreadable file is a cache miss
        return None
    return table if _table_consistent(table) else None


def _write_table(path: Path, table: RotorTable, text: str) -> bool:
    """Write atomically (temporary file in the same folder, then rename); False on failure."""
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, key=np.array(text), **table._asdict())
        os.replace(tmp, path)
        return True
    except OSError as exc:
        _log.warning("rotor table: could not write the cache file %s (%s)", path, exc)
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        return False


_TABLE_INFO: dict[RotorParams, dict] = {}


def _load_or_build_table(key: RotorParams) -> RotorTable:
    """The table of ``key`` from the disk cache, or built (and then written to the cache)."""
    text = _cache_text(key)
    cache_dir = table_cache_dir()
    path = None
    if cache_dir is not None:
        path = cache_dir / f"rotor_table_{hashlib.sha256(text.encode()).hexdigest()[:32]}.npz"
        t0 = time.perf_counter()
        table = _read_table(path, text) if path.exists() else None
        if table is not None:
            _TABLE_INFO[key] = {"source": "disk", "seconds": time.perf_counter() - t0, "path": str(path)}
            return table
    t0 = time.perf_counter()
    table = _build_table(key)
    seconds = time.perf_counter() - t0
    written = path is not None and _write_table(path, table, text)
    _TABLE_INFO[key] = {"source": "built", "seconds": seconds, "path": str(path) if written else None}
    _log.info(
        "rotor table: built %d x %d nodes in %.2f s%s",
        table.s_nodes.size,
        table.mu_nodes.size,
        seconds,
        f", cached in {path}" if written else "",
    )
    return table


@functools.lru_cache(maxsize=16)
def _table_of_key(key: RotorParams) -> RotorTable:
    table = _load_or_build_table(key)
    for a in table:  # shared by every caller: read-only
        a.flags.writeable = False
    return table


@functools.lru_cache(maxsize=64)
def rotor_table(params: RotorParams) -> RotorTable:
    """The precomputed non-dimensional BEMT of ``params`` (built on first use, then cached).

    One table per distinct parameter set (the ``solver``, ``tolerance`` and ``max_iterations``
    fields do not change it; the ``table_*`` fields do), kept in memory and on disk
    (:func:`table_cache_dir`); its arrays are read-only. :func:`rotor_table_info` tells how it
    was obtained.
    """
    return _table_of_key(_table_key(params))


def rotor_table_info(params: RotorParams) -> dict:
    """How the table of ``params`` was obtained: ``source`` ("built" or "disk"), ``seconds`` (build
    or load time) and ``path`` of the cache file (None without one). Builds the table if needed."""
    rotor_table(params)
    return dict(_TABLE_INFO[_table_key(params)])


@functools.lru_cache(maxsize=64)
def _table_context(params: RotorParams) -> tuple:
    """Arguments of :func:`table_rotor_forces` that depend on the parameters only."""
    table = rotor_table(params)
    ct0, cq0 = static_coefficients(params)
    k = 1.0 / (2.0 * math.pi) ** 2
    return (*table, float(params.radius), ct0 * params.diameter**4 * k, cq0 * params.diameter**5 * k)


def _rotor_forces_table(
    omega, v_axial, v_inplane, rho, params, ground_ratio, inflow_on, drag_on, induced_velocity_guess
) -> RotorForces:
    """``rotor_forces`` with ``solver="table"``: the compiled table, exact solves outside the grid."""
    arrays = [np.asarray(a, dtype=np.float64) for a in (omega, v_axial, v_inplane, rho, ground_ratio)]
    shape = _common_shape(arrays)
    # 1-D inputs of length 1 (broadcast inside the kernel) or n
    flat = []
    for a in arrays:
        if a.size == 1:
            flat.append(a.reshape(1))
        else:
            flat.append(a.reshape(-1) if a.shape == shape else np.broadcast_to(a, shape).ravel())
    if not _inputs_valid(*flat):
        _check_inputs(*arrays)
    guess = None
    if inflow_on and induced_velocity_guess is not None:
        guess = np.asarray(induced_velocity_guess, dtype=np.float64)
        _check("induced_velocity_guess", guess)
    n = math.prod(shape)
    out = np.empty((6, n))
    n_outside = table_rotor_forces(*_table_context(params), *flat, bool(inflow_on), bool(drag_on), False, out)
    if n_outside:
        idx = np.flatnonzero(np.isnan(out[0]))
        sub = [f[idx] if f.size > 1 else f for f in flat]
        if guess is not None:
            guess = np.broadcast_to(guess, shape).reshape(-1)[idx]
        ex = _rotor_forces_exact(*sub, params, inflow_on, drag_on, guess)
        out[:, idx] = np.stack(
            [ex.thrust, ex.torque, ex.h_force, ex.induced_velocity, ex.inflow_ratio, ex.advance_ratio]
        )
    rows = out.reshape((6, *shape))
    return RotorForces(rows[0], rows[1], rows[2], rows[3], rows[4], rows[5])


def _common_shape(arrays: list[np.ndarray]) -> tuple[int, ...]:
    """The broadcast shape, with a fast path for the usual case (scalars and one common shape)."""
    shape = None
    for a in arrays:
        if a.ndim:
            if shape is None:
                shape = a.shape
            elif a.shape != shape:
                return np.broadcast_shapes(*(b.shape for b in arrays))
    return () if shape is None else shape


register_effect(
    "rotor_inflow",
    "dynamics",
    RotorParams,
    "BEMT dependence of rotor thrust and torque on the air velocity through and across the disc "
    "(Glauert momentum with wake skew, empirical vortex-ring branch); off: static C_T0, C_Q0",
)
register_effect(
    "rotor_drag",
    "dynamics",
    RotorParams,
    "in-plane rotor H-force from blade-element profile and induced drag, opposing the in-plane "
    "air velocity of the hub; off: exactly 0",
)
