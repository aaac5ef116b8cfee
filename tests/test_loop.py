"""The compiled flight loop (sim.loop) and the batch of vehicles in one model (sim.batch).

The loop must be the simulator's physics, not an approximation of it: with given commands it
reproduces ``Simulator.step`` bit for bit; flown by the controller it reproduces the environment's
per-step Python path bit for bit; a batch of vehicles follows the single-vehicle physics to
rounding, and its vehicles never touch each other.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import pytest

from flightlog.errors import ValidationError
from sim import loop
from sim.batch import BatchSimulator, batch_model_xml
from sim.simulator import Simulator
from sim.trim import hover_trim
from sim.vehicle import SimConfig


def _commands(config: SimConfig, n: int, seed: int = 1) -> np.ndarray:
    """Noisy commands around the trim, ramping up: on the floor, lift-off, a climb (~2 m)."""
    rng = np.random.default_rng(seed)
    trim = hover_trim(config)
    ramp = np.linspace(-0.3, 0.15, n)[:, None]
    return np.clip(trim + 0.05 * rng.standard_normal((n, 4)) + ramp, 0.0, 1.0)


def _wind_config() -> SimConfig:
    cfg = SimConfig.from_effects_spec("+wind")
    v = cfg.vehicle
    wind = dataclasses.replace(v.wind, mode="dryden", mean=(1.0, 0.5, 0.0))
    return dataclasses.replace(cfg, vehicle=dataclasses.replace(v, wind=wind))


@pytest.mark.parametrize("config", [SimConfig(), _wind_config()], ids=["still-air", "dryden-wind"])
def test_advance_is_step_bit_for_bit(config):
    """advance(commands) in two compiled calls == one Simulator.step per command, every truth field,
    including the contact flag across lift-off (geometric in the loop, MuJoCo's ncon in step)."""
    cmds = _commands(config, 2500)
    a = Simulator(config)
    a.reset(seed=3)
    for c in cmds:
        a.step(c)
    b = Simulator(config)
    b.reset(seed=3)
    b.advance(cmds[:700])
    b.advance(cmds[700:])
    ta, tb = a.truth_arrays(), b.truth_arrays()
    assert 0 < ta["on_ground"].sum() < len(cmds), "the run must cover floor and flight"
    assert ta["height"].max() > 0.5
    # the loop fills the induced flow in after the steps (sim.loop.fill_flow): it must be there
    assert np.abs(tb["induced_flow"]).max() > 0.5 and np.abs(tb["baro_pressure_disturbance"]).max() > 0.0
    if config.vehicle.wind.mode != "off":
        assert np.abs(ta["wind"]).max() > 0.5
    for k in ta:
        np.testing.assert_array_equal(ta[k], tb[k], err_msg=k)
    assert a.n_rotor_clamped == b.n_rotor_clamped
    assert a.time == b.time and a.n_recorded == b.n_recorded


def test_advance_refuses_a_non_finite_command_and_keeps_the_steps_before():
    sim = Simulator(SimConfig())
    sim.reset(seed=0)
    cmds = np.full((10, 4), 0.2)
    cmds[6, 2] = np.nan
    with pytest.raises(ValidationError, match="command 6 is not finite"):
        sim.advance(cmds)
    assert sim.n_recorded == 6
    assert np.isfinite(sim.truth_arrays()["position"]).all()
    with pytest.raises(ValidationError, match=r"\(n, 4\)"):
        sim.advance(np.zeros((3, 5)))


def test_mujoco_functions_are_found():
    assert loop.mujoco_function("mj_step") != 0
    assert loop.mujoco_function("mju_quat2Mat") != loop.mujoco_function("mj_step")
    with pytest.raises(ValidationError, match="no function"):
        loop.mujoco_function("mj_no_such_function")


def _run_batch(batch: BatchSimulator, commands: np.ndarray) -> None:
    physics = batch.loop_physics(commands.shape[0])
    r = loop.run_commands(physics, batch._step_index, np.ascontiguousarray(commands))
    assert r >= 0
    batch._advanced(commands.shape[0], r)


def test_batch_vehicles_follow_the_single_vehicle_physics():
    """Each vehicle of a batch, with its own commands, matches a single simulator to rounding."""
    cfg = SimConfig()
    n_steps, n = 2000, 3
    cmds = np.stack([_commands(cfg, n_steps, seed=s) for s in range(n)], axis=1)  # (steps, n, 4)
    batch = BatchSimulator(cfg, n)
    batch.reset(seeds=[5, 6, 7], positions_ned=[[0, 0, -0.08], [1.0, -2.0, -0.08], [0, 0, -0.08]])
    _run_batch(batch, cmds)
    for i in range(n):
        single = Simulator(cfg)
        pos0 = [[0, 0, -0.08], [1.0, -2.0, -0.08], [0, 0, -0.08]][i]
        single.reset(seed=[5, 6, 7][i], position_ned=pos0)
        single.advance(cmds[:, i, :])
        ts, tb = single.truth_arrays(), batch.truth_arrays(i)
        assert ts["height"].max() > 0.3
        np.testing.assert_allclose(tb["position"], ts["position"], atol=1e-9)
        np.testing.assert_allclose(tb["q"], ts["q"], atol=1e-9)
        np.testing.assert_allclose(tb["rotor_speed"], ts["rotor_speed"], rtol=1e-9)
        np.testing.assert_array_equal(tb["on_ground"], ts["on_ground"])
    # different commands gave different flights: the rows are not shared
    assert np.abs(batch.truth_arrays(0)["position"] - batch.truth_arrays(1)["position"]).max() > 1e-3


def test_batch_windowed_record_gives_the_same_truth():
    """The windowed record (two windows, rotated and absorbed stretch by stretch, as fly_batch
    runs it, the vehicles absorbed together or each in its own thread) gives every truth field
    bit for bit as one record holding the whole flight."""
    cfg = SimConfig()
    n_steps, n = 1700, 2
    cmds = np.stack([_commands(cfg, n_steps, seed=s) for s in (3, 4)], axis=1)
    whole = BatchSimulator(cfg, n)
    whole.reset(seeds=[5, 6])
    _run_batch(whole, cmds)
    win = BatchSimulator(cfg, n)
    win.reset(seeds=[5, 6], capacity_s=n_steps * cfg.dt, window_s=0.4)
    k = 0
    for s, m in enumerate((300, 100, 400, 250, 400, 250)):  # stretches of different lengths
        _run_batch(win, cmds[k : k + m])
        handed = win.rotate()
        if s % 2:  # as fly_batch does: each vehicle absorbed on its own, in parallel threads
            with ThreadPoolExecutor(max_workers=2) as pool:
                list(pool.map(win.absorb, [handed] * n, [[j] for j in range(n)]))
        else:
            win.absorb(handed)
        k += m
        # a vehicle's stretch is absorbed once only
        with pytest.raises(ValidationError, match="vehicle 1: steps from"):
            win.absorb(handed, [1])
    assert k == n_steps and win.n_recorded == n_steps
    for i in range(n):
        a, b = whole.truth_arrays(i), win.truth_arrays(i)
        assert a["height"].max() > 0.3 and set(a) == set(b)
        for key in a:
            np.testing.assert_array_equal(b[key], a[key], err_msg=key)
        part = win.truth_arrays(i, 900, 500)
        np.testing.assert_array_equal(part["position"], a["position"][500:900])
        np.testing.assert_array_equal(part["t"], a["t"][500:900])
    # a stretch longer than the free rows of the window is refused before anything runs
    with pytest.raises(ValidationError, match="rotate"):
        win.reset(seeds=[5, 6], capacity_s=1.0, window_s=0.4)
        win.loop_physics(401)
    with pytest.raises(ValidationError, match="windowed"):
        win.complete_flow()
    with pytest.raises(ValidationError, match="steps from"):
        handed = win.rotate()
        win.absorb((handed[0], handed[1] + 1, handed[2]))


def test_batch_feet_collide_with_the_floor_only():
    """Two vehicles stacked at the same place (spacing 0): only the 8 foot-floor contacts exist."""
    m = mujoco.MjModel.from_xml_string(batch_model_xml(2, spacing=0.0))
    d = mujoco.MjData(m)
    d.qpos[2::7] -= 1e-4  # both resting on their feet, 0.1 mm into the floor
    mujoco.mj_forward(m, d)
    assert d.ncon == 8
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    for c in d.contact[: d.ncon]:
        assert floor in (c.geom1, c.geom2)
    # only physics: no visual geoms, one free joint and four feet per vehicle
    assert m.nbody == 3 and m.njnt == 2 and m.ngeom == 1 + 8


def test_batch_rejects_bad_input():
    with pytest.raises(ValidationError, match="at least one vehicle"):
        batch_model_xml(0)
    batch = BatchSimulator(SimConfig(), 2)
    with pytest.raises(ValidationError, match="reset"):
        batch.loop_physics(1)
    with pytest.raises(ValidationError, match="needs 2 seeds"):
        batch.reset(seeds=[1, 2, 3])
    batch.reset(seeds=[1, 2])
    with pytest.raises(ValidationError, match="out of range"):
        batch.truth_arrays(2)


def _env_flight(compiled: bool, action_mode: str = "position", steps: int = 220):
    from sim.env import QuadrotorEnv

    env = QuadrotorEnv(action_mode=action_mode, step_hz=20.0, stream_sensors=False, land_at=7.0)
    env._compiled = compiled  # the per-step Python path is the reference
    env.reset(seed=11)
    rng = np.random.default_rng(2)
    for k in range(steps):
        if action_mode == "position":
            a = np.array([0.3 * np.sin(0.1 * k), 0.2, -1.0, 0.1, 0.0])
        else:
            a = np.clip(0.5 + 0.02 * rng.standard_normal(4), 0, 1)
        env.step(a)
    return env


@pytest.mark.parametrize("action_mode", ["position", "motors"])
def test_compiled_env_equals_the_per_step_python_path(action_mode):
    """The environment flown by the compiled loop == the per-step Python path (PX4Controller.step,
    ControllerInputs, Simulator.step) bit for bit: arming, takeoff, the setpoints, landing at
    land_at; the truth, the controller modes and the final controller state."""
    a = _env_flight(False, action_mode)
    b = _env_flight(True, action_mode)
    ta, tb = a.sim.truth_arrays(), b.sim.truth_arrays()
    for k in ta:
        np.testing.assert_array_equal(ta[k], tb[k], err_msg=k)
    if action_mode == "position":
        ma, mb = np.concatenate(a._modes), np.concatenate(b._modes)
        np.testing.assert_array_equal(ma, mb)
        assert {1, 2, 3, 4} <= set(ma.tolist()), "idle, takeoff, flight and landing must all occur"
        np.testing.assert_array_equal(a.controller.state, b.controller.state)
        np.testing.assert_array_equal(a.inputs.state, b.inputs.state)
        assert ta["height"].max() > 0.5


def test_fly_batch_matches_fly():
    """Three flights flown together in one model agree with the same flights flown alone (the
    seeds, schedule and setpoints are the same; only rounding separates the physics)."""
    from sim.flight import fly, fly_batch
    from sim.pilots import FlightScript, Hover, ManualPilot

    scripts = [
        FlightScript(ManualPilot(4, duration=4.0)),
        FlightScript(Hover(start=(1.0, -0.5, -1.2), duration=3.0)),
        FlightScript(ManualPilot(5, duration=5.0)),
    ]
    seeds = [40, 41, 42]
    together = fly_batch(scripts, seeds=seeds)
    for script, seed, fb in zip(scripts, seeds, together, strict=True):
        fa = fly(script, seed=seed)
        ta, tb = fa["truth"], fb["truth"]
        assert len(ta) == len(tb) == int(np.ceil(script.total_duration / 1e-3 - 1e-9))
        n = len(ta)
        assert ta["height"].max() > 0.8
        np.testing.assert_allclose(tb["position"][:n], ta["position"][:n], atol=1e-6)
        np.testing.assert_array_equal(fb["fc_mode"]["mode"][:n], fa["fc_mode"]["mode"][:n])
        assert set(fb.streams) == set(fa.streams)
        assert fb.metadata["seed"] == seed and fb.metadata["batch"]["size"] == 3
        np.testing.assert_allclose(fb["imu"]["accel"][:100], fa["imu"]["accel"][:100], atol=1e-6)


def test_fly_batch_sensors_while_flying_equal_bulk():
    """fly_batch feeds each vehicle's streaming suite in a worker thread while the loop flies
    (flights of different lengths, several stretches each); every stream equals the bulk suite."""
    from sim.flight import SENSOR_CHUNK_S, fly_batch
    from sim.pilots import FlightScript, ManualPilot

    scripts = [FlightScript(ManualPilot(7, duration=2.0)), FlightScript(ManualPilot(8, duration=6.0))]
    assert scripts[0].total_duration > 2 * SENSOR_CHUNK_S
    a = fly_batch(scripts, seeds=[3, 4])
    b = fly_batch(scripts, seeds=[3, 4], overlap_sensors=False)
    for fa, fb in zip(a, b, strict=True):
        assert set(fa.streams) == set(fb.streams) and len(fa.streams) >= 10
        for name in fa.streams:
            for field in fa[name].fields:
                np.testing.assert_array_equal(fa[name][field], fb[name][field], err_msg=f"{name}.{field}")
    assert len(a[0]["truth"]) < len(a[1]["truth"])


def test_fly_produces_the_bulk_sensor_streams_while_flying():
    """fly() feeds the streaming sensor suite stretch by stretch in a worker thread during the
    flight; every stream equals the bulk suite run afterwards on the same truth and seed."""
    from flightlog import Flight
    from sim.flight import flight_seeds, fly
    from sim.pilots import FlightScript, ManualPilot
    from sim.sensors import SensorSuiteParams, simulate_sensors

    f = fly(FlightScript(ManualPilot(6, duration=3.0)), seed=9)
    bulk = simulate_sensors(Flight([f["truth"]], f.metadata), SensorSuiteParams(), seed=flight_seeds(9)[1])
    assert len(bulk) >= 8
    g = fly(FlightScript(ManualPilot(6, duration=3.0)), seed=9, overlap_sensors=False)
    assert set(g.streams) == set(f.streams)
    np.testing.assert_array_equal(g["anemometer"]["flow"], f["anemometer"]["flow"])
    for name, stream in bulk.items():
        assert name in f.streams
        np.testing.assert_array_equal(f[name].t, stream.t, err_msg=name)
        for key, values in stream.fields.items():
            np.testing.assert_array_equal(f[name][key], values, err_msg=f"{name}.{key}")


def test_setpoint_table_and_batch_inputs_are_checked():
    from sim.env import QuadrotorEnv
    from sim.flight import fly_batch
    from sim.pilots import FlightScript, Hover

    env = QuadrotorEnv(action_mode="position", stream_sensors=False)
    with pytest.raises(ValueError, match=r"\(n, 11\)"):
        env.set_setpoint_table(0.0, 0.01, np.zeros((5, 10)))
    with pytest.raises(ValueError, match="dt > 0"):
        env.set_setpoint_table(0.0, 0.0, np.zeros((5, 11)))
    with pytest.raises(ValueError, match="no scripts"):
        fly_batch([])
    with pytest.raises(ValueError, match="2 seeds"):
        fly_batch([FlightScript(Hover(duration=1.0))], seeds=[1, 2])


def _q_ned_frd_rows(q: np.ndarray) -> np.ndarray:
    """The closed-form FLU/ENU -> FRD/NED attitude of every row of ``q`` in numpy (w >= 0)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    out = np.column_stack([-(w + z), -(x + y), y - x, z - w])
    out *= np.where(out[:, 0] >= 0.0, np.sqrt(0.5), -np.sqrt(0.5))[:, None]
    return out


def test_truth_from_record_is_the_frame_conversions():
    """The one-pass compiled truth conversion equals the flightlog.frames conversions of the
    recorded columns, bit for bit (the attitude to rounding against the scipy-based one), for
    the whole record and for a tail."""
    from flightlog.frames import frd_from_flu, ned_from_enu, q_ned_frd_from_q_enu_flu
    from sim.simulator import truth_from_record

    config = SimConfig()
    sim = Simulator(config)
    sim.reset(seed=5, yaw=0.7)
    sim.advance(_commands(config, 1800, seed=4))
    sim._complete_flow(sim.n_recorded)  # noqa: SLF001 - the record as the loop leaves it
    rec = sim._record  # noqa: SLF001
    for start, stop in ((0, None), (1234, 1500), (7, 7)):
        got = truth_from_record(rec, start, sim.dt, 1.2, stop)
        r = {k: v[start : rec.n if stop is None else stop] for k, v in rec.buf.items()}
        want = {
            "position": ned_from_enu(r["qpos"][:, :3]),
            "velocity": ned_from_enu(r["qvel"][:, :3]),
            "acceleration": ned_from_enu(r["qacc"][:, :3]),
            "angular_velocity": frd_from_flu(r["qvel"][:, 3:]),
            "angular_acceleration": frd_from_flu(r["qacc"][:, 3:]),
            "wind": ned_from_enu(r["wind"]),
            "air_velocity": frd_from_flu(r["air"]),
            "induced_flow": frd_from_flu(r["flow"]),
            "motor_command": r["command"],
            "rotor_speed": r["rotor_speed"],
            "rotor_thrust": r["thrust"],
            "rotor_torque": r["torque"],
            "rotor_induced_velocity": r["v_ind"],
            "baro_pressure_disturbance": r["baro"],
            "battery_voltage": r["voltage"],
            "battery_current": r["current"],
            "battery_soc": r["soc"],
            "height": r["qpos"][:, 2],
            "on_ground": r["on_ground"] > 0.5,
        }
        n = len(r["qpos"])
        assert len(got["t"]) == n
        np.testing.assert_array_equal(got["t"], np.arange(start, start + n) * sim.dt)
        for k, v in want.items():
            assert got[k].dtype == v.dtype and got[k].shape == v.shape, k
            np.testing.assert_array_equal(got[k], v, err_msg=k)
        np.testing.assert_array_equal(got["q"], _q_ned_frd_rows(r["qpos"][:, 3:7]))
        np.testing.assert_allclose(got["q"], q_ned_frd_from_q_enu_flu(r["qpos"][:, 3:7]), rtol=0, atol=1e-14)
        assert np.all(got["q"][:, 0] >= 0.0)
        assert np.all(got["air_density"] == 1.2)
    assert truth_from_record(rec, 0, sim.dt, 1.2)["on_ground"].any()
