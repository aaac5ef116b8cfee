"""Estimators: features, networks, training, model folders, windowed and streaming inference.

The flights are synthetic and built here (not simulated), so the tests do not depend on the
simulator's compiled loop: a vehicle that rests on the floor, takes off, flies smooth velocity
profiles with yaw and tilt, and lands, with the paper's sensors at their rates. Their signals follow
the same physics the networks learn (anemometer = body air velocity along each channel plus a
rotor-induced flow in the air; accelerometer = specific force; barometer by the pressure-altitude
formula), so targets are learnable and analytic checks possible.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from estimators import Estimator, ModelError, load_models
from estimators.baselines import ThrustCurveBaseline
from estimators.fastpath import STREAM_OP_LAST, STREAM_OPS, accumulate_steps, compile_window, stream_samples
from estimators.features import (
    _GRID_EPS,
    DEFINITIONS,
    OPS,
    FeatureError,
    Normaliser,
    _bin_mean,
    _last,
    bin_index,
    compute_flight,
    compute_inputs,
    dataset_features,
    get_definition,
    window_length,
)
from estimators.inference import _ALTITUDE_PARAMS, merged_samples, padded_windows
from estimators.model import LoadedNetwork, save_network
from estimators.networks import NETWORKS, parameter_count
from estimators.train import TrainConfig, _split_arrays, event_delays, train
from eval.cli import main
from flightlog import Dataset, FieldSpec, Flight, Stream, split_ids
from flightlog.pressure_altitude import pressure_from_altitude

G = 9.80665
RATES = {"imu": 400.0, "baro": 200.0, "anemometer": 500.0, "esc": 800.0, "battery": 100.0, "attitude": 400.0}
MOTOR = {"idle_command": 0.08, "deadband": 0.02, "max_duty": 0.98}


def _truth_at(t: np.ndarray, seed: int, duration: float):
    """Smooth truth: on the floor for the first and last 15 %, airborne in between."""
    rng = np.random.default_rng(seed)
    t_up, t_down = 0.15 * duration, 0.85 * duration
    s = np.clip((t - t_up) / 1.0, 0, 1) * np.clip((t_down - t) / 1.0, 0, 1)  # 0 on ground, 1 in the air
    freqs = rng.uniform(0.1, 0.4, size=3)
    amps = rng.uniform(0.5, 1.5, size=3) * np.array([1, 1, 0.3])
    phases = rng.uniform(0, 2 * np.pi, size=3)
    vel = s[:, None] * amps * np.sin(2 * np.pi * freqs * t[:, None] + phases)
    acc = np.gradient(vel, t, axis=0)
    yaw = 0.3 * np.sin(0.2 * t) + seed
    roll = s * 0.1 * np.sin(0.7 * t)
    pitch = s * 0.1 * np.cos(0.5 * t)
    rot = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1))
    pos_z = -0.08 - 1.0 * s
    on_ground = s < 1e-9
    return vel, acc, rot, pos_z, on_ground, s


def synthetic_flight(duration: float = 30.0, seed: int = 0, truth_rate: float = 200.0) -> Flight:
    """A whole flight floor-to-floor with the paper's streams (module docstring)."""
    rng = np.random.default_rng(1000 + seed)
    streams = []
    axes = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0, 0, 1.0]])
    for k, (name, rate) in enumerate(RATES.items()):
        t = 1e-4 * (k + 1) + np.arange(int(duration * rate)) / rate
        vel, acc, rot, pos_z, og, s = _truth_at(t, seed, duration)
        v_body = rot.apply(vel, inverse=True)
        omega = np.stack([0.1 * np.cos(0.7 * t), -0.05 * np.sin(0.5 * t), 0.06 * np.cos(0.2 * t)], 1)
        if name == "anemometer":
            induced = np.outer(s, [0.0, 0.0, 6.0, 6.0])  # downwash on the vertical channels
            flow = -(v_body @ axes.T) + induced + 0.02 * rng.normal(size=(len(t), 4))
            fields = {"flow": (flow, FieldSpec("m/s", "sensor"))}
        elif name == "imu":
            f = rot.apply(acc - [0, 0, G], inverse=True) + 0.05 * rng.normal(size=(len(t), 3))
            fields = {"accel": (f, FieldSpec("m/s^2", "frd")), "gyro": (omega, FieldSpec("rad/s", "frd"))}
        elif name == "attitude":
            fields = {"q": (rot.as_quat(scalar_first=True), FieldSpec("1", "body->ned", "quat"))}
        elif name == "esc":
            thrust = 0.5 * np.linalg.norm(acc - [0, 0, G], axis=1)
            cmd = 0.08 + s * (np.sqrt(thrust / 8.0) - 0.08)
            fields = {"command": (np.repeat(cmd[:, None], 4, 1), FieldSpec("1", "rotor", "hold"))}
        elif name == "battery":
            fields = {"voltage": (12.4 - 0.3 * s, FieldSpec("V")), "current": (0.3 + 8 * s, FieldSpec("A"))}
        else:  # baro
            p = pressure_from_altitude(35.0 - pos_z) + 0.3 * rng.normal(size=len(t))
            fields = {
                "pressure": (p, FieldSpec("Pa")),
                "temperature": (np.full(len(t), 20.0), FieldSpec("degC")),
            }
        streams.append(
            Stream(name, t, {k2: v[0] for k2, v in fields.items()}, {k2: v[1] for k2, v in fields.items()})
        )
    t = np.arange(int(duration * truth_rate)) / truth_rate
    vel, acc, rot, pos_z, og, _ = _truth_at(t, seed, duration)
    truth = Stream(
        "truth",
        t,
        {"velocity": vel, "acceleration": acc, "q": rot.as_quat(scalar_first=True), "on_ground": og},
        {
            "velocity": FieldSpec("m/s", "ned"),
            "acceleration": FieldSpec("m/s^2", "ned"),
            "q": FieldSpec("1", "body->ned", "quat"),
            "on_ground": FieldSpec("bool", "", "hold"),
        },
    )
    meta = {"source": f"synthetic-{seed}", "vehicle": {"mass": 0.5, "gravity": G, "motor": MOTOR}}
    return Flight(streams + [truth], meta)


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """One torch thread in these tests: tiny networks gain nothing from more, and on a shared
    2-core machine several spinning torch threads slow everything down."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("est") / "ds"
    ds = Dataset.create(root, {"synthetic": True})
    for i, split in enumerate(["train", "train", "val", "test"]):
        ds.add(synthetic_flight(24.0, seed=i), f"f{i}", split)
    return root


@pytest.fixture(scope="module")
def trained(tiny_dataset, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("est") / "models"
    cfg = TrainConfig(epochs=3, patience=3, seed=3, threads=1, stride_s=0.2)
    metrics = train(tiny_dataset, out, cfg, log=lambda s: None, progress=False)
    return out, metrics


# -------------------------------------------------------------------------------- features
def test_bin_mean_of_a_ramp_is_its_value_at_the_step_centre_and_clock_is_on_the_grid():
    rate, src = 100.0, 500.0
    t = 0.0003 + np.arange(2000) / src
    ramp = 2.0 * t + 1.0
    f = Flight([Stream("baro", t, {"pressure": 1e5 + ramp}, {"pressure": "Pa"})], {"source": "ramp"})
    defn = {
        "name": "ramp",
        "version": 1,
        "rate_hz": rate,
        "window_s": 0.1,
        "inputs": [{"name": "p", "op": "bin_mean", "stream": "baro", "field": "pressure"}],
        "target": {"op": "on_ground"},
    }
    tk, x = compute_inputs(f, defn)
    assert np.allclose(tk * rate, np.round(tk * rate))  # on the absolute grid k / rate
    assert tk[0] >= t[0] and tk[-1] <= t[-1]
    # the mean of the samples in (t_k - 10 ms, t_k] of a ramp is the ramp at the mean sample time
    b = bin_index(t, rate)
    for j in (0, 5, len(tk) - 1):
        k = int(round(tk[j] * rate))
        assert x[j, 0] - 1e5 == pytest.approx(np.mean(ramp[b == k]), abs=1e-9)
        assert np.all(t[b == k] <= tk[j] + 1e-12) and np.all(t[b == k] > tk[j] - 1 / rate)


def test_targets_and_inputs_follow_their_physical_definitions():
    f = synthetic_flight(12.0, seed=1)
    vel = compute_flight(f, get_definition("velocity"))
    tr = f["truth"]
    # body velocity: rotate the body target back by the true attitude -> truth.velocity (NED)
    i = np.searchsorted(tr.t, vel.t)
    q = tr["q"][i]
    back = Rotation.from_quat(q, scalar_first=True).apply(vel.y.astype(np.float64))
    assert np.allclose(back, tr["velocity"][i], atol=2e-4)
    assert vel.x.shape[1] == 7 and vel.y.shape[1] == 3
    st = compute_flight(f, get_definition("status"))
    names = [c["name"] for c in DEFINITIONS["status"]["inputs"]]
    alt = st.x[:, names.index("baro.altitude")]
    assert alt[0] == 0.0  # shifted so that the first sample is zero
    in_air = st.on_ground < 0.5
    assert np.median(alt[in_air]) == pytest.approx(1.0, abs=0.1)  # the 1 m climb of the flight
    acc = compute_flight(f, get_definition("acceleration"))
    r = acc.x[:, 8:17].reshape(-1, 3, 3)  # attitude.R: a proper rotation at every step
    assert np.allclose(np.einsum("nij,nkj->nik", r, r), np.eye(3), atol=1e-5)


def test_missing_stream_or_columns_is_one_clear_error():
    f = synthetic_flight(5.0).without("battery")
    with pytest.raises(Exception, match="battery") as err:
        compute_flight(f, get_definition("status"))
    assert "battery" in str(err.value)
    bad = get_definition("velocity")
    bad["inputs"][0]["columns"] = [0, 1, 2, 7]
    with pytest.raises(FeatureError, match="columns"):
        compute_flight(synthetic_flight(5.0), bad)


def test_normaliser_is_fitted_on_the_train_split_only(tiny_dataset, tmp_path):
    feats = dataset_features(Dataset.open(tiny_dataset), get_definition("status"), cache=False)
    n1 = Normaliser.fit([feats.flights[f].x for f in feats.ids("train")])
    # the same train flights with wildly different test flights give the same normaliser
    feats.flights["f3"].x = feats.flights["f3"].x * 100 + 5
    n2 = Normaliser.fit([feats.flights[f].x for f in feats.ids("train")])
    assert np.array_equal(n1.mean, n2.mean) and np.array_equal(n1.std, n2.std)
    z = n1.apply(np.concatenate([feats.flights[f].x for f in feats.ids("train")]))
    assert np.allclose(z.mean(0), 0, atol=1e-4) and np.allclose(z.std(0), 1, atol=1e-3)


def test_feature_cache_is_hit_on_the_second_read_and_keyed_by_definition(tiny_dataset):
    ds = Dataset.open(tiny_dataset)
    defn = get_definition("acceleration")
    a = dataset_features(ds, defn)
    b = dataset_features(ds, defn)
    assert b.from_cache and b.cache_path == a.cache_path and a.cache_path.parent.name == ".features"
    for fid in a.flights:
        assert np.array_equal(a.flights[fid].x, b.flights[fid].x)
        assert np.array_equal(a.flights[fid].y, b.flights[fid].y)
    assert b.metadata["f0"]["vehicle"]["mass"] == 0.5
    other = get_definition("acceleration")
    other["window_s"] = 0.4
    c = dataset_features(ds, other)
    assert not c.from_cache and c.cache_path != a.cache_path


def test_a_permutation_of_the_flights_does_not_change_the_split(tmp_path):
    ids = [f"flight_{i:04d}" for i in range(12)]
    rng = np.random.default_rng(0)
    ref = split_ids(ids)
    for _ in range(5):
        perm = list(rng.permutation(ids))
        assert split_ids(perm) == ref
    # and the training windows follow the manifest's splits, not the order of the entries
    flights = {f"g{i}": synthetic_flight(6.0, seed=i) for i in range(4)}
    splits = {"g0": "train", "g1": "val", "g2": "train", "g3": "test"}
    arrays = []
    for order in (["g0", "g1", "g2", "g3"], ["g3", "g2", "g1", "g0"]):
        ds = Dataset.create(tmp_path / "-".join(order), {"order": order})
        for fid in order:
            ds.add(flights[fid], fid, splits[fid])
        feats = dataset_features(ds, get_definition("status"), cache=False)
        assert feats.ids("train") == ["g0", "g2"] and feats.ids("test") == ["g3"]
        xn = Normaliser.fit([feats.flights[f].x for f in feats.ids("train")])
        arrays.append(_split_arrays(feats, feats.ids("train"), xn, None, 50, 5))
    assert np.array_equal(arrays[0].x, arrays[1].x) and np.array_equal(arrays[0].ends, arrays[1].ends)


# -------------------------------------------------------------------------------- networks
def test_network_shapes_parameters_and_same_padding():
    expect = {"velocity": (7, 100, 3), "acceleration": (19, 50, 3), "status": (8, 50, 2)}
    for name, (c, w, k) in expect.items():
        m = NETWORKS[name].build(c)
        assert m(torch.zeros(5, w, c)).shape == (5, k)
    # the velocity net: 2 convs (16 filters, kernel 5), 2 GRU layers of 16, Linear(16, 3)
    conv = 7 * 16 * 5 + 16 + 16 * 16 * 5 + 16
    gru = 3 * (16 * 16 + 16 * 16 + 2 * 16) * 2
    assert parameter_count(NETWORKS["velocity"].build(7)) == conv + gru + 16 * 3 + 3
    # "same" with the even kernel 12: output j sees inputs j-5 .. j+6 only
    m = NETWORKS["acceleration"].build(19)
    conv1 = m.conv[0]
    x = torch.zeros(1, 19, 50, requires_grad=True)
    conv1(x)[0, :, 20].sum().backward()
    seen = np.flatnonzero(x.grad[0].abs().sum(0).numpy())
    assert seen.min() == 15 and seen.max() == 26
    assert conv1(torch.zeros(1, 19, 50)).shape[-1] == 50


@pytest.mark.parametrize("name", list(NETWORKS))
def test_tiny_batch_overfitting_drives_the_training_loss_near_zero(name, tiny_dataset):
    """Four training windows (two of each class for the status net), 100 Adam steps: the training
    loss must fall below 1 % of its initial value and below 0.01 (standardised MSE / cross-entropy),
    which a network that cannot fit its inputs, or a broken gradient path, does not reach."""
    torch.manual_seed(0)
    spec = NETWORKS[name]
    defn = get_definition(spec.definition)
    feats = dataset_features(Dataset.open(tiny_dataset), defn)
    xn = Normaliser.fit([feats.flights[f].x for f in feats.ids("train")])
    yn = (
        Normaliser.fit([feats.flights[f].y for f in feats.ids("train")])
        if spec.task == "regression"
        else None
    )
    arr = _split_arrays(feats, feats.ids("train"), xn, yn, window_length(defn), 1)
    rng = np.random.default_rng(0)
    if spec.task == "classification":  # both classes in the tiny batch
        lab = arr.y[arr.ends]
        idx = np.concatenate([rng.choice(np.flatnonzero(lab == c), 2, replace=False) for c in (0, 1)])
    else:
        idx = rng.choice(len(arr.ends), 4, replace=False)
    xb, yb = arr.batch(idx)
    xb, yb = torch.from_numpy(xb), torch.from_numpy(yb)
    model = spec.build(xb.shape[-1])
    loss_fn = torch.nn.CrossEntropyLoss() if spec.task == "classification" else torch.nn.MSELoss()
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    first = loss_fn(model(xb), yb).item()
    for _ in range(100):
        opt.zero_grad()
        loss = loss_fn(model(xb), yb)
        loss.backward()
        opt.step()
    last = loss_fn(model(xb), yb).item()
    assert last < 0.01 * first and last < 0.01, (first, last)


# -------------------------------------------------------------------------------- training
def test_training_writes_models_metrics_and_curves(trained):
    out, metrics = trained
    for name in NETWORKS:
        assert (out / f"{name}.pt").is_file() and (out / f"{name}.json").is_file()
        doc = json.loads((out / f"{name}.json").read_text())
        assert doc["definition"] == DEFINITIONS[NETWORKS[name].definition]
        assert doc["dataset"]["manifest_hash"] and doc["software_version"]
        assert doc["training"]["config"]["batch_size"] == 512
    assert (out / "loss_curves.png").stat().st_size > 1000
    m = json.loads((out / "metrics.json").read_text())
    assert m["networks"]["velocity"]["test_flights"] == ["f3"]
    v = m["networks"]["velocity"]
    assert set(v["network"]["mae"]) == {"x", "y", "z"} and "baseline_figures" in v
    a = m["networks"]["acceleration"]
    assert a["ratio_to_baseline"]["x"] == pytest.approx(
        a["network"]["rmse"]["x"] / a["baseline_figures"]["rmse"]["x"]
    )
    s = m["networks"]["status"]
    assert 0.0 <= s["network"]["accuracy"] <= 1.0 and "baseline_figures" in s


def test_same_seed_same_weights_other_seed_other_weights(tiny_dataset, trained, tmp_path):
    out, _ = trained
    cfg = TrainConfig(nets=("status",), epochs=3, patience=3, seed=3, threads=1, stride_s=0.2)
    train(tiny_dataset, tmp_path / "again", cfg, log=lambda s: None, progress=False)
    a = torch.load(out / "status.pt", weights_only=True)
    b = torch.load(tmp_path / "again" / "status.pt", weights_only=True)
    assert all(torch.equal(a[k], b[k]) for k in a)
    cfg.seed = 4
    train(tiny_dataset, tmp_path / "other", cfg, log=lambda s: None, progress=False)
    c = torch.load(tmp_path / "other" / "status.pt", weights_only=True)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_baselines_on_analytic_cases():
    # thrust curve: a level hover at the fitted k_T gives zero acceleration, a tilt gives g tan
    defn = get_definition("acceleration")
    b = ThrustCurveBaseline(defn)
    n = 10
    x = np.zeros((n, 19))
    x[:, 4:8] = 0.4
    x[:, 8:17] = np.eye(3).reshape(9)
    x[:, 17] = 12.0
    meta = {"vehicle": {"mass": 0.5, "gravity": G, "motor": MOTOR}}
    y = np.zeros((n, 3))
    b.fit([x], [y], [np.zeros(n)], [meta])
    assert np.allclose(b.predict(x, meta), 0.0, atol=1e-9)
    tilt = Rotation.from_euler("x", 0.2).as_matrix()
    x2 = x.copy()
    x2[:, 8:17] = tilt.reshape(9)
    a = b.predict(x2, meta)
    assert a[0, 1] == pytest.approx(G * np.sin(0.2)) and a[0, 2] == pytest.approx(G * (1 - np.cos(0.2)))
    # event delays: a detection one step late is +0.01 s
    t = np.arange(100) * 0.01
    truth = (t < 0.3) | (t > 0.7)
    pred = np.roll(truth, 1)
    pred[0] = True
    d = event_delays(truth, pred, t)
    assert d["takeoff_delay_s"] == pytest.approx(0.01) and d["touchdown_delay_s"] == pytest.approx(0.01)


# ---------------------------------------------------------------------------- model folders
def test_estimator_predicts_the_network_stream(trained):
    out, _ = trained
    f = synthetic_flight(8.0, seed=7)
    g = Estimator(out).predict(f)
    s = g["network"]
    assert set(s.fields) == {"velocity_body", "acceleration", "on_ground_probability"}
    assert s.specs["velocity_body"].unit == "m/s" and s.specs["velocity_body"].frame == "frd"
    assert s.specs["acceleration"].frame == "ned" and s["velocity_body"].shape == (len(s), 3)
    p = s["on_ground_probability"]
    assert np.all((p >= 0) & (p <= 1))
    assert s.rate_hz == pytest.approx(100.0, rel=1e-3) and s.t[0] <= f.t_start + 0.02


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst


def test_corrupt_truncated_or_mismatched_model_folders_are_one_error_line(trained, tmp_path, capsys):
    out, _ = trained
    flight = tmp_path / "f.h5"
    from flightlog import save_flight

    save_flight(synthetic_flight(4.0), flight)
    assert main(["predict", str(flight), "--models", str(out), "--out", str(tmp_path / "o.h5")]) == 0
    cases = {}
    d = _copy(out, tmp_path / "trunc")
    data = (d / "velocity.pt").read_bytes()
    (d / "velocity.pt").write_bytes(data[: len(data) // 2])
    cases["trunc"] = (d, "checksum")
    d = _copy(out, tmp_path / "badjson")
    (d / "status.json").write_text("{not json")
    cases["badjson"] = (d, "unreadable")
    d = _copy(out, tmp_path / "mismatch")  # acceleration weights under the velocity description
    (d / "velocity.pt").write_bytes((d / "acceleration.pt").read_bytes())
    doc = json.loads((d / "velocity.json").read_text())
    doc["pt_sha256"] = json.loads((d / "acceleration.json").read_text())["pt_sha256"]
    (d / "velocity.json").write_text(json.dumps(doc))
    cases["mismatch"] = (d, "does not fit")
    d = _copy(out, tmp_path / "width")
    doc = json.loads((d / "status.json").read_text())
    doc["normaliser"]["x"]["mean"] = doc["normaliser"]["x"]["mean"][:-1]
    doc["normaliser"]["x"]["std"] = doc["normaliser"]["x"]["std"][:-1]
    (d / "status.json").write_text(json.dumps(doc))
    cases["width"] = (d, "normaliser")
    d = tmp_path / "empty"
    d.mkdir()
    cases["empty"] = (d, "no trained network")
    cases["missing"] = (tmp_path / "nowhere", "no such model folder")
    for key, (folder, words) in cases.items():
        with pytest.raises(ModelError, match=words):
            load_models(folder)
        capsys.readouterr()
        rc = main(["predict", str(flight), "--models", str(folder), "--out", str(tmp_path / f"{key}.h5")])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and err[0].startswith("aio: error: ") and words in err[0], (key, err)
        assert not (tmp_path / f"{key}.h5").exists()


# ------------------------------------------------------------------------------- streaming
def _random_models(flight: Flight) -> dict[str, LoadedNetwork]:
    """Untrained networks, normalisers fitted on ``flight`` (streaming = windowed for any weights)."""
    torch.manual_seed(1)
    out = {}
    for name, spec in NETWORKS.items():
        defn = get_definition(spec.definition)
        ff = compute_flight(flight, defn)
        xn = Normaliser.fit([ff.x])
        yn = Normaliser.fit([ff.y]) if spec.task == "regression" else None
        out[name] = LoadedNetwork(
            name, spec.build(ff.x.shape[1]).eval(), defn, xn, yn, spec.task, spec.output, {}
        )
    return out


@pytest.mark.parametrize("chunk_s,compiled", [(None, True), (0.05, True), (0.05, False)])
def test_streaming_equals_windowed(chunk_s, compiled):
    flight = synthetic_flight(5.0 if chunk_s is None else (8.0 if compiled else 3.0), seed=5)
    est = Estimator(_random_models(flight))
    ref = est.predict(flight)["network"]
    se = est.streaming(compiled=compiled)
    got_t, got = [], {k: [] for k in ref.fields}
    for stream, t, fields in merged_samples(flight, est.streams, chunk_s):
        for tk, vals in se.push(stream, t, fields):
            got_t.append(tk)
            for k, v in vals.items():
                got[k].append(v)
    got_t = np.array(got_t)
    n = len(got_t)
    assert n >= len(ref) - 2  # the last steps wait for a later sample of every stream
    assert np.allclose(got_t, ref.t[:n], atol=1e-12)
    for k in ref.fields:
        a, b = np.array(got[k]), ref[k][:n]
        scale = max(float(np.abs(b).max()), 1e-3)
        assert np.max(np.abs(a - b)) <= 1e-6 * scale, (k, np.max(np.abs(a - b)))
    # decimated output: the windowed values at every 5th step
    se5 = est.streaming(output_every=5)
    out5 = [o for s_, t, f in merged_samples(flight, est.streams, 0.1) for o in se5.push(s_, t, f)]
    t5 = np.array([o[0] for o in out5])
    assert np.allclose(t5, ref.t[: 5 * len(t5) : 5], atol=1e-12)
    v5 = np.array([o[1]["velocity_body"] for o in out5])
    assert np.allclose(
        v5, ref["velocity_body"][: 5 * len(t5) : 5], atol=1e-6 * np.abs(ref["velocity_body"]).max()
    )


def test_sliding_window_and_step_accumulator_equal_their_whole_window_forms():
    """The streaming parts, against the windowed ones: the sliding window (carried convolution
    rows) is bit-for-bit the compiled whole-window forward, which is torch's to float32 rounding;
    the step accumulator fed in uneven chunks is ``_bin_mean`` / ``_last`` up to the order of the
    float64 additions within a step (numpy's ``reduceat`` groups them its own way; ~1e-16
    relative), gaps of several steps included, where the last sample is held."""
    torch.manual_seed(2)
    rng = np.random.default_rng(2)
    for name, c in (("velocity", 7), ("acceleration", 19), ("status", 8)):
        module = NETWORKS[name].build(c).eval()
        cw = compile_window(module)
        w = window_length(get_definition(NETWORKS[name].definition))
        xs = rng.normal(size=(w + 20, c)).astype(np.float32)
        windows = np.ascontiguousarray(padded_windows(xs, w))
        sw = cw.sliding(w)
        outs = []
        for i in range(len(xs)):
            sw.push(xs[i])
            outs.append(sw.output())
            assert np.array_equal(outs[-1], cw.forward(windows[i])), (name, i)
        with torch.no_grad():
            ref = module(torch.from_numpy(windows)).numpy()
        assert np.max(np.abs(np.array(outs) - ref)) <= 1e-6 * np.abs(ref).max(), name
    t = np.cumsum(rng.uniform(0.0005, 0.035, 600))
    v = rng.normal(size=(600, 3))
    b = bin_index(t, 100.0)
    k = np.arange(b[0], b[-1])  # the steps closed by the last sample
    expect = np.concatenate([_bin_mean(t, v[:, :2], k, 100.0), _last(t, v[:, 2:], k, 100.0)], axis=1)
    state, t_last, acc, last = np.zeros(3, np.int64), np.zeros(1), np.zeros(3), np.zeros(3)
    use_last = np.array([False, False, True])
    rows, i = [], 0
    while i < len(t):
        j = min(len(t), i + int(rng.integers(1, 12)))
        out = np.empty((int(b[j - 1] - b[0]) + 1, 3))
        n = accumulate_steps(t[i:j], 100.0, _GRID_EPS, v[i:j], state, t_last, acc, last, use_last, out)
        rows.append(out[:n])
        i = j
    assert accumulate_steps(t[-2:], 100.0, _GRID_EPS, v[-2:], state, t_last, acc, last, use_last, out) == -1
    got = np.concatenate(rows)
    assert got.shape == expect.shape and np.allclose(got, expect, rtol=1e-14, atol=1e-14)
    assert np.array_equal(got[:, 2], expect[:, 2])  # the last sample: no arithmetic at all
    assert np.any(np.diff(b) > 1)  # the case has empty steps
    # every op, compiled for streaming, against its windowed definition (OPS) on uneven chunks
    quat = Rotation.random(600, random_state=3).as_quat(scalar_first=True) * rng.uniform(0.5, 2, (600, 1))
    cases = {
        "bin_mean": (v, [0, 1, 2], 3),
        "mean_columns": (v, [0, 2], 1),
        "diff_columns": (v, [2, 0], 1),
        "norm": (v, [0, 1, 2], 1),
        "pressure_altitude": (1e5 + 1e3 * v[:, :1], [0], 1),
        "rotation_matrix": (quat, [0, 1, 2, 3], 9),
    }
    for op, (raw, cols, width) in cases.items():
        expect = OPS[op](t, raw[:, cols], k, 100.0)
        code = STREAM_OPS[op]
        if code == 0:
            prog = np.array([[0, j, 1, c, 0, 0, 0] for j, c in enumerate(cols)])
        else:
            prog = np.array([[code, 0, len(cols), *(cols + [0] * (4 - len(cols)))]])
        state, t_last, acc, last = np.zeros(3, np.int64), np.zeros(1), np.zeros(width), np.zeros(width)
        use_last = np.full(width, STREAM_OP_LAST[code])
        rows, i = [], 0
        while i < len(t):
            j = min(len(t), i + int(rng.integers(1, 12)))
            out = np.empty((int(b[j - 1] - b[0]) + 1, width))
            n = stream_samples(
                t[i:j],
                100.0,
                _GRID_EPS,
                raw[i:j],
                prog,
                _ALTITUDE_PARAMS,
                state,
                t_last,
                acc,
                last,
                use_last,
                out,
            )
            rows.append(out[:n])
            i = j
        got = np.concatenate(rows)
        # pressure altitude: numba's and numpy's pow may differ in the last bit, times t1 / L = 44 km
        atol = 1e-10 if op == "pressure_altitude" else 1e-13
        assert got.shape == expect.shape and np.allclose(got, expect, rtol=1e-14, atol=atol), op


def test_streaming_rejects_time_going_backwards():
    flight = synthetic_flight(3.0)
    se = Estimator(_random_models(flight)).streaming()
    se.push("imu", 1.0, {"accel": [0, 0, -G], "gyro": [0, 0, 0]})
    with pytest.raises(Exception, match="not increasing"):
        se.push("imu", 0.5, {"accel": [0, 0, -G], "gyro": [0, 0, 0]})


def test_padded_windows_end_at_each_step():
    x = np.arange(10, dtype=np.float32)[:, None]
    w = padded_windows(x, 4)
    assert w.shape == (10, 4, 1)
    assert list(w[0, :, 0]) == [0, 0, 0, 0] and list(w[5, :, 0]) == [2, 3, 4, 5]


def test_save_and_load_round_trip_keeps_outputs(tmp_path):
    flight = synthetic_flight(5.0)
    nets = _random_models(flight)
    for name, n in nets.items():
        save_network(
            tmp_path, name, n.module, n.definition, n.x_norm, n.y_norm, {"x": 1}, {"manifest_hash": "h"}
        )
    a = Estimator(nets).predict(flight)["network"]
    b = Estimator(tmp_path).predict(flight)["network"]
    for k in a.fields:
        assert np.array_equal(a[k], b[k])
    assert os.listdir(tmp_path) and not [p for p in os.listdir(tmp_path) if ".tmp-" in p]


def test_default_models_are_found_in_the_package_folder(trained, monkeypatch, tmp_path):
    import estimators.model as model_mod

    out, _ = trained
    monkeypatch.setattr(model_mod, "default_models_path", lambda: out)
    nets = load_models()
    assert set(nets) == set(NETWORKS)
    assert "network" in Estimator().predict(synthetic_flight(4.0))
    missing = tmp_path / "not-shipped"
    monkeypatch.setattr(model_mod, "default_models_path", lambda: missing)
    with pytest.raises(ModelError, match="aio train"):
        Estimator()


def test_weighted_mse_reduces_to_mse_and_weighs_axes():
    import torch

    from estimators.train import WeightedMSE

    torch.manual_seed(0)
    a, b = torch.randn(64, 3), torch.randn(64, 3)
    assert torch.allclose(WeightedMSE((2.0, 2.0, 2.0))(a, b), torch.nn.MSELoss()(a, b))
    # only the third axis wrong: weight 0.25 of 2.25 in all -> a third of the equal-weight loss
    c = b.clone()
    c[:, 2] += 1.0
    full = torch.nn.MSELoss()(c, b)
    assert float(WeightedMSE((1.0, 1.0, 0.25))(c, b)) == pytest.approx(float(full) * 0.25 * 3 / 2.25)
