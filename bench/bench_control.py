"""Cost of one flight-controller step: the compiled core from an @njit loop vs the Python wrapper.

In one run, with ``time.perf_counter`` (best of ``--repeats``), on the same controller state:

* the state is brought to FLIGHT (hovering at 1 m) by flying :class:`sim.control.PX4Controller`
  on a small rigid-body model, then copied before every timing;
* ``core.controller_step`` called ``--steps`` times from an ``@njit`` loop with hover inputs
  (position at the setpoint, zero velocity and rates, level attitude) at the default loop rates
  (1 kHz step; rate 500 Hz, attitude 250 Hz, position 50 Hz: every loop active, each at its rate),
  and with every loop running on every step (all rates 1 kHz, the worst case per step);
* the same for N vehicles: one ``(N, N_STATE)`` state array, rows stepped in one @njit loop;
* the baseline: ``PX4Controller.step`` (the Python wrapper over the same core) on the same state
  and inputs.

Printed: microseconds per step and the ratio wrapper / compiled loop.

Run: ``python bench/bench_control.py [--steps N] [--repeats R] [--vehicles N]``
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np
from numba import njit

from sim.control import ControllerParams, FlightMode, LoopRates, PX4Controller, Setpoint, core

G = 9.80665


@njit(cache=True)
def _loop(blob, st, pos, vel, q, gyro, sp, cmd, n):  # pragma: no cover - compiled
    mode = 0
    for _ in range(n):
        mode = core.controller_step(blob, st, pos, vel, q, gyro, sp, cmd)
    return mode


@njit(cache=True)
def _loop_many(blob, cs, pos, vel, q, gyro, sp, cmd, n):  # pragma: no cover - compiled
    for _ in range(n):
        for i in range(cs.shape[0]):
            core.controller_step(blob, cs[i], pos, vel, q, gyro, sp, cmd)


def _hover_state(params: ControllerParams, hover: float) -> PX4Controller:
    """A controller flown to FLIGHT on a point-mass + attitude model (hovering at z = -1 m)."""
    ctl = PX4Controller(params, 1000.0, hover)
    dt = 1e-3
    p, v = np.array([0.0, 0.0, -0.08]), np.zeros(3)
    q, w = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
    sp = Setpoint(position=np.array([0.0, 0.0, -1.0]), yaw=0.0)
    for k in range(12000):
        if k == 100:
            ctl.arm()
        if k == 1200:
            ctl.takeoff(target_z=-1.0)
        cmd = ctl.step(p, v, q, w, sp)
        f = 4.0 * float(np.mean(cmd**2)) * (0.5 * G / 4.0) / hover  # thrust ~ c^2, hover at `hover`
        acc = np.array([0.0, 0.0, G - f / 0.5])
        v = v + acc * dt
        if p[2] + v[2] * dt >= -0.08 and v[2] >= 0:
            p[2], v[:] = -0.08, 0.0
        else:
            p = p + v * dt
    if ctl.mode != FlightMode.FLIGHT:
        raise RuntimeError(f"bench set-up: the controller is in {ctl.mode!r}, not FLIGHT")
    return ctl


def _best(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _measure(
    params: ControllerParams, steps: int, repeats: int, n_vehicles: int
) -> tuple[float, float, float]:
    hover = 0.245
    ctl = _hover_state(params, hover)
    snapshot = ctl.state.copy()
    pos = np.array([0.0, 0.0, -1.0])
    vel = np.zeros(3)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    gyro = np.zeros(3)
    sp = np.full(core.SP_WIDTH, np.nan)
    sp[0:3] = pos
    sp[9] = 0.0
    cmd = np.zeros(4)
    st = snapshot.copy()
    _loop(ctl.blob, st, pos, vel, q, gyro, sp, cmd, 10)  # compile / load the cache

    def compiled():
        st[:] = snapshot
        mode = _loop(ctl.blob, st, pos, vel, q, gyro, sp, cmd, steps)
        assert mode == FlightMode.FLIGHT

    cs = np.tile(snapshot, (n_vehicles, 1))
    n_many = max(steps // n_vehicles, 1)
    _loop_many(ctl.blob, cs, pos, vel, q, gyro, sp, cmd, 1)

    def many():
        cs[:] = snapshot
        _loop_many(ctl.blob, cs, pos, vel, q, gyro, sp, cmd, n_many)

    setpoint = Setpoint(position=pos.copy(), yaw=0.0)
    n_py = max(steps // 20, 1)

    def wrapper():
        ctl.state[:] = snapshot
        for _ in range(n_py):
            ctl.step(pos, vel, q, gyro, setpoint)
        assert ctl.mode == FlightMode.FLIGHT

    t_c = _best(compiled, repeats) / steps * 1e6
    t_m = _best(many, repeats) / (n_many * n_vehicles) * 1e6
    t_w = _best(wrapper, repeats) / n_py * 1e6
    return t_c, t_m, t_w


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200_000, help="controller steps per timing (default 200000)")
    ap.add_argument("--repeats", type=int, default=5, help="timings, best taken (default 5)")
    ap.add_argument("--vehicles", type=int, default=64, help="vehicles in the (N, N_STATE) run (default 64)")
    args = ap.parse_args()

    base = ControllerParams()
    every = dataclasses.replace(base, loops=LoopRates(rate_hz=1000.0, attitude_hz=1000.0, position_hz=1000.0))
    print(f"controller state row: {core.N_STATE} float64, parameter blob: {core.N_BLOB} float64")
    for name, params in (
        ("default loop rates (500/250/50 Hz in a 1 kHz step)", base),
        ("every loop every step", every),
    ):
        t_c, t_m, t_w = _measure(params, args.steps, args.repeats, args.vehicles)
        print(f"{name}:")
        print(f"  controller_step from an @njit loop        {t_c:8.3f} us/step")
        print(f"  {args.vehicles} vehicles, (N, N_STATE) rows, @njit loop {t_m:8.3f} us/step/vehicle")
        print(f"  PX4Controller.step (Python wrapper)       {t_w:8.3f} us/step")
        print(f"  ratio wrapper / compiled loop             {t_w / t_c:8.1f}")


if __name__ == "__main__":
    main()
