"""``aio train --seeds``: one model folder per seed, the same as ``aio train --seed k`` writes, a
failing seed is one error line and keeps the others, a re-run trains only what is missing, the
spread in ``seeds.json`` is that of the seeds' ``metrics.json``, and the Ray backend writes the same
model files as the local one.

The Ray test skips, saying so, without the optional extra (``pip install -e ".[ray]"``); it starts
one local Ray instance of two CPUs for this module.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from estimators.train import TrainConfig
from eval.cli import main
from eval.train_seeds import (
    SweepError,
    _threads_per_job,
    flatten_figures,
    parse_seeds,
    seed_folder,
    spread,
    train_seeds,
)
from flightlog.errors import ValidationError
from sim.dataset import GenerateConfig, generate

# one epoch, sparse windows, one torch thread: a few seconds per seed on this machine
TRAIN_ARGS = ["--epochs", "1", "--stride", "0.3", "--threads", "1", "--no-progress"]
CFG = TrainConfig(epochs=1, stride_s=0.3, threads=1)


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _without_volatile(doc):
    """A model JSON or metrics.json without the wall-clock entries (creation time, seconds)."""
    if isinstance(doc, dict):
        return {
            k: _without_volatile(v)
            for k, v in doc.items()
            if k not in ("created", "seconds", "training_seconds")
        }
    if isinstance(doc, list):
        return [_without_volatile(v) for v in doc]
    return doc


def assert_same_model_folder(a: Path, b: Path) -> None:
    """Same files; same bytes for the weights and the figure; same JSON but for the clock."""
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    assert {"metrics.json", "loss_curves.png", "velocity.pt", "status.pt"} <= set(names)
    for name in names:
        if name.endswith(".json"):
            da, db = (json.loads((d / name).read_text()) for d in (a, b))
            assert _without_volatile(da) == _without_volatile(db), name
        else:
            assert _sha(a / name) == _sha(b / name), name


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("seeds") / "ds"
    generate(root, GenerateConfig(flights=4, duration=8.0, seed=3), workers=1, progress=False)
    return root


@pytest.fixture(scope="module")
def reference(dataset, tmp_path_factory) -> Path:
    """``aio train --seed 1`` on its own."""
    out = tmp_path_factory.mktemp("seeds") / "single"
    assert main(["train", str(dataset), "--out", str(out), "--seed", "1", *TRAIN_ARGS]) == 0
    return out


@pytest.fixture(scope="module")
def sweep(dataset, tmp_path_factory) -> dict:
    """A local sweep over seeds 0, 1 whose seed 1 fails the first time (its folder is a file), then
    the re-run of the same command."""
    out = tmp_path_factory.mktemp("seeds") / "models"
    out.mkdir()
    (out / "seed_1").write_text("in the way\n")
    argv = ["train", str(dataset), "--out", str(out), "--seeds", "0,1", *TRAIN_ARGS]
    return {"out": out, "argv": argv}


def test_seed_lists_and_conflicting_options_are_one_clear_error(dataset, capsys, tmp_path):
    assert parse_seeds("0,1,2") == [0, 1, 2]
    assert parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
    for bad, words in (
        ("1,1", "given twice"),
        ("a", "not a seed"),
        ("3-1", "not a seed"),
        ("-2", ">= 0"),
        (",", "no seed"),
    ):
        with pytest.raises(ValidationError, match=words):
            parse_seeds(bad)
    out = str(tmp_path / "m")
    for argv, words in (
        (["--seed", "1", "--seeds", "0,1"], "not both"),
        (["--backend", "ray"], "need --seeds"),
        (["--workers", "2"], "need --seeds"),
        (["--seeds", "0,0"], "given twice"),
    ):
        assert main(["train", str(dataset), "--out", out, *argv, *TRAIN_ARGS]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("aio: error: ") and words in err[0], (argv, err)
    assert not (tmp_path / "m").exists()


def test_threads_per_job_default_to_one_when_jobs_share_the_cores():
    assert _threads_per_job(None, "local", 1, 3) is None  # one after another: torch's default
    assert _threads_per_job(None, "local", 2, 3) == 1
    assert _threads_per_job(None, "local", 2, 1) is None  # a single job runs in this process
    assert _threads_per_job(None, "ray", 1, 1) == 1
    assert _threads_per_job(3, "ray", 2, 3) == 3


def test_spread_is_the_sample_statistics():
    s = spread([1.0, 2.0, 4.0])
    assert s["n"] == 3 and s["mean"] == pytest.approx(7 / 3) and s["min"] == 1.0 and s["max"] == 4.0
    assert s["std"] == pytest.approx(np.std([1.0, 2.0, 4.0], ddof=1))
    assert spread([5.0]) == {"n": 1, "mean": 5.0, "std": None, "min": 5.0, "max": 5.0}
    flat = flatten_figures(
        {
            "status": {
                "network": {
                    "accuracy": 0.9,
                    "takeoff_delay_abs_mean_s": None,
                    "per_flight": {"a": {"spurious_transitions": 2}, "b": {"spurious_transitions": 3}},
                },
                "init": {"x": 1.0},
                "early": True,
            }
        }
    )
    assert flat == {"status.network.accuracy": 0.9, "status.network.spurious_transitions": 5.0}


def test_failing_seed_keeps_the_others_and_rerun_completes_same_as_single_runs(
    sweep, reference, dataset, capsys
):
    out, argv = sweep["out"], sweep["argv"]
    assert main(argv) == 2
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("aio: error: seed 1 failed: "), err
    assert "exists and is not a folder" in err[0] and "seed 0 is complete" in err[0], err
    assert "re-run the same command" in err[0]
    assert (out / "seed_0" / "metrics.json").is_file() and not (out / "seeds.json").exists()
    before = {p.name: _sha(p) for p in (out / "seed_0").iterdir()}

    (out / "seed_1").unlink()
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "seed 0 already trained" in text and "training seed 1 " in text
    assert {p.name: _sha(p) for p in (out / "seed_0").iterdir()} == before  # not retrained
    assert "spread across 2 seeds (0, 1)" in text and "velocity MAE m/s" in text

    # seed 1 of the sweep is the model `aio train --seed 1` writes
    assert_same_model_folder(out / "seed_1", reference)

    # seeds.json: per seed its metrics.json figures, per figure their statistics
    doc = json.loads((out / "seeds.json").read_text())
    assert doc["seeds"] == [0, 1] and doc["config"]["epochs"] == 1 and "seed" not in doc["config"]
    per = {k: json.loads((seed_folder(out, k) / "metrics.json").read_text())["networks"] for k in (0, 1)}
    assert doc["per_seed"]["1"]["networks"] == per[1]
    key = "velocity.network.mae.x"
    vals = [per[k]["velocity"]["network"]["mae"]["x"] for k in (0, 1)]
    assert vals[0] != vals[1]  # the seeds give different networks
    s = doc["spread"][key]
    assert s["mean"] == pytest.approx(np.mean(vals)) and s["std"] == pytest.approx(np.std(vals, ddof=1))
    assert (s["min"], s["max"]) == (min(vals), max(vals))
    base = doc["spread"]["velocity.baseline_figures.mae.x"]
    assert base["std"] == 0.0  # the least-squares baseline does not depend on the seed

    # a third run does nothing but the summary; another configuration in the folder is an error
    assert main(argv) == 0
    assert "seeds 0, 1 already trained" in capsys.readouterr().out
    argv2 = list(argv)
    argv2[argv2.index("--epochs") + 1] = "2"
    assert main(argv2) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another configuration (epochs 1 vs 2 here)" in err[0], err


def test_ray_backend_writes_the_same_models_as_the_local_one(ray_instance, sweep, reference, tmp_path):
    out = tmp_path / "ray"
    summary = train_seeds(
        dataset_path(reference), out, CFG, [1, 0], backend="ray", workers=2, log=lambda s: None
    )
    assert summary["backend"] == "ray" and summary["seeds"] == [1, 0]
    assert_same_model_folder(out / "seed_1", reference)
    local = sweep["out"] / "seed_0"
    if (local / "metrics.json").is_file():  # trained by the local sweep test
        assert_same_model_folder(out / "seed_0", local)
    assert not math.isnan(summary["spread"]["status.network.accuracy"]["mean"])


def dataset_path(models: Path) -> str:
    return json.loads((models / "metrics.json").read_text())["dataset"]["path"]


def test_a_folder_of_another_dataset_is_not_overwritten(reference, dataset, tmp_path):
    out = tmp_path / "m"
    other = seed_folder(out, 1)
    other.mkdir(parents=True)
    doc = json.loads((reference / "metrics.json").read_text())
    doc["dataset"]["manifest_hash"] = "0" * 64
    (other / "metrics.json").write_text(json.dumps(doc))
    with pytest.raises(SweepError, match="seed_1: holds a model trained on another dataset"):
        train_seeds(dataset, out, CFG, [1], log=lambda s: None)
    assert [p.name for p in other.iterdir()] == ["metrics.json"]
