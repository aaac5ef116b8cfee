"""Whole flights (floor -> air -> floor), dataset generation and the gymnasium environment."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from eval.cli import main
from flightlog.dataset import Dataset
from flightlog.errors import FormatError, ValidationError
from sim.dataset import GenerateConfig, generate
from sim.flight import fly
from sim.pilots import FlightScript, Hover

RATES = {
    "imu": 400,
    "mag": 400,
    "baro": 200,
    "anemometer": 500,
    "esc": 800,
    "battery": 100,
    "attitude": 400,
    "mocap": 120,
}


def short_script(height: float = 0.6, duration: float = 1.0) -> FlightScript:
    return FlightScript(
        Hover(start=(0.0, 0.0, -height), duration=duration), ground_before=2.0, arm_at=0.5, ground_after=1.0
    )


@pytest.fixture(scope="module")
def short_flight():
    return fly(short_script(), seed=7)


def test_flight_has_every_stream_at_its_rate(short_flight):
    f = short_flight
    for name, rate in RATES.items():
        s = f[name]
        assert np.allclose(np.diff(s.t), 1.0 / rate, atol=1e-9), name
    assert np.allclose(np.diff(f["truth"].t), 1e-3)
    meta = f.metadata
    assert meta["source"] == "sim" and "effects" in meta and "sensors" in meta and meta["seed"] == 7
    assert meta["script"]["plan"] == "Hover"


def test_flight_lifetime_floor_air_floor(short_flight):
    tr = short_flight["truth"]
    on = tr["on_ground"]
    height = -tr["position"][:, 2]
    t = tr.t
    # on the floor at both ends, in the air in between, reaching the plan's height
    assert on[t < 1.0].all() and on[t > t[-1] - 0.5].all()
    assert not on[np.abs(t - short_flight.metadata["script"]["plan_start_s"]) < 0.5].any()
    assert height.max() == pytest.approx(0.6, abs=0.1)
    # one takeoff and one touchdown in the contact flag
    edges = np.flatnonzero(np.diff(on.astype(int)))
    assert len(edges) >= 2 and on[edges[0]] and not on[edges[0] + 1] and on[edges[-1] + 1]
    # the controller's land detector: landed -> in air -> landed
    landed = short_flight["land_detected"]["landed"]
    changes = np.flatnonzero(np.diff(landed.astype(int)))
    assert landed[0] and landed[-1] and len(changes) == 2
    # motors: disarmed (0) on the floor at the very start and at the very end
    esc = short_flight["esc"]["command"]
    assert np.all(esc[:10] == 0.0) and np.all(esc[-10:] == 0.0)
    # the vehicle stays near its take-off point (hover plan)
    assert np.abs(tr["position"][:, :2]).max() < 0.3


def test_truth_carries_the_sensor_biases(short_flight):
    """DESIGN.md's truth stream has the sensor biases: the flight's truth holds every field of
    SENSOR_TRUTH_FIELDS, equal to the bulk suite's on the same truth and seed, and the gyro bias
    in it explains the gyro's offset while the vehicle rests disarmed."""
    from flightlog import Flight, Stream
    from sim.flight import flight_seeds
    from sim.sensors import SENSOR_TRUTH_FIELDS, SensorSuiteParams, simulate_sensors
    from sim.truth import TRUTH_FIELDS

    tr = short_flight["truth"]
    assert set(tr.fields) == set(TRUTH_FIELDS) | set(SENSOR_TRUTH_FIELDS)
    physics = Flight(
        [Stream("truth", tr.t, {k: tr[k] for k in TRUTH_FIELDS}, {k: tr.specs[k] for k in TRUTH_FIELDS})],
        short_flight.metadata,
    )
    bulk = simulate_sensors(physics, SensorSuiteParams(), seed=flight_seeds(7)[1])
    for name, (spec, _) in SENSOR_TRUTH_FIELDS.items():
        assert tr.specs[name] == spec
        np.testing.assert_array_equal(tr[name], bulk.sensor_truth[name], err_msg=name)
    imu = short_flight["imu"]
    rest = imu.t < 0.45  # disarmed until 0.5 s: no rotation, no vibration
    assert rest.sum() > 150
    gyro = imu["gyro"][rest]
    bias = np.stack([np.interp(imu.t[rest], tr.t, tr["imu_gyro_bias"][:, k]) for k in range(3)], axis=1)
    offset = gyro.mean(axis=0)
    noise = np.linalg.norm(gyro.std(axis=0)) / np.sqrt(rest.sum())
    assert np.linalg.norm(offset) > 20 * noise  # a real offset ...
    assert np.linalg.norm(offset - bias.mean(axis=0)) < 0.15 * np.linalg.norm(offset)  # ... the bias


def test_flight_is_reproducible(short_flight):
    again = fly(short_script(), seed=7)
    assert again.equals(short_flight)
    other = fly(short_script(), seed=8)
    assert not np.array_equal(other["imu"]["accel"], short_flight["imu"]["accel"])


def test_generate_writes_splits_and_resumes(tmp_path):
    cfg = GenerateConfig(flights=2, duration=1.0, seed=3, plan="hover")
    ds = generate(tmp_path / "ds", cfg, workers=1, progress=False)
    assert sorted(ds.ids()) == ["flight_0000", "flight_0001"]
    assert sum(len(v) for v in ds.splits.values()) == 2
    f0 = ds.load("flight_0000")
    assert f0.metadata["dataset_index"] == 0 and f0.metadata["generate"]["plan"] == "hover"
    mtimes = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "ds").glob("*.h5")}
    # same command again: nothing is flown again
    generate(tmp_path / "ds", cfg, workers=1, progress=False)
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "ds").glob("*.h5")} == mtimes
    # a corrupt flight is detected and flown again, bit-identical to the first time
    path = tmp_path / "ds" / "flight_0001.h5"
    original = path.read_bytes()
    data = bytearray(original)
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    ds2 = generate(tmp_path / "ds", cfg, workers=1, progress=False)
    assert ds2.has_valid("flight_0001")
    assert ds2.load("flight_0001").equals(ds.load("flight_0001"))


def test_generate_in_batches_matches_single_flights_and_resumes(tmp_path):
    """--batch 2 over 3 flights: every flight written, each equal to its single flight to
    rounding (same script, seeds and metadata); a deleted flight is flown again on re-running;
    the batch size is part of the dataset's configuration."""

    cfg = GenerateConfig(flights=3, duration=1.0, seed=4, plan="manual", batch=2)
    ds = generate(tmp_path / "b", cfg, workers=1, progress=False)
    one_by_one = GenerateConfig(flights=3, duration=1.0, seed=4, plan="manual")
    single = generate(tmp_path / "s", one_by_one, progress=False)
    assert sorted(ds.ids()) == sorted(single.ids()) == ["flight_0000", "flight_0001", "flight_0002"]
    assert ds.splits == single.splits
    for fid in ds.ids():
        fb, fs = ds.load(fid), single.load(fid)
        # flights 0 and 1 flew together, flight 2 alone (the rest of the batches of 2)
        assert fb.metadata["batch"]["size"] == (2 if fid != "flight_0002" else 1)
        assert fb.metadata["generate"]["batch"] == 2
        assert fb.metadata["dataset_index"] == fs.metadata["dataset_index"]
        assert fb.metadata["seed"] == fs.metadata["seed"] and fb["truth"]["height"].max() > 0.5
        np.testing.assert_allclose(fb["truth"]["position"], fs["truth"]["position"], atol=1e-6)
        np.testing.assert_array_equal(fb["fc_mode"]["mode"], fs["fc_mode"]["mode"])
    (tmp_path / "b" / "flight_0002.h5").unlink()
    again = generate(tmp_path / "b", cfg, workers=1, progress=False)
    assert again.has_valid("flight_0002") and again.load("flight_0002").equals(ds.load("flight_0002"))
    with pytest.raises(FormatError):  # the same folder flown one by one is another configuration
        generate(tmp_path / "b", one_by_one, progress=False)
    with pytest.raises(ValidationError, match="randomised"):
        GenerateConfig(batch=2, randomize={"vehicle.mass": [0.45, 0.55]})
    with pytest.raises(ValidationError, match="--batch"):
        GenerateConfig(batch=0)


def test_generate_reports_a_flight_missing_after_the_run(tmp_path, monkeypatch):
    """generate() does not hash the flights again at the end (each was verified or hashed when
    written) but still checks that every flight is listed and on disk."""
    import sim.dataset as gen

    cfg = GenerateConfig(flights=2, duration=0.5, seed=3, plan="hover")
    real = gen._worker
    monkeypatch.setattr(gen, "_worker", lambda job: [] if job[3] == "flight_0001" else real(job))
    with pytest.raises(FormatError, match="missing after generation: flight_0001"):
        generate(tmp_path / "ds", cfg, workers=1, progress=False)


def test_generate_randomisation_is_recorded(tmp_path):
    cfg = GenerateConfig(
        flights=1, duration=0.5, seed=1, plan="hover", randomize={"vehicle.mass": [0.45, 0.55]}
    )
    ds = generate(tmp_path / "ds", cfg, workers=1, progress=False)
    meta = ds.load("flight_0000").metadata
    mass = meta["randomized"]["vehicle.mass"]
    assert 0.45 <= mass <= 0.55 and meta["vehicle"]["mass"] == pytest.approx(mass)


@pytest.mark.slow
def test_killed_generate_finishes_without_corrupt_or_duplicate_flight(tmp_path):
    out = tmp_path / "ds"
    cmd = [
        sys.executable,
        "-m",
        "eval.cli",
        "generate",
        "--out",
        str(out),
        "--flights",
        "3",
        "--duration",
        "0.5",
        "--plan",
        "hover",
        "--seed",
        "5",
        "--no-progress",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    manifest = out / "manifest.json"
    deadline = time.time() + 240
    while time.time() < deadline:
        if manifest.exists() and json.loads(manifest.read_text()).get("flights"):
            break
        time.sleep(0.2)
    else:
        proc.kill()
        pytest.fail("no flight was written within 240 s")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (
        main(
            [
                "generate",
                "--out",
                str(out),
                "--flights",
                "3",
                "--duration",
                "0.5",
                "--plan",
                "hover",
                "--seed",
                "5",
                "--no-progress",
            ]
        )
        == 0
    )
    ds = Dataset.open(out, verify=True)
    ids = [e["id"] for e in ds.entries]
    assert sorted(ids) == ["flight_0000", "flight_0001", "flight_0002"] and len(set(ids)) == 3
    assert not list(out.glob(".*.tmp-*"))


def test_generate_bad_input_one_line_exit_2(tmp_path, capsys):
    assert main(["generate", "--out", str(tmp_path / "a"), "--effects=-no_such_effect"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("aio: error:") and "no_such_effect" in err[0]
    bad = tmp_path / "bad.toml"
    bad.write_text("effects = [unterminated")
    assert main(["generate", "--out", str(tmp_path / "b"), "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0]
    assert main(["generate", "--out", str(tmp_path / "c"), "--config", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err
    rnd = tmp_path / "rnd.toml"
    rnd.write_text('[randomize]\n"vehicle.mass" = [0.45, 0.55]\n')
    assert main(["generate", "--out", str(tmp_path / "d"), "--batch", "2", "--config", str(rnd)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--batch" in err[0] and "vehicle.mass" in err[0]
    for name in "abd":
        assert not (tmp_path / name).exists()
    # an output path that is a file (or under one): one line, and the file is left as it was
    afile = tmp_path / "afile"
    afile.write_text("keep")
    for cmd in (
        ["generate", "--out", str(afile)],
        ["generate", "--out", str(afile / "sub")],
        ["demo", "--out", str(afile)],
    ):
        assert main(cmd) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"aio: error: {afile}") and "folder" in err[0]
    assert afile.read_text() == "keep"


def test_generate_effects_spec_as_written_in_the_readme(tmp_path, capsys):
    """``--effects -ground_effect,+wind`` (a value starting with "-", the README's and the issue's
    form) is taken as the spec, not as an unknown option; the flight's metadata records the
    switches; wind switched on with its mode still 'off' is pointed out, as it blows nothing."""
    argv = ["generate", "--out", str(tmp_path / "w"), "--flights", "1", "--duration", "1", "--plan", "hover"]
    assert main([*argv, "--effects", "-ground_effect,+wind", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "wind mode is 'off'" in out and "[vehicle.wind]" in out
    f = Dataset.open(tmp_path / "w").load("flight_0000")
    effects = f.metadata["effects"]
    assert effects["ground_effect"]["on"] is False and effects["wind"]["on"] is True
    assert not np.any(f["truth"]["wind"])


def test_generate_refuses_a_run_that_would_not_fit_in_memory(tmp_path, capsys, monkeypatch):
    import sim.dataset as dataset

    cfg = dataset.GenerateConfig(flights=8, duration=180.0, batch=8)
    need = dataset.check_memory(cfg, workers=2)  # this machine has the memory
    # 2 workers x 200 MB + 8 flights x (180 + 25) s x 1.1 MB/s
    assert need == pytest.approx(2 * 2.0e8 + 8 * 205.0 * 1.1e6)
    monkeypatch.setattr(dataset, "_available_memory", lambda: 2.0e9)
    argv = ["generate", "--out", str(tmp_path / "e"), "--flights", "8", "--workers", "2", "--batch", "8"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2.2 GB" in err[0] and "2.0 GB is available" in err[0] and "--batch" in err[0]
    assert not (tmp_path / "e").exists()
    small = ["generate", "--out", str(tmp_path / "f"), "--flights", "1", "--duration", "5", "--no-progress"]
    assert main(small) == 0  # 0.2 GB: flies


# ---------------------------------------------------------------------------------- environment
gym = pytest.importorskip("gymnasium")


@pytest.mark.parametrize("mode", ["motors", "attitude", "position"])
def test_env_passes_check_env(mode):
    from gymnasium.utils.env_checker import check_env

    import sim.env  # noqa: F401  (registers aio/Quadrotor-v0)

    env = gym.make("aio/Quadrotor-v0", action_mode=mode, max_steps=20)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_env_same_seed_same_observations():
    import sim.env  # noqa: F401

    def rollout(seed):
        env = gym.make("aio/Quadrotor-v0", action_mode="attitude")
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(20):
            obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 0.45], dtype=np.float32))
            out.append(obs)
        env.close()
        return out

    a, b, c = rollout(11), rollout(11), rollout(12)
    for oa, ob in zip(a, b, strict=True):
        for k in oa:
            assert np.array_equal(oa[k], ob[k]), k
    assert not np.array_equal(a[-1]["imu_accel"], c[-1]["imu_accel"])


def test_env_attitude_mode_tracks_roll_and_holds_level():
    import sim.env  # noqa: F401
    from sim.control import euler_from_q

    env = gym.make("aio/Quadrotor-v0", action_mode="attitude")
    env.reset(seed=0)
    hover = env.unwrapped._hover
    for _ in range(50):  # 0.5 s level at the hover thrust estimate
        obs, _, terminated, _, info = env.step(np.array([0.0, 0.0, 0.0, hover], dtype=np.float32))
        assert not terminated
    roll, pitch, _ = euler_from_q(info["q_ned_frd"])
    assert abs(roll) < 0.02 and abs(pitch) < 0.02 and abs(info["velocity_ned"][2]) < 1.0
    # the accelerometer reads about -g along body z in hover (specific force)
    assert obs["imu_accel"][2] == pytest.approx(-9.81, abs=1.5)
    for _ in range(50):  # a 0.1 rad roll command, held for 0.5 s
        obs, _, terminated, _, info = env.step(np.array([0.1, 0.0, 0.0, hover], dtype=np.float32))
    roll, pitch, _ = euler_from_q(info["q_ned_frd"])
    assert roll == pytest.approx(0.1, abs=0.02) and abs(pitch) < 0.02
    env.close()


@pytest.mark.parametrize("vectorization_mode", ["sync", "async"])
def test_env_make_vec_runs_four(vectorization_mode):
    import sim.env  # noqa: F401

    envs = gym.make_vec(
        "aio/Quadrotor-v0", num_envs=4, vectorization_mode=vectorization_mode, action_mode="motors"
    )
    obs, _ = envs.reset(seed=0)
    assert obs["imu_accel"].shape == (4, 3)
    for _ in range(3):
        obs, reward, term, trunc, _ = envs.step(np.full((4, 4), 0.4, dtype=np.float32))
    assert reward.shape == (4,) and np.all(np.isfinite(reward))
    envs.close()


def test_env_renders_rgb_array():
    import sim.env  # noqa: F401

    os.environ.setdefault("MUJOCO_GL", "egl")
    env = gym.make("aio/Quadrotor-v0", render_mode="rgb_array", width=64, height=48)
    env.reset(seed=0)
    try:
        frame = env.render()
    except Exception as exc:  # noqa: BLE001 - no OpenGL context on this machine
        pytest.skip(f"no offscreen OpenGL context: {exc}")
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


def test_env_rerun_recording(tmp_path):
    import sim.env  # noqa: F401

    path = tmp_path / "env.rrd"
    env = gym.make("aio/Quadrotor-v0", render_mode="rerun", rerun_path=str(path))
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.full(4, 0.4, dtype=np.float32))
        env.render()
    env.close()
    assert path.exists() and path.stat().st_size > 100
    flight = env.unwrapped.flight()
    assert len(flight["truth"]) == 50 and "imu" in flight


def test_cli_modules_do_not_import_eval_from_sim():
    # layers: nothing below eval imports it
    for path in Path(__file__).resolve().parents[1].joinpath("sim").rglob("*.py"):
        text = path.read_text()
        assert "import eval" not in text and "from eval" not in text, path


def test_check_flight_passes_a_good_flight_and_flags_a_bad_one(short_flight):
    from eval.checks import check_flight
    from flightlog import Flight, Stream

    good = check_flight(short_flight)
    assert good["ok"] and good["airborne_periods"] == 1 and good["took_off"] and good["landed"]
    # the same flight pushed outside the arena and never landing again
    tr = short_flight["truth"]
    fields = dict(tr.fields)
    pos = fields["position"].copy()
    pos[:, 0] += np.linspace(0.0, 10.0, len(pos))
    fields["position"] = pos
    on = fields["on_ground"].copy()
    on[-len(on) // 4 :] = False
    fields["on_ground"] = on
    bad = check_flight(Flight([Stream("truth", tr.t, fields, tr.specs)], short_flight.metadata))
    assert not bad["ok"] and not bad["inside_arena"] and not bad["landed"]


def test_demo_writes_dataset_recording_and_png_and_prints_paths(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--flights", "1", "--duration", "1", "--workers", "1"]) == 0
    printed = capsys.readouterr().out
    for path in (out / "dataset" / "manifest.json", out / "demo.rrd", out / "summary.png"):
        assert path.exists() and path.stat().st_size > 0
        assert str(path) in printed
    assert Dataset.open(out / "dataset").ids() == ["flight_0000"]


@pytest.mark.parametrize("command", ["generate", "demo"])
def test_zero_workers_is_refused(command, tmp_path, capsys):
    assert main([command, "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--workers" in err[0] and not (tmp_path / "o" / "dataset").exists()
