"""Benchmark: every sensor stream of a 3-minute flight, as a ratio to the physics time.

Run ``python bench/bench_sensors.py``. It builds a synthetic but realistic truth at 1 kHz (a smooth
random trajectory flown by a 0.5 kg quadrotor: attitude from the thrust direction, rotor speeds
from the thrust, induced flow under the rotors, battery load), then times

* the bulk suite (:func:`sim.sensors.simulate_sensors`, all eight streams), and
* the streaming suite (:class:`sim.sensors.SensorSuiteModel`, one truth sample per call, as the
  in-loop controller uses it) on a 5 s excerpt, scaled to the flight,

and prints each as a ratio to the physics time of the same flight, measured in the same run with
``sim.simulator.Simulator`` when that exists (10 s simulated and scaled), else to real time
(180 s).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from sim.sensors import SensorSuiteModel, simulate_sensors

DURATION_S = 180.0
RATE_HZ = 1000.0
MASS_KG = 0.5
G = 9.80665
ROTOR_RADIUS_M = 0.0635
RHO = 1.2


def synthetic_truth(
    duration_s: float = DURATION_S, rate_hz: float = RATE_HZ, seed: int = 0
) -> dict[str, np.ndarray]:
    """A smooth random flight at ``rate_hz`` with every field of ``sim.truth``."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * rate_hz) + 1
    t = np.arange(n) / rate_hz
    pos = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    for axis, amp in enumerate((1.5, 1.5, 0.4)):
        for _ in range(4):
            f = rng.uniform(0.03, 0.25)
            a = amp * rng.uniform(0.3, 1.0) / 4
            ph = rng.uniform(0, 2 * np.pi)
            w = 2 * np.pi * f
            pos[:, axis] += a * np.sin(w * t + ph)
            vel[:, axis] += a * w * np.cos(w * t + ph)
            acc[:, axis] -= a * w * w * np.sin(w * t + ph)
    pos[:, 2] -= 1.5
    yaw = 0.5 * np.sin(2 * np.pi * 0.02 * t) + 0.3 * np.sin(2 * np.pi * 0.07 * t + 1.0)
    # attitude: body z along g - a (thrust opposite), then the yaw
    b3 = np.array([0.0, 0.0, G]) - acc
    thrust = MASS_KG * np.linalg.norm(b3, axis=1)
    b3 /= np.linalg.norm(b3, axis=1, keepdims=True)
    c = np.stack([np.cos(yaw), np.sin(yaw), np.zeros(n)], axis=1)
    b2 = np.cross(b3, c)
    b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
    b1 = np.cross(b2, b3)
    rot = Rotation.from_matrix(np.stack([b1, b2, b3], axis=2))
    q = rot.as_quat(scalar_first=True)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    # body rates from the attitude: omega = vee(R^T dR/dt), by central differences
    dt = 1.0 / rate_hz
    rel = (rot[:-1].inv() * rot[1:]).as_rotvec() / dt
    omega = np.vstack([rel[:1], 0.5 * (rel[1:] + rel[:-1]), rel[-1:]])
    alpha = np.gradient(omega, dt, axis=0)
    # rotors: equal share of the thrust, k_T such that hover is at 1200 rad/s
    k_t = MASS_KG * G / 4 / 1200.0**2
    t_rotor = np.repeat(thrust[:, None] / 4, 4, axis=1) * (
        1 + 0.02 * np.sin(np.outer(t, [1.1, 1.7, 2.3, 2.9]))
    )
    rotor_speed = np.sqrt(t_rotor / k_t)
    v_i = np.sqrt(t_rotor / (2 * RHO * np.pi * ROTOR_RADIUS_M**2))
    induced = np.zeros((n, 4, 3))
    induced[:, 2, 2] = 1.2 * v_i[:, 0]  # A2 in rotor 0's slipstream, 3 cm below the disc
    induced[:, 3, 2] = 1.2 * v_i[:, 1]  # A3 in rotor 1's slipstream
    induced[:, 0, 2] = -0.05 * v_i.mean(axis=1)  # inflow above the rotor plane
    induced[:, 1, 2] = -0.05 * v_i.mean(axis=1)
    power = (t_rotor * v_i).sum(axis=1) / 0.5  # figure of merit 0.5
    voltage = 12.3 - 0.004 * t - 0.02 * power / 11.5
    current = power / voltage
    air_velocity = rot.apply(vel, inverse=True)
    return {
        "t": t,
        "position": pos,
        "velocity": vel,
        "acceleration": acc,
        "q": q,
        "angular_velocity": omega,
        "angular_acceleration": alpha,
        "wind": np.zeros((n, 3)),
        "air_velocity": air_velocity,
        "air_density": np.full(n, RHO),
        "induced_flow": induced,
        "baro_pressure_disturbance": np.zeros(n),
        "motor_command": np.clip(rotor_speed / 2500.0, 0, 1),
        "rotor_speed": rotor_speed,
        "rotor_thrust": t_rotor,
        "rotor_torque": 0.016 * t_rotor,
        "rotor_induced_velocity": v_i,
        "battery_voltage": voltage,
        "battery_current": current,
        "battery_soc": 1.0 - t / 1000.0,
        "height": -pos[:, 2],
        "on_ground": np.zeros(n, dtype=bool),
    }


def physics_time_of_flight(duration_s: float) -> tuple[float | None, str]:
    """Wall time the simulator needs for ``duration_s`` of flight (10 s of hover measured, scaled).

    Uses ``sim.simulator.Simulator`` (``reset`` then ``run(command_fn, duration)``) with the hover
    trim of ``sim.trim`` when they exist; returns ``(None, reason)`` otherwise.
    """
    try:
        from sim.simulator import Simulator  # type: ignore[import-not-found]
    except ImportError:
        return None, "sim.simulator.Simulator not available: ratio to real time instead"
    try:
        sim = Simulator()
        try:
            from sim.trim import hover_speed, hover_trim  # type: ignore[import-not-found]

            command = np.asarray(hover_trim(sim.config), dtype=float)
            sim.reset(seed=0, position_ned=(0.0, 0.0, -1.5), rotor_speed=hover_speed(sim.config))
        except ImportError:
            command = np.full(4, 0.5)
            sim.reset(seed=0, position_ned=(0.0, 0.0, -1.5))
        sim.run(lambda t, s: command, 1.0)  # warm up
        sim.reset(seed=0, position_ned=(0.0, 0.0, -1.5))
        start = time.perf_counter()
        sim.run(lambda t, s: command, 10.0)
        return (
            time.perf_counter() - start
        ) * duration_s / 10.0, "Simulator (hover), 10 s measured and scaled"
    except Exception as exc:  # the simulator is another helper's; report, do not fail
        return None, f"Simulator could not run 10 s ({type(exc).__name__}: {exc}): ratio to real time instead"


def main() -> None:
    t0 = time.perf_counter()
    truth = synthetic_truth()
    t_build = time.perf_counter() - t0
    simulate_sensors({k: v[:2000] for k, v in truth.items()}, seed=0)  # warm up (numba cache, imports)

    t0 = time.perf_counter()
    out = simulate_sensors(truth, seed=0)
    t_bulk = time.perf_counter() - t0

    excerpt_s = 5.0
    n_ex = int(excerpt_s * RATE_HZ)
    suite = SensorSuiteModel(seed=0)
    t0 = time.perf_counter()
    for i in range(n_ex):
        suite.step({k: v[i] for k, v in truth.items()})
    t_stream = (time.perf_counter() - t0) * DURATION_S / excerpt_s

    baseline, note = physics_time_of_flight(DURATION_S)
    if baseline is None:
        baseline, label = DURATION_S, "real time (180 s)"
    else:
        label = f"physics time ({baseline:.2f} s)"
    print(
        f"truth: {truth['t'].size} samples at {RATE_HZ:.0f} Hz, {DURATION_S:.0f} s (built in {t_build:.2f} s)"
    )
    for name, s in out.items():
        print(f"  {name:<10} {len(s):>7} samples at {s.rate_hz:6.1f} Hz")
    print(f"baseline: {label}; {note}")
    print(f"bulk sensor suite:      {t_bulk:7.2f} s  ratio {t_bulk / baseline:.4f}")
    print(f"bulk sensor suite per 1 kHz physics step: {t_bulk / truth['t'].size * 1e6:.2f} us")
    print(f"streaming sensor suite: {t_stream:7.2f} s  ratio {t_stream / baseline:.4f} (5 s excerpt, scaled)")


if __name__ == "__main__":
    main()
