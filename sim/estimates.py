"""What the flight controller sees in the loop: a statistical model of PX4's own estimates.

PX4 flies on its estimates, not on truth. Running the full sensor models and the attitude filter at
every physics step would cost more than the physics, so the controller is fed by truth plus error
processes with the statistics of those estimates, drawn from the flight's seed in blocks (the same
seed gives the same errors whatever the episode length or the block size):

* gyro: truth body rate + turn-on bias + white noise (ICM-20689 class density, as
  :class:`sim.sensors.imu.ImuParams`);
* attitude: truth rotated by a small error whose rotation vector is a first-order Gauss-Markov
  process (tilt a few tenths of a degree, heading about a degree: EKF2-class figures);
* position and velocity: what PX4 fuses from a mocap system, as in the paper's arena -- truth
  delayed by the mocap latency and held at the mocap rate, plus white position noise and a
  Gauss-Markov velocity error.

The recorded ``attitude`` stream of a flight is the flight-controller filter run on the simulated
IMU and magnetometer (:mod:`sim.sensors.attitude`), as a PX4 log would hold it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .jit import core


@dataclass(frozen=True)
class EstimatorParams:
    """Error statistics of the controller's in-loop estimates (module docstring).

    Defaults (assumptions, typical of a calibrated Pixhawk-class flight controller with mocap):
    gyro noise density 0.008 deg/s/sqrt(Hz) (ICM-20689 class) and a 0.1 deg/s residual bias after
    PX4's gyro calibration; attitude error 0.3 deg tilt, 1 deg heading, 2 s correlation time;
    mocap at 120 Hz with 8 ms latency and 1 mm noise; velocity error 0.02 m/s, 0.5 s correlation.
    """

    gyro_density_dps_rthz: float = 0.008
    gyro_bias_dps: float = 0.1
    attitude_tilt_deg: float = 0.3
    attitude_heading_deg: float = 1.0
    attitude_tau_s: float = 2.0
    position_rate_hz: float = 120.0
    position_latency_s: float = 0.008
    position_noise_m: float = 0.001
    velocity_noise_m_s: float = 0.02
    velocity_tau_s: float = 0.5


#: columns of one step of the error processes (:meth:`ControllerInputs.errors`)
E_GYRO, E_Q, E_POS, E_VEL = 0, 3, 7, 10
N_ERRORS = 13
#: columns of one step's estimates (:func:`estimate_core`): position, velocity, q, gyro
N_ESTIMATES = 13


def state_width(delay: int) -> int:
    """Width of an estimator state row: step counter, held position (3), ``delay + 1`` (p, v) slots."""
    return 4 + 6 * (int(delay) + 1)


@core
def estimate_core(est, delay, hold, pos, vel, q, gyro, err, out):  # pragma: no cover - compiled
    """One physics step of the estimate model (module docstring), compiled.

    ``est`` is the state row (:func:`state_width`): ``[k, held position (3), ring of delay + 1
    (position, velocity) samples]``; ``pos, vel`` (NED), ``q`` (w, x, y, z, FRD -> NED) and
    ``gyro`` (FRD) the truth of the step; ``err`` (:data:`N_ERRORS`,) the step's errors
    (:meth:`ControllerInputs.errors`); writes ``[position, velocity, q, gyro]`` into ``out``.
    Position: truth ``delay`` steps old, sampled every ``hold`` steps, plus white noise; velocity:
    the delayed truth plus the Gauss-Markov error; attitude: ``q * q_err``; gyro: truth + error.
    """
    k = int(est[0])
    n_slots = delay + 1
    slot = k % n_slots
    base = 4 + 6 * slot
    for c in range(3):
        est[base + c] = pos[c]
        est[base + 3 + c] = vel[c]
    old = (k - delay) % n_slots if k >= delay else 0
    ob = 4 + 6 * old
    if k % hold == 0:
        for c in range(3):
            est[1 + c] = est[ob + c] + err[E_POS + c]
    for c in range(3):
        out[c] = est[1 + c]
        out[3 + c] = est[ob + 3 + c] + err[E_VEL + c]
        out[10 + c] = gyro[c] + err[E_GYRO + c]
    aw, ax, ay, az = q[0], q[1], q[2], q[3]
    bw, bx, by, bz = err[E_Q], err[E_Q + 1], err[E_Q + 2], err[E_Q + 3]
    out[6] = aw * bw - ax * bx - ay * by - az * bz
    out[7] = aw * bx + ax * bw + ay * bz - az * by
    out[8] = aw * by - ax * bz + ay * bw + az * bx
    out[9] = aw * bz + ax * by - ay * bx + az * bw
    est[0] = k + 1


@core
def _gauss_markov_rows(w, a, state, out):  # pragma: no cover - compiled
    """First-order Gauss-Markov rows ``x_k = a x_(k-1) + w_k`` from ``x_(-1) = state``, per column."""
    for c in range(w.shape[1]):
        x = state[c]
        for k in range(w.shape[0]):
            x = a * x + w[k, c]
            out[k, c] = x


@core
def _quat_from_rotvec_rows(v, out):  # pragma: no cover - compiled
    """Unit quaternions (w, x, y, z) of the rotation vectors ``v`` (n, 3): ``(cos(th / 2),
    sin(th / 2) v / th)``, ``th = |v|``, with the series of ``sin(th / 2) / th`` below 1e-3 rad."""
    for k in range(v.shape[0]):
        x, y, z = v[k, 0], v[k, 1], v[k, 2]
        th2 = x * x + y * y + z * z
        th = math.sqrt(th2)
        if th < 1e-3:
            s = 0.5 - th2 / 48.0 + th2 * th2 / 3840.0
        else:
            s = math.sin(0.5 * th) / th
        out[k, 0] = math.cos(0.5 * th)
        out[k, 1] = s * x
        out[k, 2] = s * y
        out[k, 3] = s * z


class ControllerInputs:
    """The estimates the controller gets at each physics step (module docstring).

    Call :meth:`__call__` once per physics step, in order, with the truth of that step; it returns
    ``(position_ned, velocity_ned, q_ned_frd, gyro_frd)``. The compiled flight loop
    (:mod:`sim.loop`) instead takes :meth:`errors` for a run of steps and the state row
    :attr:`state` and calls :func:`estimate_core` itself; both give the same numbers.
    """

    BLOCK = 4096

    def __init__(self, params: EstimatorParams, dt: float, seed: int) -> None:
        self.p = params
        self.dt = float(dt)
        self.rng = np.random.default_rng(int(seed))
        d2r = math.pi / 180.0
        p = params
        self._gyro_sigma = p.gyro_density_dps_rthz * d2r / math.sqrt(self.dt)
        self._gyro_bias = self.rng.standard_normal(3) * p.gyro_bias_dps * d2r
        self._att_sigma = np.array([p.attitude_tilt_deg, p.attitude_tilt_deg, p.attitude_heading_deg]) * d2r
        self._a_att = math.exp(-self.dt / p.attitude_tau_s)
        self._a_vel = math.exp(-self.dt / p.velocity_tau_s)
        # stationary initial states of the Gauss-Markov processes
        self._att_state = self.rng.standard_normal(3) * self._att_sigma
        self._vel_state = self.rng.standard_normal(3) * p.velocity_noise_m_s
        self.delay = max(int(round(p.position_latency_s / self.dt)), 0)
        self.hold = max(int(round(1.0 / (p.position_rate_hz * self.dt))), 1)
        #: the estimator's state row (:func:`estimate_core`)
        self.state = np.zeros(state_width(self.delay))
        self._block = np.zeros((0, N_ERRORS))
        self._j = 0  # index inside the current block
        self._out = np.zeros(N_ESTIMATES)

    def _gauss_markov(self, state: np.ndarray, a: float, sigma: np.ndarray, n: int) -> np.ndarray:
        w = self.rng.standard_normal((n, 3)) * sigma * math.sqrt(1.0 - a * a)
        out = np.empty((n, 3))
        _gauss_markov_rows(w, a, state, out)
        return out

    def _next_block(self) -> None:
        n = self.BLOCK
        b = np.empty((n, N_ERRORS))
        b[:, E_GYRO : E_GYRO + 3] = self.rng.standard_normal((n, 3)) * self._gyro_sigma + self._gyro_bias
        att = self._gauss_markov(self._att_state, self._a_att, self._att_sigma, n)
        self._att_state = att[-1].copy()
        _quat_from_rotvec_rows(att, b[:, E_Q : E_Q + 4])
        b[:, E_POS : E_POS + 3] = self.rng.standard_normal((n, 3)) * self.p.position_noise_m
        vel = self._gauss_markov(self._vel_state, self._a_vel, np.full(3, self.p.velocity_noise_m_s), n)
        self._vel_state = vel[-1].copy()
        b[:, E_VEL : E_VEL + 3] = vel
        self._block = b
        self._j = 0

    def errors(self, n: int) -> np.ndarray:
        """The error processes of the next ``n`` steps, (n, :data:`N_ERRORS`): gyro error (3),
        attitude error quaternion (4), position noise (3), velocity error (3); drawn in blocks of
        :attr:`BLOCK` steps, so the numbers do not depend on how the steps are split."""
        out = np.empty((n, N_ERRORS))
        i = 0
        while i < n:
            if self._j >= self._block.shape[0]:
                self._next_block()
            take = min(n - i, self._block.shape[0] - self._j)
            out[i : i + take] = self._block[self._j : self._j + take]
            self._j += take
            i += take
        return out

    def __call__(self, position_ned, velocity_ned, q_ned_frd, gyro_frd):
        if self._j >= self._block.shape[0]:
            self._next_block()
        err = self._block[self._j]
        self._j += 1
        o = self._out
        estimate_core(
            self.state,
            self.delay,
            self.hold,
            np.asarray(position_ned, dtype=float),
            np.asarray(velocity_ned, dtype=float),
            np.asarray(q_ned_frd, dtype=float),
            np.asarray(gyro_frd, dtype=float),
            err,
            o,
        )
        return o[0:3].copy(), o[3:6].copy(), o[6:10].copy(), o[10:13].copy()
