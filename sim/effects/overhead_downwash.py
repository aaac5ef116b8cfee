r"""A second vehicle's downwash from above (``overhead_downwash``).

A vehicle of mass ``M_o`` hovering at the point ``c`` (NED) with total rotor disc area ``A_o``
pushes the air down: momentum theory (Leishman 2006, Principles of Helicopter Aerodynamics, 2nd
ed., ch. 2) gives the induced velocity at its discs ``v_h = sqrt(M_o g / (2 rho A_o))``; the wake
contracts to ``R_w = R_e / sqrt(2)`` (``R_e = sqrt(A_o / pi)``, the radius of one equivalent disc)
at twice that speed, ``U_j = 2 v_h``. Further down the wake is a round turbulent jet whose centreline
speed decays as ``1 / z`` past its potential core and whose half-width spreads linearly (Pope 2000,
Turbulent Flows, sec. 5.1: ``U_c = B U_j D / z``, ``r_1/2 = S z``, ``B = 5.8``, ``S = 0.094``),
the free-jet form of the far wake. The air velocity at our vehicle's CoM, down, is

    w(r, z, t) = g(t) U_c(z) exp(-ln 2 (r / r_h(z))^2)

(the equations are those of :func:`sim.effects.extension.jet_speed`), ``g(t)`` the span
``[t_start, t_end]`` the other vehicle is overhead, with linear ramps of ``ramp``. It acts on our
vehicle through the air velocity the rotors and the airframe see: the parasitic drag pushes down,
and the axial inflow ``v_axial`` of each rotor drops (a descent through the air), which lowers its
thrust at the same speed (BEMT, :mod:`sim.effects.rotor`): the controller raises the commands.
Evaluated at the CoM for the whole vehicle (the jet's width ``r_h`` at 1 m, ~0.1 m, is of the order
of the hub distance; not resolved per rotor). A real second vehicle moves, and its wake meanders
and is unsteady: ``turbulence_intensity`` (default 0, the steady mean wake) adds the wake's
velocity fluctuations at each rotor (:mod:`sim.effects.extension`, ``air_jet_turbulence``: random
Fourier modes of autocorrelation ``exp(-|tau| / T)``), with ``T = r_h / U_c`` and the rotors'
correlation ``rho = exp(-d / r_h)`` (``d`` the mean distance between adjacent hubs) at the depth
``turbulence_depth`` below the source (where our vehicle flies: 2 m in the default geometry).
0.25 is a round jet's measured axial intensity on its axis (Hussein, Capp and George 1994: 0.27).
The thrust differences between the rotors roll and pitch the vehicle: in a simulated hover 2 m
under a 0.5 kg vehicle they raise the gyro's 5-20 Hz band (``tests/test_gap_effects.py``). The
NeuroMHE downwash flights are this case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .extension import JET_B, JET_S, KernelTerms, register_kernel_effect
from .registry import param

__all__ = ["OverheadDownwashParams", "jet_exit", "overhead_downwash_terms", "turbulence_scales"]


@dataclass(frozen=True)
class OverheadDownwashParams:
    """The vehicle overhead and when it is there.

    Defaults: a vehicle like the paper's (0.5 kg, four 5-inch discs of radius 0.0635 m) hovering
    2 m above the arena point at 1 m height (NED (0, 0, -3)), overhead from 10 s to 20 s of the
    flight with 1 s ramps (assumptions). Ranges for a selftest: mass 0.3 .. 2 kg, height above our
    vehicle 0.5 .. 3 m.
    """

    position_ned: tuple[float, float, float] = param((0.0, 0.0, -3.0), unit="m")
    mass: float = param(0.5, unit="kg")
    disc_area: float = param(4.0 * math.pi * 0.0635**2, unit="m^2")
    t_start: float = param(10.0, unit="s")
    t_end: float = param(20.0, unit="s")
    ramp: float = param(1.0, unit="s")
    rho: float = param(1.225, unit="kg/m^3")
    gravity: float = param(9.80665, unit="m/s^2")
    turbulence_intensity: float = param(0.0, unit="1")
    turbulence_depth: float = param(2.0, unit="m")
    turbulence_seed: int = param(0, unit="1")

    def __post_init__(self) -> None:
        if not (self.mass > 0.0 and self.disc_area > 0.0 and self.rho > 0.0 and self.ramp > 0.0):
            raise ValueError(
                f"OverheadDownwashParams: mass, disc_area, rho and ramp must be > 0, got {self!r}"
            )
        if not (self.turbulence_intensity >= 0.0 and self.turbulence_depth > 0.0):
            raise ValueError(
                "OverheadDownwashParams: turbulence_intensity must be >= 0 and turbulence_depth > 0, "
                f"got {self.turbulence_intensity}, {self.turbulence_depth}"
            )


def jet_exit(p: OverheadDownwashParams) -> tuple[float, float]:
    """``(U_j, R_w)``: the fully developed wake's speed ``2 v_h`` and radius ``R_e / sqrt(2)``."""
    v_h = math.sqrt(p.mass * p.gravity / (2.0 * p.rho * p.disc_area))
    return 2.0 * v_h, math.sqrt(p.disc_area / math.pi) / math.sqrt(2.0)


def turbulence_scales(p: OverheadDownwashParams, vehicle) -> tuple[float, float]:
    """``(T, rho)`` of the wake's turbulence at ``turbulence_depth`` (module docstring): the
    half-width over the centreline speed, and ``exp(-d / r_h)`` for the vehicle's hub spacing."""
    import numpy as np

    u_j, r_w = jet_exit(p)
    z = p.turbulence_depth
    core_len = JET_B * 2.0 * r_w
    u_c = u_j if z <= core_len else u_j * core_len / z
    r_h = max(r_w, JET_S * z)
    pos = np.asarray(vehicle.rotor_positions_frd, float)
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    adjacent = float(np.mean(np.sort(d, axis=1)[:, 1]))  # each hub's nearest neighbour
    return r_h / u_c, math.exp(-adjacent / r_h)


def overhead_downwash_terms(p: OverheadDownwashParams, vehicle) -> KernelTerms:
    """The kernel terms: the air jet of the vehicle overhead, and its turbulence when asked."""
    u_j, r_w = jet_exit(p)
    turb = None
    if p.turbulence_intensity > 0.0:
        time_scale, rho = turbulence_scales(p, vehicle)
        turb = (p.turbulence_intensity, time_scale, rho, p.turbulence_seed)
    return KernelTerms(
        air_jet=(*p.position_ned, u_j, r_w, p.t_start, p.t_end, p.ramp), air_jet_turbulence=turb
    )


register_kernel_effect(
    "overhead_downwash",
    OverheadDownwashParams,
    overhead_downwash_terms,
    "a second vehicle's downwash from above (momentum theory, round-jet far wake, time span)",
)
