"""Networks on real logs (issue 16, item 5): feature substitutes, targets from mocap, datasets
from a folder of logs, training and fine-tuning (``--init``), and the errors of a mismatch.

The synthetic "real-format" flights here have what a DIDO sequence has (``imu``, ``esc.rpm``,
``mocap`` with position, velocity, acceleration and q) and no ``truth``, and obey the rotor
physics exactly: ``A = g e3 + R e3 (-k sum omega_i^2)`` in the air, ``A = 0`` on the floor with
the rotors idle, so the fitted thrust coefficient and the labels from motors and height have
known answers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from estimators.features import (
    apply_substitutes,
    check_inputs,
    compute_flight,
    definition_hash,
    get_definition,
    ground_labels,
    parse_substitutes,
    target_sources,
)
from estimators.model import load_network
from estimators.rotor_baseline import RPM_TO_RAD_S, RotorSpeedThrustBaseline
from estimators.train import TrainConfig, TrainError, train
from eval.cli import main
from flightlog import Dataset, FieldSpec, Flight, Stream
from flightlog.errors import FlightLogError, MissingStreamError
from flightlog.readers import read_flight
from flightlog.real_dataset import find_logs, flight_id
from flightlog.storage import save_flight

G = 9.80665
K_THRUST = 1.0e-6  # (m/s^2) / (rad/s)^2 per rotor, close to DIDO's identified 1.025e-6
DIDO_KF = 1.025e-6  # assets/vehicles/dido.toml: dynamic_params[0] of the shared sequences
SUBS = "motors=rpm,attitude=mocap,anemometer=none,battery=none"
SUBS_ALL = SUBS + ",baro=none"  # the same choices for the status network too (no barometer)
T_UP = 3.0  # s on the floor before the takeoff


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def real_format_flight(duration: float = 16.0, seed: int = 0, rate: float = 200.0) -> Flight:
    """Floor for T_UP s (rotors idle, A = 0, height 0), then in the air at ~1 m (module docstring)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * rate)) / rate
    air = t >= T_UP
    ph = rng.uniform(0, 2 * np.pi, 4)
    roll = air * 0.15 * np.sin(1.3 * t + ph[0])
    pitch = air * 0.15 * np.sin(0.9 * t + ph[1])
    yaw = 0.4 * np.sin(0.3 * t + ph[2])
    rot = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1))
    f_spec = G * (1.0 + 0.15 * np.sin(2.1 * t + ph[3]))  # specific thrust in the air, m/s^2
    w2_sum = np.where(air, f_spec / K_THRUST, 0.0)
    split = 0.25 + 0.02 * np.sin(np.outer(t, [1.0, 2.0, 3.0, 0.0]) + rng.uniform(0, 6, 4))
    split[:, 3] = 1.0 - split[:, :3].sum(axis=1)
    w2 = w2_sum[:, None] * split
    idle_rpm = 1500.0
    rpm = np.where(air[:, None], np.sqrt(w2) / RPM_TO_RAD_S, idle_rpm)
    rpm = rpm + rng.normal(0.0, 5.0, rpm.shape) * air[:, None]
    thrust_body = np.zeros((len(t), 3))
    thrust_body[:, 2] = -K_THRUST * ((rpm * RPM_TO_RAD_S) ** 2).sum(axis=1)
    acc = np.where(air[:, None], rot.apply(thrust_body) + [0.0, 0.0, G], 0.0)
    climb = np.clip((t - T_UP) / 1.5, 0.0, 1.0)
    pos = np.stack([1.5 * np.sin(0.4 * t) * climb, 0.5 * np.cos(0.3 * t) * climb, -1.0 * climb], axis=1)
    vel = np.gradient(pos, t, axis=0)
    gyro = np.gradient(np.stack([roll, pitch, yaw], 1), t, axis=0)
    accel = rot.apply(acc - [0.0, 0.0, G], inverse=True)
    streams = [
        Stream(
            "imu",
            t,
            {"accel": accel, "gyro": gyro},
            {"accel": FieldSpec("m/s^2", "frd"), "gyro": FieldSpec("rad/s", "frd")},
        ),
        Stream("esc", t, {"rpm": rpm}, {"rpm": FieldSpec("rpm", "rotor")}),
        Stream(
            "mocap",
            t,
            {"position": pos, "velocity": vel, "acceleration": acc, "q": rot.as_quat(scalar_first=True)},
            {
                "position": FieldSpec("m", "ned"),
                "velocity": FieldSpec("m/s", "ned"),
                "acceleration": FieldSpec("m/s^2", "ned"),
                "q": FieldSpec("1", "body->ned", "quat"),
            },
        ),
    ]
    return Flight(streams, {"source": f"real-format-{seed}", "vehicle": {"name": "test quadrotor"}})


@pytest.fixture(scope="module")
def log_folder(tmp_path_factory) -> Path:
    """A folder of converted real-format flights (as ``aio convert`` writes them), in subfolders."""
    root = tmp_path_factory.mktemp("logs") / "logs"
    for i in range(6):
        sub = root / ("session_a" if i < 3 else "session.b")
        sub.mkdir(parents=True, exist_ok=True)
        save_flight(real_format_flight(seed=i), sub / f"seq_{i}.h5")
    (root / "README.md").write_text("not a log\n")
    return root


@pytest.fixture(scope="module")
def real_ds(log_folder, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ds") / "real-ds"
    assert (
        main(["dataset", "make", "--from", str(log_folder), "--out", str(out), "--splits", "0.5,0.25,0.25"])
        == 0
    )
    return out


@pytest.fixture(scope="module")
def scratch_models(real_ds, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("m") / "scratch"
    rc = main(
        [
            "train", str(real_ds), "--out", str(out), "--nets", "acceleration,status", "--features", SUBS_ALL,
            "--epochs", "2", "--stride", "0.2", "--threads", "1", "--no-progress",
        ]
    )  # fmt: skip
    assert rc == 0
    return out


# ------------------------------------------------------------------------------ substitutes
def test_substitutes_rewrite_the_definition_and_the_defaults_leave_it_unchanged():
    acc = get_definition("acceleration")
    same = apply_substitutes(acc, "motors=command,attitude=attitude,anemometer=yes,battery=yes")
    assert definition_hash(same) == definition_hash(acc) and "substitutes" not in same
    sub = apply_substitutes(acc, SUBS)
    assert [c["name"] for c in sub["inputs"]] == ["esc.rpm", "attitude.R"]
    assert [(c["stream"], c["field"]) for c in sub["inputs"]] == [("esc", "rpm"), ("mocap", "q")]
    assert sub["substitutes"] == parse_substitutes(SUBS)
    st = apply_substitutes(get_definition("status"), "motors=pwm,anemometer=none,baro=none,battery=11.1:2.5")
    names = [c["name"] for c in st["inputs"]]
    assert names == ["esc.pwm_mean", "battery.voltage", "battery.current", "imu.accel_norm", "imu.gyro_norm"]
    assert [c.get("value") for c in st["inputs"][1:3]] == [[11.1], [2.5]]
    motors_only = apply_substitutes(
        get_definition("status"), "anemometer=none,baro=none,battery=none,imu=none"
    )
    assert [c["name"] for c in motors_only["inputs"]] == ["esc.command_mean"]
    for bad in ("motors=fast", "wings=none", "motors", "battery=12V", "anemometer=none,anemometer=yes"):
        with pytest.raises(FlightLogError):
            parse_substitutes(bad)
    with pytest.raises(FlightLogError, match="no substitute"):
        apply_substitutes(get_definition("velocity"), "anemometer=none")


def test_substitute_features_of_a_real_format_flight_are_the_rotor_speeds_and_mocap_attitude():
    f = real_format_flight()
    d = apply_substitutes(get_definition("acceleration"), SUBS)
    ff = compute_flight(f, d)
    k = np.round(ff.t * 200.0).astype(int)  # the 100 Hz clock on the 200 Hz samples: bins of 2
    rpm = f["esc"]["rpm"]
    assert k[0] == 0  # step 0 holds the sample at t = 0 alone, every later step two samples
    np.testing.assert_allclose(ff.x[0, :4], rpm[0], rtol=1e-6)
    np.testing.assert_allclose(ff.x[1:, :4], 0.5 * (rpm[k[1:]] + rpm[k[1:] - 1]), rtol=1e-5)
    r = Rotation.from_quat(f["mocap"]["q"][k], scalar_first=True).as_matrix().reshape(-1, 9)
    np.testing.assert_allclose(ff.x[:, 4:], r, atol=1e-6)
    np.testing.assert_allclose(ff.y, f["mocap"]["acceleration"][k], atol=1e-5)  # target from mocap
    assert target_sources(f, "acceleration_ned")["target"] == "mocap.acceleration"
    # constants stand for a battery the log lacks
    dc = apply_substitutes(
        get_definition("acceleration"), "motors=rpm,attitude=mocap,anemometer=none,battery=12:3"
    )
    xc = compute_flight(f, dc).x
    assert xc.shape[1] == 15 and np.all(xc[:, 13] == 12.0) and np.all(xc[:, 14] == 3.0)


def test_labels_from_motors_and_height_find_the_takeoff():
    f = real_format_flight()
    t = np.arange(0.0, 16.0, 0.01)
    lab = ground_labels(f, t)
    # on the floor (idle rotors, height 0) until the vehicle has risen by the 3 cm margin of
    # flightlog.status_labels (height 1.0 m (t - T_UP) / 1.5 s: at T_UP + 0.045 s), in the air after
    assert np.all(lab[t < T_UP + 0.04] == 1.0) and np.all(lab[t > T_UP + 0.05] == 0.0)
    # a flight wholly in the air (DIDO's): at its lowest point it moves and the rotors are at hover
    cut = f.slice(T_UP + 2.0, 16.0)
    assert ground_labels(cut, np.arange(T_UP + 2.0, 15.9, 0.01)).sum() == 0
    # without motors the height alone decides
    lab_h = ground_labels(f.without("esc"), t)
    assert np.all(lab_h[t < T_UP + 0.04] == 1.0) and np.all(lab_h[t > T_UP + 0.05] == 0.0)
    with pytest.raises(MissingStreamError):
        ground_labels(f.without("esc", "mocap"), t)


def test_rotor_speed_baseline_recovers_the_thrust_coefficient():
    f = real_format_flight(seed=3)
    d = apply_substitutes(get_definition("acceleration"), SUBS)
    ff = compute_flight(f, d)
    b = RotorSpeedThrustBaseline(d).fit([ff.x], [ff.y], [ff.on_ground], [f.metadata])
    # exact up to the 100 Hz binning: the features are means over (t_k - 10 ms, t_k], the target is
    # the acceleration at t_k (a half-sample lag of a thrust varying by 15 % at 0.33 Hz)
    assert b.k == pytest.approx(K_THRUST, rel=1e-3)
    air = (ff.on_ground < 0.5) & (ff.t > T_UP + 0.02)  # not the step that mixes idle and flight
    err = b.predict(ff.x, f.metadata)[air] - ff.y[air]
    assert np.sqrt((err**2).mean()) < 0.02  # m/s^2: the model is exact up to the 100 Hz binning


def test_substitutes_on_a_real_dido_sequence(real_data):
    files = sorted((real_data / "dido").glob("*/data.hdf5"))
    if not files:
        pytest.skip(f"no DIDO sequences under {real_data / 'dido'}")
    f = read_flight(files[0])
    d = apply_substitutes(get_definition("acceleration"), SUBS)
    ff = compute_flight(f, d)
    assert ff.x.shape[1] == 13 and np.all(np.isfinite(ff.x)) and len(ff.x) > 1000
    assert ff.on_ground.sum() == 0  # DIDO sequences are flown wholly in the air
    assert target_sources(f, "acceleration_ned")["target"] == "mocap.acceleration"
    b = RotorSpeedThrustBaseline(d).fit([ff.x], [ff.y], [ff.on_ground], [f.metadata])
    # the fitted specific thrust per rotor is DIDO's own identified kf (units and frames right)
    assert b.k == pytest.approx(DIDO_KF, rel=0.05)
    with pytest.raises(MissingStreamError, match="lacks .*esc.command"):
        compute_flight(f, get_definition("acceleration"))


def test_status_network_without_motors_reads_the_imu_of_a_px4_export(real_data):
    """``motors=none`` (status network only): NeuroMHE's PX4 exports carry no motor stream, so the
    status network reads the IMU norms alone; its on-ground targets come from the height (labels
    independent of its inputs); the acceleration network has no substitute for the motors."""
    d = apply_substitutes(get_definition("status"), "motors=none,anemometer=none,battery=none,baro=none")
    assert [c["name"] for c in d["inputs"]] == ["imu.accel_norm", "imu.gyro_norm"]
    assert d["substitutes"]["motors"] == "none"
    with pytest.raises(FlightLogError, match="no substitute for them"):
        apply_substitutes(get_definition("acceleration"), "motors=none")
    folder = real_data / "neuromhe-px4" / "NeuroMHE"
    if not folder.is_dir():
        pytest.skip(f"no NeuroMHE export under {folder}")
    f = read_flight(folder)
    assert "esc" not in f
    ff = compute_flight(f, d)
    assert ff.x.shape[1] == 2 and np.all(np.isfinite(ff.x))
    # on the floor the specific force's norm is g; the labels say ground at both ends, air between
    assert target_sources(f, "on_ground")["target"] == "labels from height alone (no motor stream)"
    g = ff.y[:, 0] > 0.5
    assert g[0] and g[-1] and not g.all()
    assert np.median(ff.x[g, 0]) == pytest.approx(G, abs=0.3)


# ------------------------------------------------------------------------ datasets and training
def test_dataset_make_builds_a_manifest_split_by_flight(log_folder, real_ds, tmp_path):
    ds = Dataset.open(real_ds)
    ids = sorted(ds.ids())
    assert ids == sorted(flight_id(p.relative_to(log_folder)) for _, p, _ in find_logs(log_folder))
    assert "session.b__seq_3" in ids  # dots in folder names stay, the .h5 suffix goes
    # 6 flights at 0.5 / 0.25 / 0.25: 3, 1.5, 1.5 -> 3 / 2 / 1 by largest remainder, ties to the earlier
    assert {k: len(v) for k, v in ds.splits.items()} == {"train": 3, "val": 2, "test": 1}
    again = tmp_path / "again"
    assert main(["dataset", "make", "--from", str(log_folder), "--out", str(again)]) == 0
    assert Dataset.open(again).splits == ds.splits  # deterministic
    assert main(["dataset", "make", "--from", str(log_folder), "--out", str(again)]) == 2  # exists
    # --require leaves out the flights lacking an input (here: all of them lack esc.command)
    assert (
        main(
            [
                "dataset",
                "make",
                "--from",
                str(log_folder),
                "--out",
                str(tmp_path / "r"),
                "--require",
                "esc.command",
            ]
        )
        == 2
    )
    assert (
        main(
            [
                "dataset",
                "make",
                "--from",
                str(log_folder),
                "--out",
                str(tmp_path / "r"),
                "--require",
                "esc.rpm",
            ]
        )
        == 0
    )
    assert len(Dataset.open(tmp_path / "r")) == 6


def test_train_on_real_format_flights_then_fine_tune_with_init(real_ds, scratch_models, tmp_path):
    metrics = json.loads((scratch_models / "metrics.json").read_text())
    acc = metrics["networks"]["acceleration"]
    assert acc["substitutes"] == parse_substitutes(SUBS)
    assert "mocap.acceleration" in acc["targets"]
    assert acc["baseline_k"] == pytest.approx(K_THRUST, rel=1e-3)
    net = load_network(scratch_models, "acceleration")
    assert net.definition["substitutes"]["motors"] == "rpm"
    # fine-tuning with zero learning rate keeps the init's weights and normalisers exactly
    out = tmp_path / "ft0"
    cfg = TrainConfig(nets=("acceleration",), epochs=1, stride_s=0.2, threads=1, init=str(scratch_models),
                      base_lr=0.0, max_lr=0.0)  # fmt: skip
    train(real_ds, out, cfg, log=lambda s: None, progress=False)
    ft = load_network(out, "acceleration")
    for key, v in net.module.state_dict().items():
        assert torch.equal(v, ft.module.state_dict()[key])
    np.testing.assert_array_equal(ft.x_norm.mean, net.x_norm.mean)
    assert ft.definition == net.definition
    # and a real fine-tune never ends worse on validation than where it started
    out2 = tmp_path / "ft"
    argv = ["train", str(real_ds), "--out", str(out2), "--init", str(scratch_models)]
    rc = main(
        argv
        + ["--nets", "acceleration", "--epochs", "2", "--stride", "0.2", "--threads", "1", "--no-progress"]
    )
    assert rc == 0
    doc = json.loads((out2 / "acceleration.json").read_text())
    assert doc["training"]["best_val_loss"] <= doc["training"]["init_val_loss"]
    assert doc["training"]["init"]["models"] == str(scratch_models.resolve())


def test_train_fraction_uses_the_first_part_of_each_train_flight(real_ds, tmp_path):
    cfg = TrainConfig(
        nets=("acceleration",),
        epochs=1,
        stride_s=0.2,
        threads=1,
        features=parse_substitutes(SUBS),
        train_fraction=0.25,
    )
    m = train(real_ds, tmp_path / "q", cfg, log=lambda s: None, progress=False)
    full = sum(e["duration_s"] for e in Dataset.open(real_ds).entries if e["split"] == "train") / 60
    assert m["networks"]["acceleration"]["train_minutes"] == pytest.approx(0.25 * full, rel=0.03)
    with pytest.raises(FlightLogError):
        train(real_ds, tmp_path / "q2", TrainConfig(nets=("acceleration",), train_fraction=0.0))


def test_mismatches_are_one_error_line_and_exit_2(real_ds, scratch_models, tmp_path, capsys):
    base = ["--epochs", "1", "--stride", "0.2", "--threads", "1", "--no-progress"]
    cases = [
        # the init model reads other features than --features gives
        (["train", str(real_ds), "--out", str(tmp_path / "a"), "--nets", "acceleration",
          "--init", str(scratch_models), "--features", "motors=pwm,attitude=mocap,anemometer=none"],
         "reads other features"),
        # the init folder has no such network
        (["train", str(real_ds), "--out", str(tmp_path / "b"), "--nets", "velocity",
          "--init", str(scratch_models)], "no velocity network"),
        # the paper's inputs on a real log: it lacks them
        (["train", str(real_ds), "--out", str(tmp_path / "c"), "--nets", "acceleration"], "lacks"),
        (["train", str(real_ds), "--out", str(tmp_path / "d"), "--features", "motors=warp"], "motors"),
    ]  # fmt: skip
    for argv, needle in cases:
        capsys.readouterr()
        assert main(argv + base) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("aio: error:") and needle in err[0], err


def test_a_model_with_substitutes_refuses_a_flight_lacking_them(scratch_models, tmp_path, capsys):
    f = real_format_flight(seed=9)
    esc = Stream("esc", f["esc"].t, {"command": f["esc"]["rpm"] / 3e4}, {"command": FieldSpec("1", "rotor")})
    no_rpm = Flight([f["imu"], esc, f["mocap"]], {"source": "commands-only"})
    net = load_network(scratch_models, "acceleration")
    with pytest.raises(MissingStreamError, match=r"lacks esc\.rpm.*motors=rpm.*offers motors: esc\.command"):
        check_inputs(no_rpm, net.definition)
    path = tmp_path / "no_rpm.h5"
    save_flight(no_rpm, path)
    capsys.readouterr()
    rc = main(["predict", str(path), "--models", str(scratch_models), "--out", str(tmp_path / "o.h5")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "esc.rpm" in err[0]
    # the flight it was trained for is accepted and gets the network stream
    ok = tmp_path / "ok.h5"
    save_flight(f, ok)
    assert main(["predict", str(ok), "--models", str(scratch_models), "--out", str(tmp_path / "p.h5")]) == 0
    out = read_flight(tmp_path / "p.h5")
    assert set(out["network"].fields) == {"acceleration", "on_ground_probability"}
    assert load_network(scratch_models, "status").definition["substitutes"] == {
        "motors": "rpm", "anemometer": "none", "battery": "none", "baro": "none"
    }  # fmt: skip
    assert "baro" not in load_network(scratch_models, "acceleration").definition["substitutes"]


def test_init_needs_an_existing_model_folder(real_ds, tmp_path):
    with pytest.raises(TrainError, match="no such model folder"):
        train(real_ds, tmp_path / "x", TrainConfig(nets=("acceleration",), init=str(tmp_path / "none")))


def test_streaming_with_substitutes_equals_windowed(scratch_models):
    """The streaming form reads the substitute channels (esc.rpm, mocap.q) like the windowed one."""
    from estimators import Estimator

    f = real_format_flight(seed=4, duration=8.0)
    est = Estimator(scratch_models)
    win = est.predict(f)["network"]
    st = est.streaming()
    outs = []
    for t0 in np.arange(0.0, 8.0, 0.25):
        for name in est.streams:
            s = f[name]
            m = (s.t >= t0) & (s.t < t0 + 0.25)
            if m.any():
                outs += st.push(name, s.t[m], {k: s[k][m] for k in s.fields})
    t = np.array([o[0] for o in outs])
    idx = np.searchsorted(win.t, t)
    np.testing.assert_allclose(win.t[idx], t, atol=1e-9)
    a = np.array([o[1]["acceleration"] for o in outs])
    scale = np.abs(win["acceleration"]).max()
    assert len(outs) > 700 and np.abs(a - win["acceleration"][idx]).max() < 1e-5 * scale
