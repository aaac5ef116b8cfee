r"""Candidate ``rotor_thrust_loss``: one rotor gives a fraction ``1 - f`` of its nominal thrust
(a cut, chipped or worn propeller; the simulator's :mod:`sim.effects.rotor_damage`).

Parameter (per rotor, fitted once per rotor): ``thrust_loss`` ``f`` (1). The torque loss is the
simulator effect's default ``f_Q = 4/3 f`` (blade-element ratio of a tip cut,
:class:`sim.effects.rotor_damage.RotorThrustLossParams`; its cap at 0.95 lies beyond the fit's
bounds, 4/3 of 0.6 being 0.8, so the signature is linear in ``f`` over the whole range).

Rotor ``k`` is the simulator's index; the log's ``esc`` column that drives it is
:func:`eval.gap.channels_rot.rotor_columns` (:func:`eval.gap.rotors.rotor_map`), and the diagnosis
names it by the log's label of that column (``m3`` for a Crazyflie's ``motor.m3``, simulator rotor
1, rear-left).

Signature A: force and moments (logs with a full attitude and a body rate)
--------------------------------------------------------------------------
At the logged inputs ``u_k`` (the nominal rotor thrusts ``T_k = m k_T r_ge u_k^2`` of
:func:`eval.gap.channels_rot.rotor_thrusts`, simulator rotor order) rotor ``k`` gives ``-f T_k``
less thrust and ``-f_Q kappa T_k`` less torque, so the measured quantities change by

* ``specific_force_z`` (FRD, m/s^2): ``+f T_k / m`` (less upward force; ``T_k / m = k_T r_ge
  u_k^2`` exactly as the force model's);
* ``moment_x/y`` (N m): ``-f (-T_k r_k,y, T_k r_k,x)``; ``moment_z``: ``-f_Q s_k kappa T_k``
  (the moment channels' geometry, signs and smoothing, :mod:`eval.gap.channels_rot`).

Signature B: thrust magnitude and motor shares (logs without a full attitude: CrazyPAD)
---------------------------------------------------------------------------------------
CrazyPAD's Crazyflie logs carry the motor commands and the onboard estimate's acceleration, but
only roll and yaw of the attitude and no gyro: neither the body-frame force nor the moments can be
formed. Two channels remain (:mod:`eval.gap.replay`):

* ``specific_force_norm`` (m/s^2): ``|f|`` against ``k_T r_ge sum_i u_i^2``. Rotor ``k`` gives
  ``(1 - f) T_k``, so the measured norm is lower by ``f T_k / m = f k_T r_ge u_k^2``:
  ``delta = -f k_T r_ge u_k^2`` (exact, linear in ``f``; the in-plane forces are second order in
  hover and left out, as in the channel).
* ``trim_roll``, ``trim_pitch``, ``trim_yaw`` (1; :mod:`eval.gap.channels_rot`, "Trims": the
  moment patterns of the motor shares ``s_j = u_j / sum_i u_i``, replayed only where the moment
  channels cannot be; the channel's input: ``esc.command``, else ``esc.rpm``, else ``esc.pwm``)
  against the nominal shares' trims: the share change below, mapped through the same patterns.
  The attitude and yaw loops' integrators
  trim the inputs until the net force and the three moments are what the flight needs; with the
  weak rotor the same net load needs other inputs. Quasi-static trim, ``T_i = c u_i^2`` (``c`` the
  common coefficient of sound rotors): with ``A`` the 4 x 4 map from the rotor thrusts to the net
  load (rows: total thrust ``sum T_i``; roll ``-sum T_i r_i,y``; pitch ``sum T_i r_i,x``; yaw
  ``sum s_i kappa_i T_i``), the damaged vehicle flies ``A_f T = b`` and the sound one, for the
  same load, ``A_0 T^0 = b``. ``A_f`` differs from ``A_0`` only in the yaw entry of rotor ``k``:
  its torque per thrust is ``kappa (1 - f_Q) / (1 - f)``. With the logged inputs ``u`` (the
  damaged vehicle's) ``T_i = c u_i^2`` for ``i != k``, ``T_k = (1 - f) c u_k^2``, and

      T^0 = T + A_0^-1 (A_f - A_0) T = T + w s_k kappa (f - f_Q) c u_k^2,   w = A_0^-1 e_yaw,

  so ``T^0_i = c u_i^2 (1 - f b_i)`` exactly, with

      b_i = delta_ik + (f_Q / f - 1) kappa s_k w_i u_k^2 / u_i^2.

  For a symmetric X quad ``kappa w_i = s_i / 4``: ``b_k = 1 + 1/12``, the rotor of the same spin
  (its diagonal partner) ``+1/12 u_k^2 / u_i^2``, the two of the other spin ``-1/12 u_k^2 / u_i^2``:
  the cut rotor loses more torque than thrust (``f_Q = 4/3 f``), and the yaw loop moves ``f/12``
  of its thrust onto the rotors of its own spin. The yaw balance matters: it splits the other
  three shares into the partner's (``-0.021 f``) and the opposite pair's (``-0.042 f`` each), where
  a thrust balance alone would give ``-0.031 f`` to each (equal shares). The sound vehicle's
  inputs are ``u^0_i = u_i sqrt(1 - f b_i)``; to first order in ``f``
  ``u^0_i = u_i (1 - f b_i / 2)`` and the shares ``s^0_i = u^0_i / sum u^0``, so the measured
  share changes by

      delta s_i = s_i - s^0_i = f s_i (b_i - sum_j s_j b_j) / 2,

  evaluated at the logged shares ``s_i`` and inputs: ``+0.104 f`` on the cut rotor at equal
  shares. The first-order expansion under-states the exact change by ``f/3`` of it or less at equal
  shares (``1 - sqrt(1 - f)`` against ``f / 2`` and the normalisation): 2.7 % at ``f = 0.07``, 6 %
  at 0.15 (the fit's ``f`` is high by as much); it keeps the signature linear, so the attribution
  fits ``f`` in one solve. ``A_0`` is the preset's geometry (``rotor_positions_frd``,
  ``rotor_spin``, ``kappa`` of :class:`eval.gap.channels_rot.RotorGeometry`). Written here with
  ``T ~ u^2`` (``p = 2``); where the thrust follows the input as ``u^p`` locally
  (:func:`motor_chain`) the sound vehicle's inputs are ``u_i (1 - f b_i)^(1/p)`` and every share
  change is ``2 / p`` times the above (:func:`share_delta`'s ``p``): a Crazyflie's
  battery-compensated, thrust-linear command (``p = 1``) moves the shares twice as far per loss.
  Airborne samples only (the channel's valid samples).

Which signature a flight gets: A where the flight supports the force and moment channels
(:func:`_rigid.needs_force_and_moment`), plus the norm change ``-phi_T T_k / m`` (the norm channel
is replayed on every flight with a measured force); else B (the motors and a measured ``|f|``).
The trims are replayed only where the moment channels are not: where both could be, the
moments carry the trim already (the predicted moment of the trimmed inputs against the measured
one), and the other rigid-body candidates (``com_offset``, ``added_mass``) are compared on the same
channels.

Per input, not per rotor speed
------------------------------
The simulator's effect scales the thrust and torque at the rotor's *speed*. Where the log's input
is a command (``esc.command``, ``esc.pwm``), the lighter-loaded motor speeds up at the same
command (the DC-motor balance of :mod:`sim.effects.motor`, ``esc_mapping``): at a fixed command
``d ln Omega / d ln k_q = -sigma``, ``sigma = k_q Omega / (2 k_q Omega + k_t k_e / R)``
(:func:`motor_chain`), so per command the rotor loses ``phi_T = f - 2 sigma f_Q`` of its thrust
and ``phi_Q = f_Q (1 - 2 sigma)`` of its torque to first order; ``phi_Q - phi_T = f_Q - f``
whatever the motor. The exact steady state (:func:`exact_losses`: the load ``(1 - f_Q) x^2 + beta
x = 1 + beta`` of the speed ratio ``x``, ``beta = (1 - 2 sigma) / sigma``) is not linear in ``f``;
the deltas take ``f`` times its value at :data:`F_REF` = 0.1 over ``F_REF`` (the secant: linear,
so the attribution fits ``f`` in one solve; on the Crazyflie preset, ``sigma`` = 0.39, the
first-order ``phi_Q - phi_T`` is 6 % low at ``f`` = 0.06 and 21 % at 0.2, the secant 5 % high and
12 % low).

The nominal model squares the input (``T = m k_T r_ge u^2``, :mod:`eval.gap.replay`), while the
thrust follows it locally as ``u^p``, ``p = d ln T / d ln u`` (:func:`motor_chain`). The attitude
and yaw loops trim the inputs until the true load balances, and the model's prediction from those
inputs moves by ``2 / p`` times the true change, so every delta of both signatures is ``2 / p``
times the per-input loss's (``A_0 diag(T) p eps = phi`` for the trim's log-input change ``eps``,
and the prediction moves by ``2 A_0 diag(T) eps``; ``p`` the mean over the rotors, per-rotor in
the shares). Where ``sigma`` and ``p`` come from:

* ``esc.rpm``, or a simulated motor linear in the command (``esc_mapping`` off): ``sigma = 0``,
  ``p = 2``;
* the preset's DC motor: ``sigma`` above and ``p = 2 (1 - sigma) (1 + k_t I_0 / C) c / (c -
  c_db)`` (``d ln Omega / d ln C = 1 - sigma`` for the drive ``C = (k_t / R)(d V - R I_0)``;
  ``c`` the command, ``c_db`` the ESC's deadband). The paper's vehicle: ``sigma`` ~0.04,
  ``p`` ~2.0; the Crazyflie preset (1.53 ohm and 20 000 rpm/V, guesses of the preset): ``sigma``
  ~0.39, ``p`` ~1.25, without which the simulated losses came back 1.7-1.9 times too large;
* a log that declares its command law (``metadata["esc_command_law"]``, :func:`command_law`):
  the Crazyflie firmware's battery compensation makes ``motor.m*`` a thrust-linear demand
  (:mod:`flightlog.crazyflie`, checked on each file's PWM), so ``p = 1`` for ``esc.command``, and
  the motor's voltage follows the firmware's thrust-voltage curve ``V(T)``, whose exponent ``q =
  d ln T / d ln V`` (1.56 at CrazyPAD's hover command 0.62: ``T`` = 37 g of the curve's 60 g scale)
  gives ``sigma = 1 - (q / 2)(1 - R I_0 / V)`` ~0.25 (the DC motor's ``q = 2 (1 - sigma) V / (V -
  R I_0)``; ``R I_0`` the preset's); ``p = q`` for ``esc.pwm``. The curve is a thrust-stand
  measurement in the firmware, the preset's motor constants a guess; where they disagree the
  curve is taken for the logs that carry it. Per command a tip cut of the Crazyflie then loses
  ``phi_T`` ~0.36 f of its thrust and ``phi_Q - phi_T = f / 3`` of torque beyond it.

Zero on the floor. The in-plane forces and the inflow of the damaged rotor are left as the nominal
ones (second order, as in the simulator).

Told apart from ``com_offset`` (whose hover moment can mimic the roll/pitch part) by
``specific_force_z`` and ``moment_z``, which a CoM offset leaves unchanged; from ``added_mass``
by the moments. On signature B from ``com_offset`` (signature B: roll and pitch trims only) by
``trim_yaw``; the rotor among the two of one spin, whose yaw trims are the same, only by its
thrust part in roll and pitch, which a centre of mass moved along their diagonal mimics.

``sim_config``: ``{"effects": "+rotor_thrust_loss", "vehicle": {"rotor_thrust_loss":
{"thrust_loss": [..4..]}}}`` (the ``--config`` path of ``aio generate``: ``[vehicle]`` overrides
with a table named after the effect, :mod:`sim.effects.extension`); the torque loss is left to the
effect's default (4/3 of the thrust loss), the same rule as the delta.

Ranges: fit ``0 .. 0.6``; selftest ``0.05 .. 0.3`` (CrazyPAD's 1-2 mm cuts of a 23.5 mm blade are
~0.06-0.13 by the blade-element estimate of the effect's docstring).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from flightlog import Flight

from .. import channels_rot as cr
from ..phases import motor_input
from ..replay import _needs_norm
from . import _rigid
from .base import Candidate, ParamSpec, register_candidate

__all__ = ["CANDIDATE", "share_coefficients", "share_delta", "signature", "torque_loss_of"]

FORCE_CHANNELS = ("specific_force_z", "moment_x", "moment_y", "moment_z")
SHARE_CHANNELS = cr.TRIM_CHANNELS  # trim_roll/pitch/yaw: the shares' trims where no moment channel is
NORM_CHANNELS = ("specific_force_norm", *SHARE_CHANNELS)
CHANNELS = FORCE_CHANNELS + NORM_CHANNELS
#: the torque loss per thrust loss (the simulator effect's default rule, below its cap)
TORQUE_RATIO = 4.0 / 3.0


def torque_loss_of(thrust_loss: float) -> float:
    """The simulator effect's default torque loss for a thrust loss (4/3, capped at 0.95)."""
    from sim.effects.rotor_damage import RotorThrustLossParams

    f = float(np.clip(thrust_loss, 0.0, 0.99))
    return RotorThrustLossParams(thrust_loss=(f, 0.0, 0.0, 0.0)).torque_loss[0]


def signature(flight: Flight) -> str | None:
    """``"force"`` (signature A), ``"norm"`` (signature B) or None (neither: module docstring)."""
    if _rigid.needs_force_and_moment(flight) is None:
        return "force"
    if _needs_norm(flight) is None and motor_input(flight) is not None:
        if motor_input(flight)[2].shape[1] == 4:
            return "norm"
    return None


def _needs(flight: Flight) -> str | None:
    if signature(flight) is not None:
        return None
    a = _rigid.needs_force_and_moment(flight)
    b = _needs_norm(flight) or "the share signature needs four motors"
    return f"{a}; and for the thrust-norm/motor-share signature: {b}"


def _esc_mapping_on(flight: Flight) -> bool:
    """Whether the flight's motor speed follows the DC-motor balance (the simulator's
    ``esc_mapping`` effect): a simulated flight's metadata says; a real motor always does."""
    eff = flight.metadata.get("effects") if isinstance(flight.metadata, dict) else None
    if isinstance(eff, dict) and "esc_mapping" in eff:
        e = eff["esc_mapping"]
        return bool(e.get("on", True) if isinstance(e, dict) else e)
    return True


#: the thrust loss at which the per-input losses are linearised (the secant through 0 and this
#: point: module docstring, "per input")
F_REF = 0.1


def command_law(flight: Flight) -> dict | None:
    """The log's declared law from its command to the thrust (``metadata["esc_command_law"]``,
    set by a reader that knows it, e.g. :mod:`flightlog.crazyflie`'s thrust-linear command with its
    battery-compensation curve), or None."""
    law = flight.metadata.get("esc_command_law") if isinstance(flight.metadata, dict) else None
    if (
        isinstance(law, dict)
        and law.get("law") == "thrust_linear"
        and len(law.get("voltage_of_thrust", ())) == 3
    ):
        return law
    return None


def _curve_exponent(law: dict, u: np.ndarray) -> np.ndarray:
    """``q = d ln T / d ln V`` of the declared thrust-voltage curve ``V(T) = a2 T^2 + a1 T + a0`` at
    the thrust ``T = full_scale u`` of the commands ``u`` (module docstring)."""
    a2, a1, a0 = (float(x) for x in law["voltage_of_thrust"])
    thr = float(law.get("thrust_full_scale", 1.0)) * np.maximum(u, 1e-6)
    v = a2 * thr**2 + a1 * thr + a0
    dv = 2.0 * a2 * thr + a1
    return np.where(dv > 0, v / np.maximum(thr * dv, 1e-12), 2.0)


def motor_chain(
    flight: Flight, model: Any, thrust: np.ndarray, u: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``(sigma, p)`` of rotors giving ``thrust`` (N) at the inputs ``u`` (the model's input):
    ``sigma = -d ln Omega / d ln k_q`` at a fixed input (the lighter-loaded motor speeds up) and
    ``p = d ln T / d ln u``, the thrust's local exponent in the input that the nominal model
    squares (module docstring, "per input"):

    * ``esc.rpm``, or a simulated motor linear in the command (``esc_mapping`` off): 0 and 2;
    * a log declaring a thrust-linear command (:func:`command_law`: the Crazyflie firmware's
      battery compensation) with the input ``esc.command``: ``p = 1``; with ``esc.pwm`` (the
      voltage fraction) ``p = q``; and ``sigma = 1 - (q / 2) (1 - R I_0 / V)`` from the curve's
      exponent ``q = d ln T / d ln V`` (the DC motor's ``q = 2 (1 - sigma) V / (V - R I_0)``);
    * otherwise the preset's DC motor (:mod:`sim.effects.motor`'s steady state ``k_q Omega^2 +
      (k_t k_e / R) Omega = (k_t / R)(d V - R I_0)`` with the rotor of ``static_coefficients``:
      ``Omega = 2 pi sqrt(T / (C_T0 rho D^4))``, ``k_q = C_Q0 rho D^5 / (2 pi)^2``):
      ``sigma = k_q Omega / (2 k_q Omega + k_t k_e / R)``, ``p = 2 (1 - sigma) (1 + k_t I_0 / C)
      c / (c - c_db)`` (``C = k_q Omega^2 + (k_t k_e / R) Omega``, ``c`` the command, ``c_db``
      the ESC's deadband; ``c / (c - c_db)`` is 1 for the input ``esc.pwm``)."""
    zero = np.zeros_like(thrust, dtype=float)
    if model is None or model.input == "esc.rpm" or not _esc_mapping_on(flight):
        return zero, zero + 2.0
    g = _rigid.geometry(model)
    v = g.vehicle
    mot = v.motor
    law = command_law(flight)
    if law is not None and u is not None and model.input in ("esc.command", "esc.pwm"):
        q = _curve_exponent(law, u)
        a2, a1, a0 = (float(x) for x in law["voltage_of_thrust"])
        thr = float(law.get("thrust_full_scale", 1.0)) * np.maximum(u, 1e-6)
        volts = np.maximum(a2 * thr**2 + a1 * thr + a0, 1e-6)
        sig = np.clip(1.0 - 0.5 * q * (1.0 - mot.winding_resistance * mot.no_load_current / volts), 0.0, 0.5)
        return sig, (zero + 1.0) if model.input == "esc.command" else q
    d = 2.0 * float(v.rotor.radius)
    rho = float(v.rho)
    omega = 2.0 * np.pi * np.sqrt(np.maximum(thrust, 0.0) / (g.c_t0 * rho * d**4))
    kq = g.c_q0 * rho * d**5 / (2.0 * np.pi) ** 2
    b = mot.k_t * mot.k_e / mot.winding_resistance
    sig = kq * omega / np.maximum(2.0 * kq * omega + b, 1e-30)
    c_load = kq * omega**2 + b * omega
    p = 2.0 * (1.0 - sig) * (1.0 + mot.k_t * mot.no_load_current / np.maximum(c_load, 1e-30))
    if model.input == "esc.command" and u is not None:
        db = float(getattr(mot, "deadband", 0.0))
        p = p * np.where(u > db + 1e-6, u / np.maximum(u - db, 1e-6), 1.0)
    return sig, p


def exact_losses(sigma: np.ndarray, f: float) -> tuple[np.ndarray, np.ndarray]:
    """``(phi_T, phi_Q)`` exactly for the motor's steady state at a fixed input: with ``x =
    Omega' / Omega`` and ``beta = (k_t k_e / R) / (k_q Omega) = (1 - 2 sigma) / sigma``, the load
    ``(1 - f_Q) x^2 + beta x = 1 + beta``; ``phi_T = 1 - (1 - f) x^2``, ``phi_Q = 1 - (1 - f_Q) x^2``
    (``f_Q = 4/3 f``)."""
    fq = TORQUE_RATIO * f
    sig = np.clip(np.asarray(sigma, float), 0.0, 0.5)
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.where(sig > 1e-9, (1.0 - 2.0 * sig) / np.maximum(sig, 1e-9), np.inf)
        a = 1.0 - fq
        x = np.where(
            np.isfinite(beta),
            2.0 * (1.0 + beta) / (beta + np.sqrt(beta**2 + 4.0 * a * (1.0 + beta))),
            1.0,
        )
    x2 = x * x
    return 1.0 - (1.0 - f) * x2, 1.0 - (1.0 - fq) * x2


def per_input_losses(sigma: np.ndarray, f: float) -> tuple[np.ndarray, np.ndarray]:
    """``(phi_T, phi_Q)``: the thrust and torque lost at the logged *input* by a rotor whose
    propeller gives ``1 - f`` of the thrust and ``1 - 4/3 f`` of the torque at the same speed,
    linear in ``f``: ``f`` times the exact losses at :data:`F_REF` over ``F_REF``
    (:func:`exact_losses` with :func:`motor_chain`'s ``sigma``; to first order ``phi_T = f - 2
    sigma f_Q``, ``phi_Q = f_Q (1 - 2 sigma)``)."""
    pt, pq = exact_losses(sigma, F_REF)
    return f * pt / F_REF, f * pq / F_REF


def share_coefficients(geometry: cr.RotorGeometry, rotor: int) -> np.ndarray:
    """``kappa s_k w_i`` (4,), ``w = A_0^-1 e_yaw`` from the preset's geometry: the thrust pattern
    of a unit yaw moment times rotor ``k``'s torque arm (module docstring, signature B; ``s_i s_k /
    4`` for a symmetric X quad)."""
    w = np.linalg.solve(_rigid.load_map(geometry), np.array([0.0, 0.0, 0.0, 1.0]))
    return geometry.torque_ratio * geometry.spin[rotor] * w


def rotor_inputs(flight: Flight, model: Any, t: np.ndarray) -> np.ndarray:
    """The model's input of each rotor (n, 4) on ``t``, in the simulator's rotor order
    (:func:`eval.gap.channels_rot.rotor_columns`)."""
    _, tm, u_log = motor_input(flight)
    u_col = np.stack([np.interp(t, tm, u_log[:, j]) for j in range(u_log.shape[1])], axis=1)
    return u_col[:, cr.rotor_columns(flight, _rigid.geometry(model))]


def share_delta(
    flight: Flight,
    model: Any,
    t: np.ndarray,
    phi_t: np.ndarray,
    phi_q: np.ndarray,
    rotor: int,
    p: np.ndarray | float = 2.0,
) -> dict[str, np.ndarray]:
    """The change of each trim channel (``trim_roll/pitch/yaw``: the share change ``delta s`` of
    the module docstring through the trims' patterns) on ``t`` for the per-input thrust and torque
    losses ``phi_t``, ``phi_q`` (arrays on ``t``) of simulator rotor ``rotor``, the thrust
    following each rotor's input as ``u^p`` locally (``p`` (n, 4) in rotor order or a number; 2
    for the nominal model's quadratic law; module docstring, signature B)."""
    g = _rigid.geometry(model)
    u = rotor_inputs(flight, model, t)  # simulator rotor order
    ok = _rigid.loaded(u)
    us = np.where(ok[:, None], u, 1.0)
    fb = (phi_q - phi_t)[:, None] * share_coefficients(g, rotor)[None, :] * (us[:, [rotor]] / us) ** 2
    fb[:, rotor] += phi_t
    e = fb / np.broadcast_to(np.asarray(p, float), fb.shape)  # d ln u_i = -f b_i / p_i
    return _rigid.trim_change(flight, model, t, u, e)


def _delta(flight: Flight, model: Any, t: np.ndarray, theta: Mapping[str, float], rotor: int | None):
    if rotor is None:
        raise ValueError("rotor_thrust_loss is per rotor: give the rotor index")
    f = float(theta["thrust_loss"])
    g = _rigid.geometry(model)
    thr = _rigid.thrusts(flight, model, t)
    tk = thr[:, rotor]
    mass = model.mass if model.mass else g.mass
    air = _rigid.airborne(flight, t)
    u = rotor_inputs(flight, model, t)
    sig, p = motor_chain(flight, model, thr, u)
    phi_t, phi_q = per_input_losses(sig[:, rotor], f)
    # the nominal model squares the input: the load it predicts from the trimmed inputs moves by
    # 2 / p times the true change (module docstring, "per input")
    gain = 2.0 / np.maximum(np.mean(p, axis=1), 1e-6)
    if signature(flight) == "force":
        r = g.positions[rotor]
        dt_k = gain * phi_t * tk
        dq_k = gain * phi_q * tk
        dm = np.stack([dt_k * r[1], -dt_k * r[0], -dq_k * g.spin[rotor] * g.torque_ratio], axis=1)
        dm = _rigid.smooth_moment(t, dm)
        out = {
            "specific_force_z": np.where(air, dt_k / mass, 0.0),
            "specific_force_norm": np.where(air, -dt_k / mass, 0.0),
        }
        out.update(_rigid.moment_channels(np.where(air[:, None], dm, 0.0)))
        return out
    out = {"specific_force_norm": np.where(air, -gain * phi_t * tk / mass, 0.0)}
    out.update(share_delta(flight, model, t, phi_t, phi_q, rotor, p))
    return out


def _sim_config(theta: Mapping[str, float], rotor: int | None = None) -> dict[str, Any]:
    if rotor is None:
        raise ValueError("rotor_thrust_loss is per rotor: give the rotor index")
    loss = [0.0, 0.0, 0.0, 0.0]
    loss[int(rotor)] = float(theta["thrust_loss"])
    return {"effects": "+rotor_thrust_loss", "vehicle": {"rotor_thrust_loss": {"thrust_loss": loss}}}


CANDIDATE = register_candidate(
    Candidate(
        name="rotor_thrust_loss",
        params=(ParamSpec("thrust_loss", "1", 0.0, 0.6, selftest=(0.05, 0.3)),),
        channels=CHANNELS,
        delta=_delta,
        sim_config=_sim_config,
        needs=_needs,
        per_rotor=True,
        linear=True,
        description="one rotor's thrust (and 4/3 of it in torque) lost: force z and moments, "
        "or the thrust norm and the motor shares where the log has no full attitude",
        tags=("dynamics", "rotor"),
    )
)
