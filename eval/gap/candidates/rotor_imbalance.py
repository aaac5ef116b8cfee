r"""Candidate ``rotor_imbalance``: a static unbalance ``m_u e`` (kg m) on one rotor, the rotating
force ``F = m_u e Omega_k^2`` in the rotor plane at its hub (the simulator's
:mod:`sim.effects.rotor_imbalance`).

Where it shows, and the IMU chain
---------------------------------
The force turns with the blade (``F_x + i F_y = F e^{-i psi}`` FRD, ``psi = psi_0 + s_k
phi_k``), so the accelerometer sees a *co-rotating* line at the rotor frequency (~177 Hz for the
paper's vehicle in hover) and the gyroscope a yaw-rate line from its moment about the CoM. The
simulator's IMU passes both through PX4's 30 Hz second-order low-pass and a 5-sample mean
(2 kHz -> 400 Hz): the line keeps ``|G| ~ 0.018`` of its amplitude at 177 Hz
(:func:`eval.gap.channels_rot.imu_line_gain` evaluates the chain numerically, including the
fold of a line above the 200 Hz output Nyquist frequency, e.g. the Crazyflie's ~250 Hz rotors,
which land at ``400 - f``). The line is therefore small but far above the quantisation and white
noise; what competes with it is the IMU model's own rotor lines (``imu_vibration``: 0.5 m/s^2 per
rotor and axis at 1200 rad/s, random phase per axis, i.e. the vibration of a sound propeller),
which are *not* circular: their co- and counter-rotating parts are equal in expectation.

The channels (:mod:`eval.gap.channels_rot`, section "rotor lines"; one sample per 1 s window,
half overlapping, airborne): order tracking on each rotor's angle ``phi_k`` integrated from
``esc.rpm``:

* ``rotor_line_m<k>`` = ``|Z+|^2 - |Z-|^2`` with ``Z+- = mean((a_x +- i a_y) e^{i s_k phi_k})``:
  the co-rotating minus the counter-rotating line power, zero in expectation for the nominal
  vibration, ``G^2 (|alpha_k|^2 - |beta_k|^2) F^2`` for the unbalance (``alpha_k``, ``beta_k``:
  the accelerometer's response to the rotating force, its ``F / m`` plus the lever arm of the
  angular acceleration ``I^-1 (r_k x F)`` to the IMU site, :func:`~eval.gap.channels_rot.line_response`);
* ``rotor_line_yaw_m<k>`` = ``Re(Z+ conj(W) e^{-i theta_k})``, ``W`` the yaw-rate line on the
  same phase: the cross term of the accelerometer and yaw-rate lines on rotor ``k``'s own
  geometric phase ``theta_k = arg(alpha_k conj(gamma_k))``. It tells the rotor of a diagonal
  pair (same spin, phase-locked by the attitude loop so that order tracking alone cannot part
  them): their hubs are opposite, so their yaw lines are in anti-phase.

Delta (along the log, per window): with ``F^2 = u^2 <Omega_k^2>^2`` and the coherence
``C_kj = |<e^{i(phi_k - phi_j)}>|^2`` of rotor ``k``'s angle with rotor ``j``'s over the window
(the line of ``k`` leaks into ``j``'s channels as far as their angles stay locked)::

    rotor_line_m<j>     = s_j s_k G_a^2 (|alpha_k|^2 - |beta_k|^2) F^2 C_kj
    rotor_line_yaw_m<j> = [s_j = s_k] G_a G_g |alpha_k gamma_k| / Omega_k F^2 C_kj cos(theta_k - theta_j)

Quadratic in ``u`` (not linear). The unknown phase of the nominal vibration lines against the
unbalance's is the limit: their cross term gives an error of up to ``B / A`` in ``u`` (``B`` the
co-rotating amplitude of the nominal lines at the rotor frequency, ``A`` the unbalance's). ``B``
is larger than the IMU model's 0.43 m/s^2 per rotor at hover: the frame modes amplify the lines
(``1 + sum_j q_j H_j(f)``, about 2.5 at 177 Hz with ``q = 10``) and the four rotors turn at
nearly one frequency, their lines adding for as long as the attitude loop keeps them locked, so
``B ~ 1-3 m/s^2``. Measured on the paper's vehicle (4 s manual flights, one per rotor and seed):
``u = 1.5-2.5e-6`` (``F / m`` 4-6 m/s^2) came back 4-41 % high, ``u = 5-8e-6`` within 3 %.
The selftest range is therefore ``5e-6 .. 1e-5`` kg m (``F / m`` 12-25 m/s^2 before the IMU's
filter: a chipped blade, 0.2-0.3 g missing at 3 cm); below it the unbalance is of the order of
the vibration the IMU model already has, and is not reliably told from it.

``sim_config``: ``{"effects": "+rotor_imbalance", "vehicle": {"rotor_imbalance": {"unbalance":
[..4..], "phase": [0, 0, 0, 0]}}}``. Fit range ``0 .. 3e-5`` kg m; the fit starts at ``5e-7``
(the delta is flat at 0).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from flightlog import Flight

from .. import channels_rot as cr
from .base import Candidate, ParamSpec, register_candidate

__all__ = ["CANDIDATE", "line_delta"]

CHANNELS = cr.LINE_CHANNELS + cr.CROSS_CHANNELS


def _needs(flight: Flight) -> str | None:
    return cr.line_needs(flight)


def line_delta(flight: Flight, u: float, rotor: int) -> dict[str, np.ndarray]:
    """The change of every rotor-line channel (on their window clock) for unbalance ``u`` (kg m)
    on ``rotor`` (module docstring)."""
    vehicle = cr.flight_vehicle(flight)
    g = cr.rotor_geometry(vehicle)
    r = cr.rotor_lines(flight)
    k = int(rotor)
    f2 = (u * r["omega2"][:, k]) ** 2
    f_hz = r["omega"][:, k] / (2.0 * np.pi)
    ga = cr.imu_line_gain(flight, f_hz, "accel")
    gg = cr.imu_line_gain(flight, f_hz, "gyro")
    a2, b2 = cr.line_response(flight, vehicle, k)
    alpha, gamma = cr.line_coefficients(flight, vehicle, k)
    theta_k = np.angle(alpha * np.conj(gamma))
    out = {}
    for j in range(4):
        coh = r["coherence"][:, k, j]
        same = g.spin[j] == g.spin[k]
        out[cr.LINE_CHANNELS[j]] = g.spin[j] * g.spin[k] * ga**2 * (a2 - b2) * f2 * coh
        if same:
            aj, gj = cr.line_coefficients(flight, vehicle, j)
            dth = theta_k - np.angle(aj * np.conj(gj))
            out[cr.CROSS_CHANNELS[j]] = (
                ga * gg * abs(alpha * gamma) / np.maximum(r["omega"][:, k], 1.0) * f2 * coh * np.cos(dth)
            )
        else:
            out[cr.CROSS_CHANNELS[j]] = np.zeros(len(r["t"]))
    return out


def _delta(flight: Flight, model: Any, t: np.ndarray, theta: Mapping[str, float], rotor: int | None):
    if rotor is None:
        raise ValueError("rotor_imbalance is per rotor: give the rotor index")
    d = line_delta(flight, float(theta["unbalance"]), rotor)
    tw = cr.rotor_lines(flight)["t"]
    if len(t) == len(tw) and np.allclose(t, tw):
        return d
    return {c: np.interp(t, tw, v) for c, v in d.items()}


def _sim_config(theta: Mapping[str, float], rotor: int | None = None) -> dict[str, Any]:
    if rotor is None:
        raise ValueError("rotor_imbalance is per rotor: give the rotor index")
    u = [0.0, 0.0, 0.0, 0.0]
    u[int(rotor)] = float(theta["unbalance"])
    return {
        "effects": "+rotor_imbalance",
        "vehicle": {"rotor_imbalance": {"unbalance": u, "phase": [0.0] * 4}},
    }


CANDIDATE = register_candidate(
    Candidate(
        name="rotor_imbalance",
        params=(ParamSpec("unbalance", "kg m", 0.0, 3e-5, selftest=(5e-6, 1e-5), initial=5e-7),),
        channels=CHANNELS,
        delta=_delta,
        sim_config=_sim_config,
        needs=_needs,
        per_rotor=True,
        linear=False,
        description="unbalanced rotor: co-rotating accelerometer line and yaw-rate line at the rotor rate",
        tags=("dynamics", "rotor", "vibration"),
    )
)
