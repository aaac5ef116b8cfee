"""Speed of the simulator step and of the compiled dynamics kernel, against ``mujoco.mj_step``.

In one run, with ``time.perf_counter`` (best of ``--repeats``):

(a) ``Simulator.step`` with every dynamics effect on (BEMT table with inflow, rotor drag, parasitic
    drag, ground effect, downwash and ground flow at the anemometers, Dryden wind, ESC mapping,
    motor lag, battery sag), hovering with the trim command at 2 m: microseconds per step and the
    real-time factor at the physics rate (1 kHz);
(b) the baseline: a bare ``mujoco.mj_step`` loop on the same compiled model, same count, and the
    ratio (a) / (b); and the same loop with MuJoCo's profiler timers off
    (:func:`sim.loop.profiler_timers_off`), as the compiled loop runs and as every floor below is
    measured;
(c) :func:`sim.kernel.step_dynamics` alone (no Python around it but the call) for N = 1 and
    N = 64 vehicles per call, per vehicle-step, with the split of its cost obtained by switching
    parts off (induced flow; the rotor table) in the same run.

(d) a whole 60 s manual flight (``sim.flight.fly``: floor, takeoff, the manual pilot, landing,
    floor) with every dynamics effect and every sensor at the paper's rates, 1 kHz physics, best
    of ``--repeats``: the real-time factor, the ratio to (b) on the same number of steps, and the
    floor of this flight -- ``mj_step`` alone, from compiled code, replaying the flight's recorded
    forces (its floor contacts included) -- with the ratio to it; the sensor suite timed apart;
(e) RotorPy (PyPI ``rotorpy``) flying 60 s at the same physics rate, in its own virtual
    environment (``bench/.venv-rotorpy``, created with pip on first use, or ``$ROTORPY_PYTHON``),
    through ``bench/rotorpy_flight.py``; our flight's real-time factor divided by RotorPy's;
(f) flights per minute of ``aio generate --workers 2`` (8 manual flights of 20 s, a fresh folder,
    the command's start-up included);
(g) the batched mode (:func:`sim.flight.fly_batch`: ``N`` vehicles in one MuJoCo model, the
    effects and the controllers of all of them in one compiled loop): ``N`` manual flights of the
    same length as (d), the aggregate real-time factor (``N`` x flight time / wall time) with and
    without the sensor streams, for each ``--batch`` size; then the same with two processes, one
    batch each (``--workers 2``, the machine's two cores); and the batch model's own floor, a bare
    ``mj_step`` loop with every vehicle held in the air and every vehicle on its feet. Also the
    process's CPU time (user + system, all threads: ``resource.getrusage``) per vehicle-step, and
    the aggregate that cost allows on this machine's cores, ``cores x 1 ms / CPU time per step``;
    and what a vehicle-step costs before any arithmetic of ours, against the CPU time per step that
    1000x aggregate allows: MuJoCo's own step (the floors above, weighted by the flights' share of
    steps on the feet), numpy's normal draws for the noise models (their count per step times
    this machine's cost of one draw) and the first write of the output into fresh memory (the
    flights' bytes per step times this machine's cost per kB).

(d) and (g) fly with every dynamics effect, Dryden wind included, as (a).

Run: ``python bench/bench_sim_speed.py [--steps N] [--repeats R] [--flight-s S] [--batch N ...]
[--no-flight] [--no-rotorpy] [--no-batch]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from sim import kernel
from sim import loop as loop_mod
from sim.simulator import EffectFlags, Simulator, quat_to_matrix
from sim.trim import hover_speed, hover_trim
from sim.vehicle import SimConfig, load_vehicle


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _states(n: int, config: SimConfig, rng: np.random.Generator) -> tuple:
    """``n`` hover-like states near the floor (the flow and ground effect active)."""
    v = config.vehicle
    qpos = np.zeros((n, 7))
    qpos[:, 2] = rng.uniform(0.15, 2.0, n)
    q = np.column_stack([np.ones(n), rng.normal(0.0, 0.05, (n, 3))])
    q /= np.linalg.norm(q, axis=1)[:, None]
    qpos[:, 3:7] = q
    rot = np.ascontiguousarray(quat_to_matrix(q))
    qvel = rng.normal(0.0, 0.5, (n, 6))
    vstate = np.zeros((n, 7))
    vstate[:, 0:4] = hover_speed(config) * rng.uniform(0.95, 1.05, (n, 4))
    vstate[:, 4] = 0.9
    cmd = np.tile(hover_trim(config), (n, 1))
    wind = rng.normal(0.0, 1.0, (n, 3))
    ext = np.zeros((n, 6))
    out = np.zeros((n, kernel.n_columns(v.n_anemometers)))
    xfrc = np.zeros((n, 6))
    return qpos, rot, qvel, vstate, cmd, wind, ext, out, 0, xfrc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="physics steps per timing (default 2000)")
    ap.add_argument("--repeats", type=int, default=5, help="repeats, best kept (default 5)")
    ap.add_argument("--no-flight", action="store_true", help="skip (d) and (f)")
    ap.add_argument("--no-rotorpy", action="store_true", help="skip (e)")
    ap.add_argument("--no-batch", action="store_true", help="skip (g)")
    ap.add_argument(
        "--batch", type=int, nargs="+", default=[16, 64], help="batch sizes for (g) (default 16 64)"
    )
    ap.add_argument("--flight-s", type=float, default=60.0, help="manual plan length of (d), (g) (s)")
    args = ap.parse_args()
    n, reps = args.steps, args.repeats

    vehicle = load_vehicle(overrides={"wind": {"mode": "dryden", "mean": [1.0, 0.0, 0.0]}})
    config = SimConfig.from_effects_spec("all:dynamics", vehicle=vehicle)
    sim = Simulator(config)
    command = hover_trim(config)

    def run_sim() -> float:
        """Seconds for ``n`` steps (the reset, which generates the wind series, is not timed)."""
        sim.reset(0, position_ned=(0.0, 0.0, -2.0), rotor_speed=hover_speed(config))
        t0 = time.perf_counter()
        for _ in range(n):
            sim.step(command)
        return time.perf_counter() - t0

    run_sim()  # compile / warm the caches
    t_sim = min(run_sim() for _ in range(reps))

    model = sim.model
    data = mujoco.MjData(model)

    def run_bare() -> None:
        mujoco.mj_resetData(model, data)
        data.qpos[2] = 2.0
        for _ in range(n):
            mujoco.mj_step(model, data)

    t_bare = _best(run_bare, reps)
    with loop_mod.profiler_timers_off():
        t_bare_quiet = _best(run_bare, reps)

    # the kernel alone
    kp = kernel.kernel_params(vehicle)
    base = kernel.effect_bits(EffectFlags.from_config(config)) | kernel.SOLVE_VOLTAGE
    rng = np.random.default_rng(0)
    dt = config.dt
    results = {}
    for n_veh in (1, 64):
        state = _states(n_veh, config, rng)
        calls = max(n // n_veh, 200) if n_veh > 1 else n
        for label, bits in (
            ("all", base | kernel.WITH_FLOW),
            ("no flow", base),
            ("no flow, rotor loads given", base | kernel.ROTOR_GIVEN),
        ):
            kernel.step_dynamics(*kp, bits, dt, *state)

            def loop(bits=bits, state=state, calls=calls) -> None:
                for _ in range(calls):
                    kernel.step_dynamics(*kp, bits, dt, *state)

            results[(n_veh, label)] = _best(loop, reps) / (calls * n_veh)

    us = 1e6
    step_us, bare_us = t_sim / n * us, t_bare / n * us
    print(
        f"bench_sim_speed: {n} steps, best of {reps}, physics {config.physics_rate_hz:.0f} Hz, "
        "all dynamics effects"
    )
    print(
        f"  (a) Simulator.step          {step_us:8.2f} us/step   "
        f"real-time factor {config.dt / (t_sim / n):8.1f}x"
    )
    print(
        f"  (b) bare mujoco.mj_step     {bare_us:8.2f} us/step   "
        f"real-time factor {config.dt / (t_bare / n):8.1f}x"
    )
    print(
        f"      the same with MuJoCo's profiler timers off (as the compiled loop runs): "
        f"{t_bare_quiet / n * us:5.2f} us/step"
    )
    print(f"      ratio (a) / (b)         {step_us / bare_us:8.2f}")
    print("  (c) kernel step_dynamics alone, per vehicle-step:")
    for n_veh in (1, 64):
        all_us = results[(n_veh, "all")] * us
        no_flow = results[(n_veh, "no flow")] * us
        given = results[(n_veh, "no flow, rotor loads given")] * us
        print(
            f"      N = {n_veh:3d}: {all_us:7.3f} us  (induced flow + baro {all_us - no_flow:6.3f} us, "
            f"rotor table {no_flow - given:6.3f} us, the rest {given:6.3f} us)"
            f"   aggregate real-time factor {dt / (all_us / us):9.0f}x"
        )
    k1 = results[(1, "all")] * us
    print(
        f"      kernel N=1 / mj_step    {k1 / bare_us:8.2f}   "
        f"Python around the kernel: {step_us - bare_us - k1:6.2f} us/step"
    )

    if args.no_flight:
        return
    d = full_flight(config, args.flight_s, reps)
    print(
        f"  (d) {args.flight_s:.0f} s manual plan ({d['duration']:.1f} s floor to floor), every effect "
        f"and sensor: {d['us']:7.2f} us per physics step, real-time factor {d['rtf']:6.1f}x, "
        f"ratio to bare mj_step {d['us'] / bare_us:6.1f}"
    )
    print(
        f"      bare mj_step replaying this flight's forces (its contacts included, no Python, "
        "profiler timers off as in the loop): "
        f"{d['replay_us']:5.2f} us/step, real-time factor {1e3 / d['replay_us'] * config.dt * 1e3:6.1f}x; "
        f"ratio (d) / replay {d['us'] / d['replay_us']:5.2f}"
    )
    print(
        f"      the sensor streams alone (bulk suite, timed apart): {d['sensor_us']:5.2f} us/step; "
        "fly() produces them in a worker thread while the loop flies"
    )
    flight_rtf = d["rtf"]
    if not args.no_rotorpy:
        rp = rotorpy_flight(60.0, config.physics_rate_hz)
        if rp is None:
            print("  (e) RotorPy: not available (could not create its environment)")
        else:
            rp_rtf = rp["duration_s"] / rp["wall_s"]
            print(
                f"  (e) RotorPy 60 s at {rp['rate_hz']:.0f} Hz: real-time factor {rp_rtf:6.2f}x; "
                f"ours / RotorPy {flight_rtf / rp_rtf:6.1f}"
            )
    per_min = generate_rate()
    print(f"  (f) aio generate --workers 2: {per_min:5.2f} flights per minute (manual, 20 s plan each)")
    per_min_16 = generate_rate(flights=16)
    per_min_b = generate_rate(flights=16, batch=8)
    print(
        f"      16 flights: {per_min_16:5.2f} flights per minute one by one, {per_min_b:5.2f} with "
        f"--batch 8 (ratio {per_min_b / per_min_16:5.2f})"
    )
    if args.no_batch:
        return
    for size in args.batch:
        floor = batch_floor(config, size, n)
        print(
            f"  (g) batch of {size:3d}, bare mj_step of its model (no effects, no control): "
            f"{floor['air']:5.2f} us per vehicle-step in the air ({1e3 / floor['air']:6.0f}x), "
            f"{floor['ground']:5.2f} on the feet ({1e3 / floor['ground']:6.0f}x)"
        )
        g = batch_flights(config, size, args.flight_s)
        print(
            f"  (g) batch of {size:3d} in one model: aggregate real-time factor {g['rtf']:7.1f}x with "
            f"sensors, {g['rtf_no_sensors']:7.1f}x without ({g['us_no_sensors']:5.2f} us per "
            f"vehicle-step), ratio to (d) {g['rtf'] / flight_rtf:5.1f}"
        )
        cores = os.cpu_count() or 1
        print(
            f"      CPU time (all threads) per vehicle-step: {g['cpu_us']:5.2f} us with sensors, "
            f"{g['cpu_us_no_sensors']:5.2f} without; at that cost this machine's {cores} cores allow at "
            f"most {cores * 1e3 / g['cpu_us']:6.1f}x / {cores * 1e3 / g['cpu_us_no_sensors']:6.1f}x "
            f"aggregate (1000x needs {cores * 1e3 / 1000:4.2f} us)"
        )
        mj = floor["air"] * (1.0 - g["ground_fraction"]) + floor["ground"] * g["ground_fraction"]
        draws = normals_per_step(config)
        fixed = fixed_costs()
        noise = draws * fixed["ns_normal"] * 1e-3
        first = g["bytes_per_step"] / 1024 * fixed["ns_per_kb"] * 1e-3
        print(
            f"      per vehicle-step before any arithmetic of ours (measured in this run): "
            f"MuJoCo's step {mj:4.2f} us ({100 * g['ground_fraction']:4.1f} % of the steps on the feet), "
            f"the noise draws {noise:4.2f} us ({draws:4.1f} normals at {fixed['ns_normal']:4.1f} ns), "
            f"the first write of the output {first:4.2f} us ({g['bytes_per_step']:5.0f} bytes at "
            f"{fixed['ns_per_kb']:5.0f} ns/kB): {mj + noise + first:4.2f} us together, of the "
            f"{cores * 1e3 / 1000:4.2f} us that 1000x aggregate allows"
        )
    size = args.batch[-1]
    two = two_processes(size, args.flight_s)
    print(
        f"      two processes, a batch of {size} each: aggregate real-time factor {two['rtf']:7.1f}x "
        f"with sensors, {two['rtf_no_sensors']:7.1f}x without"
    )


def _scripts(n: int, plan_s: float, first_seed: int = 0) -> list:
    from sim.pilots import FlightScript, ManualPilot

    return [FlightScript(ManualPilot(first_seed + i, duration=plan_s)) for i in range(n)]


def full_flight(config: SimConfig, plan_s: float, repeats: int = 1) -> dict:
    """One manual flight through ``sim.flight.fly`` (after a warm-up), best of ``repeats``: its
    real-time factor, cost per physics step, the part of it spent producing the sensor streams
    (timed again alone), and the floor: ``mj_step`` alone, called from compiled code through the
    same C entry point as the loop, with the flight's recorded forces applied step by step."""
    from flightlog import Flight
    from sim.flight import fly
    from sim.sensors import SensorSuiteParams, simulate_sensors

    fly(_scripts(1, 1.0, 1)[0], config=config, seed=1)  # compile and warm up
    script = _scripts(1, plan_s)[0]
    wall = float("inf")
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        flight = fly(script, config=config, seed=0)
        wall = min(wall, time.perf_counter() - t0)
    steps = len(flight["truth"])
    truth_only = Flight([flight["truth"]], flight.metadata)
    t_sens = float("inf")
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        simulate_sensors(truth_only, SensorSuiteParams(), seed=0)
        t_sens = min(t_sens, time.perf_counter() - t0)
    return {
        "duration": flight.duration,
        "rtf": flight.duration / wall,
        "us": wall / steps * 1e6,
        "sensor_us": t_sens / steps * 1e6,
        "replay_us": _replay_floor(config, script, 0, flight["truth"], repeats) * 1e6,
    }


def _replay_floor(config: SimConfig, script, seed: int, truth, repeats: int) -> float:
    """Seconds per step of ``mj_step`` alone over a flight: the flight is re-run once through the
    simulator from its start with its seed and commands (the same physics, so the same states;
    checked), its ``xfrc_applied`` rows are kept, then MuJoCo is stepped from the same start with
    those forces and nothing else."""
    from numba import njit

    from sim import loop
    from sim.flight import flight_seeds

    start = np.asarray(script.plan.start, dtype=float)
    start_state = {
        "seed": flight_seeds(seed)[0],
        "position_ned": (start[0], start[1], -config.vehicle.gear_height),
        "yaw": float(script.plan.sample(0.0).yaw[0]),
    }
    sim = Simulator(config)
    sim.reset(**start_state)
    sim.advance(np.ascontiguousarray(truth["motor_command"]))
    if not np.array_equal(sim.truth_arrays()["position"], truth["position"]):
        raise RuntimeError("replay: the re-run did not reproduce the flight")
    xfrc = np.ascontiguousarray(sim._record.view()["xfrc"])  # noqa: SLF001 - the applied wrench per step

    @njit(cache=False)
    def replay(fn_step, m_addr, d_addr, xrow, forces):  # pragma: no cover - compiled
        for k in range(forces.shape[0]):
            for c in range(6):
                xrow[c] = forces[k, c]
            loop._call_pp(fn_step, m_addr, d_addr)  # noqa: SLF001

    best = float("inf")
    for _ in range(max(repeats, 1) + 1):  # the first call compiles
        sim.reset(**start_state)
        d = sim.data
        with loop.profiler_timers_off():
            t0 = time.perf_counter()
            replay(loop.mujoco_function("mj_step"), sim.model._address, d._address, sim._xfrc_rows[0], xfrc)  # noqa: SLF001
            best = min(best, time.perf_counter() - t0)
    return best / xfrc.shape[0]


def batch_flights(config: SimConfig, size: int, plan_s: float, first_seed: int = 0) -> dict:
    """``size`` manual flights through ``sim.flight.fly_batch``, with and without the sensors."""
    from sim.flight import fly_batch

    fly_batch(_scripts(2, 1.0, 1), config=config, seeds=[1, 2])  # compile and warm up
    scripts = _scripts(size, plan_s, first_seed)
    seeds = list(range(first_seed, first_seed + size))
    t0, c0 = time.perf_counter(), _cpu_s()
    flights = fly_batch(scripts, config=config, seeds=seeds, with_sensors=False)
    wall_ns, cpu_ns = time.perf_counter() - t0, _cpu_s() - c0
    total = sum(f.duration for f in flights)
    steps = sum(len(f["truth"]) for f in flights)
    del flights
    t0, c0 = time.perf_counter(), _cpu_s()
    flights = fly_batch(scripts, config=config, seeds=seeds)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    on_ground = sum(int(np.count_nonzero(f["truth"]["on_ground"])) for f in flights)
    out_bytes = sum(
        st.t.nbytes + sum(v.nbytes for v in st.fields.values()) for f in flights for st in f.streams.values()
    )
    del flights
    return {
        "ground_fraction": on_ground / steps,
        "bytes_per_step": out_bytes / steps,
        "rtf": total / wall,
        "rtf_no_sensors": total / wall_ns,
        "us_no_sensors": wall_ns / steps * 1e6,
        "cpu_us": cpu / steps * 1e6,
        "cpu_us_no_sensors": cpu_ns / steps * 1e6,
        "flight_s": total,
    }


def normals_per_step(config: SimConfig) -> float:
    """Normal draws per physics step of one flight: the sensor models' (their internal and output
    clocks) and the controller's estimate errors (counted on a block of steps)."""
    from sim.estimates import ControllerInputs, EstimatorParams
    from sim.sensors import SensorSuiteModel, SensorSuiteParams

    suite = SensorSuiteModel(SensorSuiteParams(), seed=0)
    per_s = sum(
        m.clock.rate_hz * (m.m * m.n_internal_noise + m.n_output_noise) for m in suite.models.values()
    )
    inputs = ControllerInputs(EstimatorParams(), config.dt, 0)

    class Counting:  # the estimates' generator, counting what it draws
        def __init__(self, rng: np.random.Generator) -> None:
            self.rng, self.drawn = rng, 0

        def standard_normal(self, size=None):
            self.drawn += int(np.prod(size)) if size is not None else 1
            return self.rng.standard_normal(size)

    inputs.rng = counting = Counting(inputs.rng)
    steps = 4 * inputs.BLOCK
    inputs.errors(steps)
    return per_s * config.dt + counting.drawn / steps


def fixed_costs(repeats: int = 3) -> dict:
    """This machine's cost of one normal draw (numpy's default generator, in bulk) and of the first
    write of fresh memory (a 64 MB array, newly mapped each time), best of ``repeats``."""
    rng = np.random.default_rng(0)
    n = 2_000_000
    ns_normal = _best(lambda: rng.standard_normal(n), repeats) / n * 1e9
    size = 64 << 20

    def first_write() -> None:
        np.empty(size // 8).fill(1.0)

    ns_per_kb = _best(first_write, repeats) / size * 1e9 * 1024
    return {"ns_normal": ns_normal, "ns_per_kb": ns_per_kb}


def _cpu_s() -> float:
    """CPU time of this process so far (user + system, every thread), s."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def batch_floor(config: SimConfig, size: int, steps: int) -> dict:
    """Microseconds per vehicle-step of a bare ``mujoco.mj_step`` loop on the batch model: every
    vehicle held in the air (gravity off, no contact) and every vehicle resting on its feet
    (MuJoCo's profiler timers off, as in the compiled loop)."""
    from sim.batch import BatchSimulator

    batch = BatchSimulator(config, size)
    m, d = batch.model, batch.data
    out = {}
    for label in ("air", "ground"):
        batch.reset(list(range(size)))
        g = m.opt.gravity.copy()
        if label == "air":
            batch._qpos[:, 2] = 2.0  # noqa: SLF001 - the batch's qpos rows
            m.opt.gravity[:] = 0.0
        for _ in range(50):
            mujoco.mj_step(m, d)
        calls = max(steps // size, 100)

        def run(calls=calls) -> None:
            for _ in range(calls):
                mujoco.mj_step(m, d)

        with loop_mod.profiler_timers_off():
            out[label] = _best(run, 3) / (calls * size) * 1e6
        m.opt.gravity[:] = g
    return out


def _batch_worker(args: tuple) -> dict:
    size, plan_s, first_seed = args
    vehicle = load_vehicle(overrides={"wind": {"mode": "dryden", "mean": [1.0, 0.0, 0.0]}})
    config = SimConfig.from_effects_spec("all:dynamics", vehicle=vehicle)
    return batch_flights(config, size, plan_s, first_seed)


def two_processes(size: int, plan_s: float) -> dict:
    """Two processes running :func:`batch_flights` at once (different seeds): the aggregate rate,
    taken as the sum of the two processes' rates (they run concurrently for the same time)."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(2) as pool:
        res = list(pool.map(_batch_worker, [(size, plan_s, 0), (size, plan_s, 10_000)]))
    return {
        "rtf": sum(r["rtf"] for r in res),
        "rtf_no_sensors": sum(r["rtf_no_sensors"] for r in res),
    }


def _rotorpy_python() -> str | None:
    env = os.environ.get("ROTORPY_PYTHON")
    if env:
        return env
    venv = Path(__file__).resolve().parent / ".venv-rotorpy"
    py = venv / "bin" / "python"
    if not py.exists():
        print("      creating bench/.venv-rotorpy with rotorpy (once)...", flush=True)
        try:
            subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
            subprocess.run([str(py), "-m", "pip", "install", "-q", "rotorpy"], check=True)
        except (OSError, subprocess.CalledProcessError):
            return None
    return str(py)


def rotorpy_flight(duration: float, rate_hz: float) -> dict | None:
    py = _rotorpy_python()
    if py is None:
        return None
    script = Path(__file__).resolve().parent / "rotorpy_flight.py"
    out = subprocess.run(
        [py, str(script), str(duration), str(rate_hz)],
        capture_output=True,
        text=True,
        cwd=tempfile.gettempdir(),
    )
    if out.returncode != 0:
        print(out.stderr[-2000:], file=sys.stderr)
        return None
    return json.loads(out.stdout.strip().splitlines()[-1])


def generate_rate(flights: int = 8, duration: float = 20.0, batch: int = 1) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable,
            "-m",
            "eval.cli",
            "generate",
            "--out",
            str(Path(tmp) / "ds"),
            "--flights",
            str(flights),
            "--duration",
            str(duration),
            "--workers",
            "2",
            "--batch",
            str(batch),
            "--no-progress",
        ]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
    return flights / (wall / 60.0)


if __name__ == "__main__":
    main()
