"""The Ray backend of :mod:`sim.parallel`: the same dataset as the local backend, bit for bit, and a
worker killed mid-run leaves no partial file and the re-run completes the dataset.

The tests that need Ray skip, saying so, when the optional extra is not installed
(``pip install -e ".[ray]"``; CI installs it). They share one local Ray instance of two CPUs
(the ``ray_instance`` fixture of ``tests/conftest.py``).
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from flightlog.dataset import Dataset, sha256_file
from flightlog.errors import ValidationError
from sim import parallel
from sim.dataset import GenerateConfig, generate

CFG = GenerateConfig(flights=3, duration=6.0, seed=21)


def test_backend_arguments_are_checked():
    with pytest.raises(ValidationError, match="--backend must be one of local, ray"):
        parallel.check_backend("dask")
    with pytest.raises(ValidationError, match="--address joins a Ray cluster: it needs --backend ray"):
        parallel.check_backend("local", address="auto")
    with pytest.raises(ValidationError, match="--workers must be an integer >= 1"):
        parallel.check_backend("local", workers=0)


def test_ray_missing_is_one_clear_error(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ValidationError, match=r'pip install -e "\.\[ray\]"'):
        parallel.check_backend("ray")


# the jobs' function must be importable on a Ray worker (a test module is not): math.sqrt
def test_local_backend_maps_every_job_once():
    out = dict(parallel.map_unordered(math.sqrt, [float(i * i) for i in range(7)], workers=2))
    assert out == {i: float(i) for i in range(7)}
    assert dict(parallel.map_unordered(math.sqrt, [25.0])) == {0: 5.0}


def _manifest_without_time(root: Path) -> dict:
    doc = json.loads((root / "manifest.json").read_text())
    doc.pop("created")
    return doc


@pytest.fixture(scope="module")
def local_dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("local") / "ds"
    generate(root, CFG, workers=1, progress=False)
    return root


def test_ray_maps_every_job_and_reports_a_failing_one(ray_instance):
    jobs = [float(i * i) for i in range(5)]
    assert dict(parallel.map_unordered(math.sqrt, jobs, backend="ray", workers=2)) == {
        i: float(i) for i in range(5)
    }
    with pytest.raises(
        parallel.JobFailed, match=r"item -1.0 failed on the Ray backend: ValueError: math domain"
    ):
        list(
            parallel.map_unordered(
                math.sqrt, [1.0, 4.0, -1.0, 9.0], backend="ray", workers=2, label=lambda x: f"item {x}"
            )
        )


def test_ray_dataset_is_bit_identical_to_local(ray_instance, local_dataset, tmp_path):
    root = tmp_path / "ray"
    generate(root, CFG, workers=2, progress=False, backend="ray")
    local = Dataset.open(local_dataset)
    remote = Dataset.open(root)
    assert remote.ids() == local.ids() == [f"flight_{i:04d}" for i in range(CFG.flights)]
    for fid in local.ids():
        assert sha256_file(remote.path(fid)) == sha256_file(local.path(fid)), fid
    assert _manifest_without_time(root) == _manifest_without_time(local_dataset)


def _ray_worker_pids(task_name: str) -> list[int]:
    """Processes of this machine running the Ray task ``task_name`` (Ray titles them ``ray::<name>``)."""
    import psutil

    pids = []
    for p in psutil.process_iter(["pid", "cmdline"]):
        cmd = " ".join(p.info["cmdline"] or [])
        if cmd.startswith(f"ray::{task_name}"):
            pids.append(p.info["pid"])
    return pids


def test_killed_worker_leaves_no_partial_file_and_rerun_completes(ray_instance, tmp_path):
    pytest.importorskip("psutil", reason="finding the Ray worker to kill needs psutil (a Ray dependency)")
    cfg = GenerateConfig(flights=4, duration=12.0, seed=CFG.seed)
    root = tmp_path / "killed"
    failure: dict[str, BaseException] = {}

    def run():
        try:
            generate(root, cfg, workers=2, progress=False, backend="ray")
        except BaseException as exc:  # noqa: BLE001 - the test inspects it
            failure["exc"] = exc

    thread = threading.Thread(target=run)
    thread.start()
    killed = None
    deadline = time.time() + 120
    while killed is None and time.time() < deadline and thread.is_alive():
        pids = _ray_worker_pids("_worker")
        if pids:
            os.kill(pids[0], signal.SIGKILL)
            killed = pids[0]
        time.sleep(0.05)
    thread.join(timeout=300)
    assert killed is not None, "no Ray worker was seen flying a flight"
    assert isinstance(failure.get("exc"), parallel.JobFailed), failure
    assert "WorkerCrashedError" in str(failure["exc"]) and "re-run the same command" in str(failure["exc"])
    assert "\n" not in str(failure["exc"])

    # nothing partial: no staged file left, every flight file is whole and listed with its hash
    assert not [p.name for p in root.iterdir() if ".tmp-" in p.name]
    ds = Dataset.open(root)  # verifies every listed file against its hash
    files = sorted(p.stem for p in root.glob("*.h5"))
    assert files == sorted(ds.ids())
    assert len(files) < cfg.flights

    # the re-run flies what is missing; the flights equal those of the local backend
    generate(root, cfg, workers=2, progress=False, backend="ray")
    ds = Dataset.open(root)
    assert ds.ids() == [f"flight_{i:04d}" for i in range(cfg.flights)]
    ref = tmp_path / "local"
    generate(ref, cfg, workers=1, progress=False)
    for fid in ds.ids():
        assert sha256_file(ds.path(fid)) == sha256_file(Dataset.open(ref).path(fid)), fid


def test_gap_selftest_on_ray_gives_the_local_cases(ray_instance, tmp_path):
    """The selftest's flights and its cases' diagnoses as Ray tasks: the same cases, parameters and
    scores as in this process."""
    from eval.gap.selftest import SelftestConfig, run_selftest

    small = dict(
        candidates=("com_offset",), flights=1, duration=5.0, controls=1, outside=(), n_boot=0, workers=2
    )
    local = run_selftest(tmp_path / "local", SelftestConfig(**small, backend="local"), progress=False)
    remote = run_selftest(tmp_path / "ray", SelftestConfig(**small, backend="ray"), progress=False)
    assert len(local["cases"]) == 2
    # as JSON text: a confidence without bootstrap resamples is NaN, which equals nothing
    assert json.dumps(remote["cases"], sort_keys=True) == json.dumps(local["cases"], sort_keys=True)
    for key in ("top1_accuracy", "param_error_median", "shrink_median", "control_false_claims"):
        assert remote[key] == local[key], key
