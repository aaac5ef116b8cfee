r"""The extension point of the step kernel: dynamics effects that add generic terms.

A new dynamics effect that changes the rotors' loads, adds a force or a moment to the body, or adds
mass is one module and its registration: it calls :func:`register_kernel_effect` with its name, its
parameter dataclass and a function ``terms(params, vehicle) -> KernelTerms``; nothing else of the
simulator names it. The compiled step kernel (:func:`sim.kernel.step_parts`) reads the combined
terms of every enabled extension effect from one block of its packed parameters (the part
``"extra"``, :data:`N_EXTRA` floats) and applies them through :func:`scale_rotor_loads` and
:func:`extra_wrench`, both behind one branch on :data:`X_ON`: with no extension effect enabled the
block is zeros, the branch is not taken and a step performs exactly the floating-point operations
it performed before the extension point existed (flights stay bit-identical).

The generic terms (:class:`KernelTerms`; body FRD at the boundary, like the rest of the project)
--------------------------------------------------------------------------------------------------
Per rotor ``k`` (the vehicle's rotor order, PX4 quad-x):

* ``thrust_scale[k]``, ``torque_scale[k]``: factors on the rotor thrust ``T_k`` and aerodynamic
  torque ``Q_k`` from the rotor model (the ESC's load ``k_q = Q / Omega^2`` sees the scaled torque,
  so a propeller that loses torque also spins up faster at the same command);
* ``imbalance[k]`` (kg m): a static imbalance ``m_u e`` of rotor ``k`` gives the rotating radial
  force ``F_k = m_u e Omega_k^2 (cos psi_k, sin psi_k, 0)`` in the rotor plane at the hub ``r_k``
  (moment ``r_k x F_k``), ``psi_k`` the blade angle, integrated by the kernel
  ``psi_k <- psi_k + s_k Omega_k dt`` (``s_k`` the spin sign, starting from ``imbalance_phase[k]``);
  the phases travel in the per-vehicle state (``vstate[:, 7:11]``, :data:`sim.kernel.VS_PHASE`).

For the air around the body:

* ``air_jet``: a downward round jet (a second vehicle's wake from above, one per flight): source
  ``c`` (NED), exit velocity ``U_j`` and radius ``R_w``, time span ``[t_0, t_1]`` with linear ramps
  of ``tau``; the air velocity ``-w e_z`` (world, down) is added to the wind the rotors and the drag
  see, so it acts through the drag and the rotor inflow (the truth's ``air_velocity`` holds it,
  its ``wind`` stays the ambient wind, so a replay of the truth with the effect on adds it once). Below the
  source by ``z > 0`` and ``r`` off its axis (a potential core, then the self-similar round jet,
  Pope 2000 sec. 5.1)::

      U_c = U_j                  z <= B D,  D = 2 R_w
      U_c = U_j B D / z          z >  B D
      w   = g(t) U_c exp(-ln 2 (r / r_h)^2),   r_h = max(R_w, S z)

  ``B = 5.8``, ``S = 0.094`` (Pope's Table 5.1), ``g`` the time window; zero above the source.
  The time is the per-vehicle state ``vstate[:, 11]`` (:data:`sim.kernel.VS_TIME`).
* ``air_jet_turbulence``: the jet's velocity fluctuations at each rotor, ``(I, T, rho, seed)``:
  a round jet's axial turbulence intensity on its axis is ``u' / U_c ~ 0.25`` in the self-similar
  region (Hussein, Capp and George 1994, J. Fluid Mech. 258: 0.27 at the centreline), so the
  axial inflow of rotor ``k`` gets ``u'_k = I w xi_k(t)`` on top of the mean
  ``w`` at the CoM (the fluctuations follow the local mean speed and the window). ``xi_k`` are
  unit-variance processes with autocorrelation ``exp(-|tau| / T)`` (``T`` the eddies' turnover
  time, the jet's half-width over its speed at our vehicle) and correlation ``rho`` between rotors
  (eddies of the jet's width against the hub spacing): ``xi_k = sqrt(rho) a_0 + sqrt(1 - rho)
  a_{k+1}``, each ``a_p(t) = sqrt(2 / N) sum_n cos(omega_n t + phi_pn)``, a sum of random Fourier
  modes (Kraichnan 1970, Phys. Fluids 13: frequencies drawn from the spectrum, here the
  half-Cauchy of scale ``1 / T``, whose characteristic function is the exponential; phases
  uniform), ``N =`` :data:`N_MODES`, drawn once per flight from ``seed``. The thrust differences
  they make between rotors give the vehicle the rolling and pitching a real wake gives it. The
  lateral fluctuations (world x and y, the same spectrum, intensity :data:`LATERAL_RATIO` ``I``,
  one value for the whole vehicle: ``a_5``, ``a_6``) move the air the airframe and the rotors
  see in the plane (drag, H-force, the rotors' edgewise flow).
* ``payload``: a point mass ``m_p`` on a cable of rest length ``L`` from the body point ``r_a``
  (one per flight), the cable an elastic tie of stiffness ``k`` and damping ``c`` that only pulls.
  With ``a = x + R r_a`` the attachment (world), ``d = p - a``, ``l = |d|``, ``e = d / l``::

      s   = max(0, k (l - L) + c (v_p - v_a) . e)    if l > L,   else 0   (slack)
      m_p dv_p/dt = -s e - m_p g e_z                  (the payload, world z up)
      F_body = s e at a,    M_body = r_a x R^T F_body

  integrated by the kernel with semi-implicit Euler (``v_p += a_p dt``, ``p += v_p dt``); a payload
  at or below the floor (z = 0) rests there (its velocity zeroed), so a flight starts with it on the
  floor when the cable is longer than the gear. The state ``(p, v_p)`` (world, relative to the
  vehicle's origin) is ``vstate[:, 12:18]`` (:data:`VS_PAY`); at time 0 it starts hanging at rest,
  stretched by ``m_p g / k`` (clamped to the floor). The pendulum is then ``sqrt(g / L)`` in swing
  (small angles) and ``sqrt(k / m_p)`` in stretch, which the physics step must resolve
  (``sqrt(k / m_p) dt < ~0.5``).

For the body (sums over the enabled effects):

* ``force_frd`` (N) and ``moment_frd`` (N m): constant force and moment on the body, about the CoM
  (a force ``F`` applied at a point ``p`` from the CoM is ``force_frd = F``,
  ``moment_frd = p x F``; :func:`force_at`);
* ``force_ned`` (N): a constant force in the inertial frame;
* ``arm_offset_frd`` (m): added to the moment arm of every rotor force and of the parasitic drag:
  ``M += a x (sum_k F_rotor,k + F_drag)``. A centre of mass at ``d`` from the geometric centre
  (the point the rotor positions are given about) is ``a = -d``;
* ``added_mass`` (kg) and ``added_inertia`` (kg m^2, principal, about the CoM): added to the
  rigid body of the MuJoCo model (:func:`rigid_body`), not to the controller's vehicle model, so the
  flight controller flies with its nominal mass, as it would on a real vehicle carrying a payload.

Terms combine across effects: the scales and the ``thrust_scale`` multiply, everything else adds.

Parameters of an extension effect live in the vehicle (``VehicleParams.extra_effects``, a table
named after the effect in a vehicle TOML file or in ``--config [vehicle]`` overrides, e.g.
``{"rotor_thrust_loss": {"thrust_loss": [0, 0, 0.1, 0]}}``); an effect whose table is absent uses
its dataclass defaults. The switch is the registry's: ``aio generate --effects +rotor_thrust_loss``.

Layout of the packed block (body FLU, what the kernel reads; :func:`pack`)
--------------------------------------------------------------------------
``X_ON`` (1.0 when any extension effect is on), ``X_THRUST`` (4), ``X_TORQUE`` (4), ``X_FORCE``
(3), ``X_MOMENT`` (3), ``X_FORCE_W`` (3, world z up), ``X_ARM`` (3), ``X_IMB`` (4, kg m),
``X_IMB_ON``, ``X_PHASE0`` (4, rad: the blade angle is ``X_PHASE0 + vstate[:, 7:11]``, the state
starting from zero), ``X_JET`` (1.0 with an air jet), ``X_JET_C`` (3, its source, world z up),
``X_JET_UJ``, ``X_JET_RW``, ``X_JET_T0``, ``X_JET_T1``, ``X_JET_RAMP``, ``X_PAY`` (1.0 with a
tethered mass), ``X_PAY_M``, ``X_PAY_L``, ``X_PAY_K``, ``X_PAY_C``, ``X_PAY_R`` (3, FLU), ``X_PAY_G``,
``X_JET_TI`` (the turbulence intensity, 0 without), ``X_JET_RHO``, ``X_JET_OMEGA`` (``N_MODES``
rad/s), ``X_JET_PHI`` (``N_PROCESSES`` x ``N_MODES`` rad).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..jit import core
from . import registry

__all__ = [
    "EXTRA_EFFECTS",
    "KernelTerms",
    "N_EXTRA",
    "enabled",
    "extra_wrench",
    "force_at",
    "pack",
    "register_kernel_effect",
    "rigid_body",
    "scale_rotor_loads",
    "terms_of",
]

# ------------------------------------------------------------------ layout of the packed block
X_ON = 0
X_THRUST = 1
X_TORQUE = 5
X_FORCE = 9
X_MOMENT = 12
X_FORCE_W = 15
X_ARM = 18
X_IMB = 21
X_IMB_ON = 25
X_PHASE0 = 26
X_JET = 30
X_JET_C = 31
X_JET_UJ = 34
X_JET_RW = 35
X_JET_T0 = 36
X_JET_T1 = 37
X_JET_RAMP = 38
X_PAY = 39
X_PAY_M = 40
X_PAY_L = 41
X_PAY_K = 42
X_PAY_C = 43
X_PAY_R = 44
X_PAY_G = 47
#: the air jet's turbulence (module docstring "air_jet_turbulence"): intensity, the rotors'
#: correlation, then N_MODES angular frequencies (rad/s) and N_PROCESSES x N_MODES phases (rad)
X_JET_TI = 48
X_JET_RHO = 49
N_MODES = 24
N_PROCESSES = 7  # the common axial part, one per rotor, two lateral (world x, y)
X_JET_OMEGA = 50
X_JET_PHI = X_JET_OMEGA + N_MODES
N_EXTRA = X_JET_PHI + N_PROCESSES * N_MODES
#: lateral over axial turbulence intensity on a round jet's axis (Hussein, Capp and George 1994:
#: about 0.21 radial and azimuthal against 0.27 axial)
LATERAL_RATIO = 0.8
#: columns of the per-vehicle state the extension point uses (sim.kernel.N_VSTATE is their end)
VS_PHASE = 7
VS_TIME = 11
VS_PAY = 12

#: round turbulent jet constants (Pope 2000, Turbulent Flows, sec. 5.1 and Table 5.1): centreline
#: decay ``U_c = B U_j D / z`` and half-width spreading ``r_1/2 = S z``
JET_B = 5.8
JET_S = 0.094
_LN2 = math.log(2.0)

_FRD = np.array([1.0, -1.0, -1.0])  # FRD <-> FLU (and NED <-> world z up needs a swap too)


@dataclass(frozen=True)
class KernelTerms:
    """The generic terms one extension effect contributes (module docstring), body FRD / NED."""

    thrust_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    torque_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    force_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    moment_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    force_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    arm_offset_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    imbalance: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    imbalance_phase: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    added_mass: float = 0.0
    added_inertia: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: ``(c_n, c_e, c_d, U_j, R_w, t_0, t_1, tau)`` of a downward air jet, or None (module docstring)
    air_jet: tuple[float, ...] | None = None
    #: ``(I, T, rho, seed)`` of the jet's turbulence at the rotors, or None (module docstring)
    air_jet_turbulence: tuple[float, ...] | None = None
    #: ``(m_p, L, k, c, r_a (3, FRD))`` of a tethered point mass, or None (module docstring)
    payload: tuple[float, ...] | None = None


def force_at(force_frd, point_frd) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """``(force_frd, moment_frd)`` of a force applied at ``point_frd`` from the CoM."""
    f = np.asarray(force_frd, dtype=float)
    m = np.cross(np.asarray(point_frd, dtype=float), f)
    return tuple(float(x) for x in f), tuple(float(x) for x in m)


@dataclass(frozen=True)
class _Entry:
    name: str
    params_cls: type
    terms: Callable[[Any, Any], KernelTerms]


#: effect name -> its registration (:func:`register_kernel_effect`)
EXTRA_EFFECTS: dict[str, _Entry] = {}


def register_kernel_effect(
    name: str,
    params_cls: type,
    terms: Callable[[Any, Any], KernelTerms],
    description: str,
) -> None:
    """Register dynamics effect ``name`` (off by default) whose kernel contribution is
    ``terms(params, vehicle)`` (:class:`KernelTerms`) with ``params`` an instance of the frozen
    dataclass ``params_cls`` (units with :func:`sim.effects.registry.param`)."""
    if not (dataclasses.is_dataclass(params_cls) and params_cls.__dataclass_params__.frozen):
        raise TypeError(f"{name}: the parameter class must be a frozen dataclass")
    registry.register_effect(name, "dynamics", params_cls, description, default_on=False)
    old = EXTRA_EFFECTS.get(name)
    entry = _Entry(name, params_cls, terms)
    if old is not None and old.params_cls is not params_cls:
        raise ValueError(f"kernel effect '{name}' registered twice with different classes")
    EXTRA_EFFECTS[name] = entry


def extra_names() -> dict[str, _Entry]:
    """:data:`EXTRA_EFFECTS` with every effect module imported (so each one is registered)."""
    registry.import_effect_modules()
    return EXTRA_EFFECTS


def enabled(config) -> tuple[str, ...]:
    """The extension effects a :class:`sim.vehicle.SimConfig` switches on, sorted."""
    return tuple(sorted(n for n in extra_names() if config.on(n)))


def terms_of(vehicle, names: Iterable[str]) -> list[KernelTerms]:
    """The :class:`KernelTerms` of the effects ``names`` with the vehicle's parameters."""
    return [EXTRA_EFFECTS[n].terms(vehicle.extra_params(n), vehicle) for n in names]


def rigid_body(vehicle, names: Iterable[str] = ()) -> tuple[float, tuple[float, float, float]]:
    """Mass (kg) and principal inertia (kg m^2) of the simulated body: the vehicle's plus the
    ``added_mass`` / ``added_inertia`` of the enabled extension effects ``names`` (exactly the
    vehicle's own values when none adds anything)."""
    mass = vehicle.mass
    inertia = tuple(vehicle.inertia)
    for t in terms_of(vehicle, names):
        if t.added_mass != 0.0:
            mass = mass + float(t.added_mass)
        if any(x != 0.0 for x in t.added_inertia):
            inertia = tuple(a + float(b) for a, b in zip(inertia, t.added_inertia, strict=True))
    return mass, inertia


def pack(vehicle, names: Iterable[str] = ()) -> np.ndarray:
    """The packed block (:data:`N_EXTRA`, body FLU) of the effects ``names``; zeros (``X_ON`` =
    0) when ``names`` is empty."""
    x = np.zeros(N_EXTRA)
    phase = np.zeros(4)
    names = tuple(names)
    if not names:
        return x
    jets = 0
    payloads = 0
    x[X_ON] = 1.0
    x[X_THRUST : X_THRUST + 4] = 1.0
    x[X_TORQUE : X_TORQUE + 4] = 1.0
    for t in terms_of(vehicle, names):
        x[X_THRUST : X_THRUST + 4] *= np.asarray(t.thrust_scale, dtype=float)
        x[X_TORQUE : X_TORQUE + 4] *= np.asarray(t.torque_scale, dtype=float)
        x[X_FORCE : X_FORCE + 3] += np.asarray(t.force_frd, dtype=float) * _FRD
        x[X_MOMENT : X_MOMENT + 3] += np.asarray(t.moment_frd, dtype=float) * _FRD
        fn = np.asarray(t.force_ned, dtype=float)
        x[X_FORCE_W : X_FORCE_W + 3] += (fn[1], fn[0], -fn[2])  # NED -> world (x east, y north, z up)
        x[X_ARM : X_ARM + 3] += np.asarray(t.arm_offset_frd, dtype=float) * _FRD
        x[X_IMB : X_IMB + 4] += np.asarray(t.imbalance, dtype=float)
        phase += np.asarray(t.imbalance_phase, dtype=float)
        if t.air_jet is not None:
            jets += 1
            if jets > 1:
                raise ValueError("extension effects: at most one air jet per flight")
            cn, ce, cd, uj, rw, t0, t1, tau = (float(v) for v in t.air_jet)
            x[X_JET] = 1.0
            x[X_JET_C : X_JET_C + 3] = (ce, cn, -cd)
            x[X_JET_UJ] = uj
            x[X_JET_RW] = rw
            x[X_JET_T0] = t0
            x[X_JET_T1] = t1
            x[X_JET_RAMP] = max(tau, 1e-9)
            if t.air_jet_turbulence is not None and float(t.air_jet_turbulence[0]) > 0.0:
                pack_turbulence(x, *t.air_jet_turbulence)
        if t.payload is not None:
            payloads += 1
            if payloads > 1:
                raise ValueError("extension effects: at most one tethered payload per flight")
            m_p, length, k, c, ax, ay, az = (float(v) for v in t.payload)
            x[X_PAY] = 1.0
            x[X_PAY_M] = m_p
            x[X_PAY_L] = length
            x[X_PAY_K] = k
            x[X_PAY_C] = c
            x[X_PAY_R : X_PAY_R + 3] = (ax, -ay, -az)
            x[X_PAY_G] = vehicle.gravity
    x[X_IMB_ON] = 1.0 if np.any(x[X_IMB : X_IMB + 4] != 0.0) else 0.0
    x[X_PHASE0 : X_PHASE0 + 4] = phase
    return x


#: the turbulence's highest mode frequency, rad/s (200 Hz: the physics step's Nyquist at 800 Hz
#: is 400 Hz; the rotors' lag filters far below)
TURBULENCE_OMEGA_MAX = 2.0 * math.pi * 200.0


def pack_turbulence(x: np.ndarray, intensity: float, time_scale: float, rho: float, seed: float) -> None:
    """Write the air jet's turbulence (module docstring) into the packed block ``x``: modes from
    ``numpy.random.default_rng(seed)``; ``time_scale`` > 0 s, ``rho`` in [0, 1]."""
    if not (time_scale > 0.0 and 0.0 <= rho <= 1.0 and intensity >= 0.0):
        raise ValueError(
            f"air jet turbulence: needs intensity >= 0, time scale > 0 and 0 <= rho <= 1, got "
            f"{intensity}, {time_scale}, {rho}"
        )
    rng = np.random.default_rng(int(seed))
    # half-Cauchy of scale 1/T by inversion, below TURBULENCE_OMEGA_MAX
    u_max = 2.0 / math.pi * math.atan(TURBULENCE_OMEGA_MAX * time_scale)
    u = rng.uniform(0.0, u_max, N_MODES)
    x[X_JET_TI] = intensity
    x[X_JET_RHO] = rho
    x[X_JET_OMEGA : X_JET_OMEGA + N_MODES] = np.tan(0.5 * math.pi * u) / time_scale
    x[X_JET_PHI : X_JET_PHI + N_PROCESSES * N_MODES] = rng.uniform(0.0, 2.0 * math.pi, N_PROCESSES * N_MODES)


@core
def _modes(x, p, t):  # pragma: no cover - compiled
    acc = 0.0
    for n in range(N_MODES):
        acc += math.cos(x[X_JET_OMEGA + n] * t + x[X_JET_PHI + p * N_MODES + n])
    return acc * math.sqrt(2.0 / N_MODES)


@core
def _xi(x, common, k, t):  # pragma: no cover - compiled
    rho = x[X_JET_RHO]
    return math.sqrt(rho) * common + math.sqrt(1.0 - rho) * _modes(x, k + 1, t)


@core
def jet_turbulence(x, k, t):  # pragma: no cover - compiled
    """``xi_k(t)``, the unit-variance fluctuation of rotor ``k`` (module docstring); 0 without."""
    if x[X_JET_TI] == 0.0:
        return 0.0
    return _xi(x, _modes(x, 0, t), k, t)


@core
def jet_gusts(x, jet_w, vstate, i):  # pragma: no cover - compiled
    """The jet's fluctuations at vehicle ``i`` (m/s; module docstring) from the mean speed
    ``jet_w`` at its CoM, the common mode computed once: ``(lateral x, lateral y`` (world,
    ``LATERAL_RATIO I w a_{5,6}(t)``), ``u'_0 .. u'_3)`` (down, ``I w xi_k(t)`` at each rotor);
    zeros without turbulence or outside the jet."""
    if x[X_JET_TI] == 0.0 or jet_w == 0.0:
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    t = vstate[i, VS_TIME] if vstate.shape[1] > VS_TIME else 0.0
    ti = x[X_JET_TI]
    common = _modes(x, 0, t)
    return (
        LATERAL_RATIO * ti * jet_w * _modes(x, 5, t),
        LATERAL_RATIO * ti * jet_w * _modes(x, 6, t),
        ti * jet_w * _xi(x, common, 0, t),
        ti * jet_w * _xi(x, common, 1, t),
        ti * jet_w * _xi(x, common, 2, t),
        ti * jet_w * _xi(x, common, 3, t),
    )


# ------------------------------------------------------------------ the compiled dispatcher
@core
def jet_window(x, t):  # pragma: no cover - compiled
    """The time window ``g(t)`` of the air jet (1 with ``t_1 <= t_0``: always on)."""
    t0 = x[X_JET_T0]
    t1 = x[X_JET_T1]
    if t1 <= t0:
        return 1.0
    tau = x[X_JET_RAMP]
    return min(max((t - t0) / tau, 0.0), 1.0) * min(max((t1 - t) / tau, 0.0), 1.0)


@core
def jet_speed(x, px, py, pz, t):  # pragma: no cover - compiled
    """Downward speed ``w`` (m/s) of the air jet at the world point ``(px, py, pz)`` (z up) at
    time ``t`` (module docstring); 0 without a jet."""
    if x[X_JET] == 0.0:
        return 0.0
    dz = x[X_JET_C + 2] - pz
    if dz <= 0.0:
        return 0.0
    g = jet_window(x, t)
    if g == 0.0:
        return 0.0
    uj = x[X_JET_UJ]
    rw = x[X_JET_RW]
    core_len = JET_B * 2.0 * rw
    uc = uj if dz <= core_len else uj * core_len / dz
    rh = max(rw, JET_S * dz)
    ex = px - x[X_JET_C]
    ey = py - x[X_JET_C + 1]
    return g * uc * math.exp(-_LN2 * (ex * ex + ey * ey) / (rh * rh))


@core
def payload_step(x, rot_wb, i, qpos, qvel, vstate, dt, advance):  # pragma: no cover - compiled
    """The cable's force (world, on the body) of the tethered payload of vehicle ``i``, and with
    ``advance`` the payload's state one step on (module docstring)."""
    m_p = x[X_PAY_M]
    length = x[X_PAY_L]
    k = x[X_PAY_K]
    c = x[X_PAY_C]
    g = x[X_PAY_G]
    rx = x[X_PAY_R]
    ry = x[X_PAY_R + 1]
    rz = x[X_PAY_R + 2]
    wx = qvel[i, 3]
    wy = qvel[i, 4]
    wz = qvel[i, 5]
    # omega x r_a (body), then attachment position and velocity in the world
    ux = wy * rz - wz * ry
    uy = wz * rx - wx * rz
    uz = wx * ry - wy * rx
    a0 = qpos[i, 0] + rot_wb[i, 0, 0] * rx + rot_wb[i, 0, 1] * ry + rot_wb[i, 0, 2] * rz
    a1 = qpos[i, 1] + rot_wb[i, 1, 0] * rx + rot_wb[i, 1, 1] * ry + rot_wb[i, 1, 2] * rz
    a2 = qpos[i, 2] + rot_wb[i, 2, 0] * rx + rot_wb[i, 2, 1] * ry + rot_wb[i, 2, 2] * rz
    va0 = qvel[i, 0] + rot_wb[i, 0, 0] * ux + rot_wb[i, 0, 1] * uy + rot_wb[i, 0, 2] * uz
    va1 = qvel[i, 1] + rot_wb[i, 1, 0] * ux + rot_wb[i, 1, 1] * uy + rot_wb[i, 1, 2] * uz
    va2 = qvel[i, 2] + rot_wb[i, 2, 0] * ux + rot_wb[i, 2, 1] * uy + rot_wb[i, 2, 2] * uz
    j = VS_PAY
    if vstate[i, VS_TIME] == 0.0:  # the first step after a reset: hanging at rest
        p0 = a0
        p1 = a1
        p2 = max(a2 - length - m_p * g / k, 0.0)
        v0 = 0.0
        v1 = 0.0
        v2 = 0.0
    else:
        p0 = vstate[i, j]
        p1 = vstate[i, j + 1]
        p2 = vstate[i, j + 2]
        v0 = vstate[i, j + 3]
        v1 = vstate[i, j + 4]
        v2 = vstate[i, j + 5]
    d0 = p0 - a0
    d1 = p1 - a1
    d2 = p2 - a2
    dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    s = 0.0
    e0 = 0.0
    e1 = 0.0
    e2 = 0.0
    if dist > length:
        e0 = d0 / dist
        e1 = d1 / dist
        e2 = d2 / dist
        s = k * (dist - length) + c * ((v0 - va0) * e0 + (v1 - va1) * e1 + (v2 - va2) * e2)
        if s < 0.0:
            s = 0.0
    if advance:
        v0 = v0 - s * e0 / m_p * dt
        v1 = v1 - s * e1 / m_p * dt
        v2 = v2 + (-s * e2 / m_p - g) * dt
        p0 = p0 + v0 * dt
        p1 = p1 + v1 * dt
        p2 = p2 + v2 * dt
        if p2 <= 0.0:  # resting on the floor
            p2 = 0.0
            v0 = 0.0
            v1 = 0.0
            v2 = 0.0
        vstate[i, j] = p0
        vstate[i, j + 1] = p1
        vstate[i, j + 2] = p2
        vstate[i, j + 3] = v0
        vstate[i, j + 4] = v1
        vstate[i, j + 5] = v2
    return s * e0, s * e1, s * e2


@core
def air_jet_down(x, qpos, i, vstate):  # pragma: no cover - compiled
    """:func:`jet_speed` at vehicle ``i``'s CoM ``qpos[i, 0:3]`` at its time ``vstate[i, 11]``."""
    if x[X_JET] == 0.0:
        return 0.0
    t = vstate[i, 11] if vstate.shape[1] > 11 else 0.0
    return jet_speed(x, qpos[i, 0], qpos[i, 1], qpos[i, 2], t)


@core
def scale_rotor_loads(x, row, c_thrust, c_torque):  # pragma: no cover - compiled
    """Multiply the rotor thrusts ``row[c_thrust:+4]`` and torques ``row[c_torque:+4]`` by the
    block's scales (the kernel calls it only when ``x[X_ON]`` is set)."""
    for k in range(4):
        row[c_thrust + k] = row[c_thrust + k] * x[X_THRUST + k]
        row[c_torque + k] = row[c_torque + k] * x[X_TORQUE + k]


@core
def extra_wrench(
    x, rot_wb, i, qpos, qvel, rotor_f, drag_f, omega, spin, rotor_pos, vstate, dt, advance, out
):  # pragma: no cover - compiled
    """The extra force and moment (body FLU, about the CoM) of the block ``x`` for vehicle ``i``
    into ``out`` (6,): constant body and world forces, the moment-arm offset on the rotor force sum
    ``rotor_f`` (3,) and the drag ``drag_f`` (3,), and the rotating imbalance forces of the rotors
    at speeds ``omega`` (4,), spins ``spin`` (4,), hubs ``rotor_pos`` (4, 3); the blade phases are
    ``vstate[i, 7:11]`` and advance by ``spin Omega dt`` with ``advance``; the tethered payload
    from ``qpos[i]``, ``qvel[i]`` (CoM, world) and its state ``vstate[i, 12:18]`` (module docstring)."""
    fx = x[X_FORCE]
    fy = x[X_FORCE + 1]
    fz = x[X_FORCE + 2]
    # world force -> body: R^T F_w
    for c in range(3):
        fw = (
            rot_wb[i, 0, c] * x[X_FORCE_W]
            + rot_wb[i, 1, c] * x[X_FORCE_W + 1]
            + rot_wb[i, 2, c] * x[X_FORCE_W + 2]
        )
        if c == 0:
            fx += fw
        elif c == 1:
            fy += fw
        else:
            fz += fw
    ax = x[X_ARM]
    ay = x[X_ARM + 1]
    az = x[X_ARM + 2]
    gx = rotor_f[0] + drag_f[0]
    gy = rotor_f[1] + drag_f[1]
    gz = rotor_f[2] + drag_f[2]
    mx = x[X_MOMENT] + (ay * gz - az * gy)
    my = x[X_MOMENT + 1] + (az * gx - ax * gz)
    mz = x[X_MOMENT + 2] + (ax * gy - ay * gx)
    if x[X_IMB_ON] != 0.0 and vstate.shape[1] >= 11:
        for k in range(4):
            a = x[X_IMB + k]
            psi = vstate[i, 7 + k]
            w = omega[k]
            if a != 0.0:
                f = a * w * w
                f0 = f * math.cos(psi + x[X_PHASE0 + k])
                f1 = f * math.sin(psi + x[X_PHASE0 + k])
                px = rotor_pos[k, 0]
                py = rotor_pos[k, 1]
                pz = rotor_pos[k, 2]
                fx += f0
                fy += f1
                mx += -pz * f1
                my += pz * f0
                mz += px * f1 - py * f0
            if advance:
                psi = psi + spin[k] * w * dt
                if psi > math.pi or psi < -math.pi:
                    psi = math.atan2(math.sin(psi), math.cos(psi))
                vstate[i, 7 + k] = psi
    if x[X_PAY] != 0.0 and vstate.shape[1] >= VS_PAY + 6:
        pf0, pf1, pf2 = payload_step(x, rot_wb, i, qpos, qvel, vstate, dt, advance)
        # the cable's pull (world) on the body at r_a: body force R^T F and moment r_a x R^T F
        b0 = rot_wb[i, 0, 0] * pf0 + rot_wb[i, 1, 0] * pf1 + rot_wb[i, 2, 0] * pf2
        b1 = rot_wb[i, 0, 1] * pf0 + rot_wb[i, 1, 1] * pf1 + rot_wb[i, 2, 1] * pf2
        b2 = rot_wb[i, 0, 2] * pf0 + rot_wb[i, 1, 2] * pf1 + rot_wb[i, 2, 2] * pf2
        rx = x[X_PAY_R]
        ry = x[X_PAY_R + 1]
        rz = x[X_PAY_R + 2]
        fx += b0
        fy += b1
        fz += b2
        mx += ry * b2 - rz * b1
        my += rz * b0 - rx * b2
        mz += rx * b1 - ry * b0
    out[0] = fx
    out[1] = fy
    out[2] = fz
    out[3] = mx
    out[4] = my
    out[5] = mz
