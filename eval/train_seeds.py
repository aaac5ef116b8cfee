"""Training the same configuration once per seed (``aio train DATASET --out MODELS --seeds 0,1,2``)
and the spread of the test-split figures across the seeds.

Every seed is one job of :func:`sim.parallel.map_unordered`: on the ``local`` backend one after
another in this process (``workers=1``) or in a pool of ``workers`` processes, on the ``ray``
backend a Ray task of one CPU (a local instance, or the cluster at ``address``, whose nodes must see
the dataset and ``MODELS`` at the same absolute paths). Seed ``k`` trains
:func:`estimators.train.train` into ``MODELS/seed_<k>/``, a complete model folder: the same files
and numbers as ``aio train DATASET --seed k --threads T --out MODELS/seed_<k>`` (``T`` the torch
threads of a job, below). Then ``MODELS/seeds.json`` (:data:`SWEEP_FORMAT`) holds, per seed, the
figures of its ``metrics.json`` and, per figure, its mean, sample standard deviation (``n - 1``;
``null`` for a single seed), minimum and maximum across the seeds, and the table of
:func:`format_spread` is printed.

Torch threads per job (``threads``): given, every job uses that many; otherwise one per job when
several jobs run at once (``workers > 1`` locally, or the ``ray`` backend, whose tasks ask for one
CPU each), so two jobs do not oversubscribe two cores, and torch's default (every core, like
``aio train``) when the seeds run one after another in this process. The thread count is part of
the numbers: torch splits its CPU reductions by thread, so 1 and 2 threads give weights that differ
in the last bits (seen on this machine). The same seed and thread count give the same model files
on either backend (``tests/test_train_seeds.py``); ``seeds.json`` records the count of each seed.

``threads`` also limits the BLAS threads of numpy and scipy for the job (:func:`blas_threads`,
as ``aio train --threads`` does), so the baselines' figures too are the same on every backend.

Before any job starts, the feature cache beside the dataset is filled once for every network's
definition (:func:`estimators.features.dataset_features`, itself written atomically), so concurrent
jobs only read it.

Failures and re-runs: a seed whose training raises is reported, after the other seeds have
finished, as one :class:`SweepError` line naming the seed and the cause; the finished seeds'
folders are kept (a failed seed's folder has no ``metrics.json``, written last by ``train``, so it
is not complete). A lost worker (killed, out of memory) stops the run with
:class:`sim.parallel.JobFailed` naming the seed. A re-run of the same command skips every seed whose
folder is complete (``metrics.json`` of this configuration and dataset, and every network loading
with its checksum) and trains the others; a folder complete for *another* configuration is one
error, never overwritten.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flightlog.errors import FlightLogError, ValidationError

#: ``format`` of ``MODELS/seeds.json``.
SWEEP_FORMAT = "aio-seed-sweep"

#: TrainConfig fields that do not change what a complete seed folder holds for this sweep.
_EXECUTION_KEYS = ("threads",)


class SweepError(FlightLogError):
    """A seed sweep that cannot run or finish (one line naming the seed or folder)."""


def parse_seeds(text: str) -> list[int]:
    """``"0,1,2"`` or ``"0-4"`` (inclusive) or a mix (``"0-2,7"``) -> the seeds, in order given;
    one :class:`ValidationError` for anything else, a negative or a repeated seed."""
    seeds: list[int] = []
    for part in (p.strip() for p in str(text).split(",")):
        if not part:
            continue
        try:
            if "-" in part[1:]:
                a, b = part.split("-", 1) if not part.startswith("-") else (part, "")
                lo, hi = int(a), int(b)
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise ValidationError(
                f"--seeds: {part!r} is not a seed or a range (give e.g. 0,1,2 or 0-4)"
            ) from None
    if not seeds:
        raise ValidationError("--seeds: no seed given (e.g. --seeds 0,1,2)")
    bad = [s for s in seeds if s < 0]
    if bad:
        raise ValidationError(f"--seeds: seeds must be >= 0, got {bad[0]}")
    dup = sorted({s for s in seeds if seeds.count(s) > 1})
    if dup:
        raise ValidationError(f"--seeds: seed {dup[0]} is given twice")
    return seeds


def seed_folder(out: str | Path, seed: int) -> Path:
    return Path(out) / f"seed_{seed}"


@dataclass(frozen=True)
class SeedJob:
    """One seed to train (picklable: travels to a pool process or a Ray worker)."""

    seed: int
    dataset: str
    out: str
    config: dict[str, Any]
    verbose: bool = False
    progress: bool = False


def train_one_seed(job: SeedJob) -> dict[str, Any]:
    """A job: train ``job.config`` into ``job.out``. Returns ``{"seed", "seconds", "host", "pid"}``
    and, if the training raised, ``"error"`` (one line) instead of raising, so the other seeds
    finish; an interrupt (a cancelled Ray task) is not caught."""
    import socket

    from estimators.train import TrainConfig, train

    t0 = time.perf_counter()
    res: dict[str, Any] = {"seed": job.seed, "host": socket.gethostname(), "pid": os.getpid()}
    try:
        cfg = TrainConfig(**job.config)
        log = print if job.verbose else (lambda s: None)
        with blas_threads(cfg.threads):
            train(job.dataset, job.out, cfg, log=log, progress=job.progress)
    except Exception as exc:  # noqa: BLE001 - reported as one line naming the seed
        text = " ".join(str(exc).split())
        res["error"] = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    res["seconds"] = time.perf_counter() - t0
    return res


@contextlib.contextmanager
def blas_threads(n: int | None) -> Iterator[None]:
    """Limit the BLAS libraries loaded in this process (numpy's and scipy's OpenBLAS) to ``n``
    threads for the block (threadpoolctl), then restore them; ``None``: no change. The baselines'
    least-squares fits (``a.T @ a``) are BLAS products whose summation order follows the thread
    count, so their figures agree to the last bit only at the same count; Ray workers start with
    ``OMP_NUM_THREADS=1``."""
    if n is None:
        yield
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=int(n), user_api="blas"):
        yield


def _comparable(config: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in config.items() if k not in _EXECUTION_KEYS}


def seed_status(folder: Path, config: dict[str, Any], manifest_hash: str) -> tuple[bool, str]:
    """``(complete, why not)`` of a seed folder for ``config``; :class:`SweepError` if it holds a
    complete model of another configuration or dataset (never overwritten)."""
    import json

    from estimators.model import ModelError, load_network

    mpath = folder / "metrics.json"
    if not mpath.is_file():
        return False, "no metrics.json" if folder.exists() else "not trained"
    try:
        doc = json.loads(mpath.read_text(encoding="utf-8"))
        have = doc["config"]
        have_hash = doc["dataset"]["manifest_hash"]
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        return False, "unreadable metrics.json"
    if have_hash != manifest_hash or _comparable(have) != _comparable(config):
        diff = sorted(
            k for k in set(have) | set(config) if k not in _EXECUTION_KEYS and have.get(k) != config.get(k)
        )
        what = (
            "another dataset"
            if have_hash != manifest_hash
            else "another configuration ("
            + ", ".join(f"{k} {have.get(k)!r} vs {config.get(k)!r} here" for k in diff)
            + ")"
        )
        raise SweepError(
            f"{folder}: holds a model trained on {what}; give another --out or remove the folder"
        )
    for name in config["nets"]:
        try:
            load_network(folder, name)
        except ModelError as exc:
            return False, f"{name}: {exc}"
    return True, ""


def _threads_per_job(threads: int | None, backend: str, workers: int, jobs: int) -> int | None:
    if threads is not None:
        if threads < 1:
            raise ValidationError(f"--threads must be >= 1, got {threads}")
        return threads
    if backend == "ray" or (workers > 1 and jobs > 1):
        return 1
    return None  # torch's default of estimators.train: every core


def _precompute_features(dataset: Path, cfg, log: Callable[[str], None]) -> None:
    """Fill the feature cache of every network's definition before the jobs start, after the
    checks every job would make (:func:`estimators.train.check_training`), made once."""
    import dataclasses

    from estimators.features import dataset_features
    from estimators.train import check_training

    definitions, _, ds = check_training(dataset, dataclasses.replace(cfg))
    if not cfg.cache:
        return
    for name, defn in definitions.items():
        t0 = time.perf_counter()
        feats = dataset_features(ds, defn, cache=True)
        how = "in the cache" if feats.from_cache else "computed and cached"
        log(f"{name}: features of {len(feats.flights)} flights {how} ({time.perf_counter() - t0:.1f} s)")


def train_seeds(
    dataset: str | Path,
    out: str | Path,
    cfg,
    seeds: Sequence[int],
    *,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    log: Callable[[str], None] = print,
    progress: bool = True,
) -> dict[str, Any]:
    """Train ``cfg`` (an :class:`estimators.train.TrainConfig`; its ``seed`` is replaced) once per
    seed into ``out/seed_<k>`` and write ``out/seeds.json``; returns its content (module docstring)."""
    import dataclasses

    from estimators.features import manifest_hash
    from flightlog import Dataset
    from flightlog.storage import make_folder, remove_stale_temporaries
    from sim.parallel import JobFailed, check_backend, map_unordered

    seeds = list(seeds)
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValidationError(f"seeds must be distinct and at least one, got {seeds}")
    check_backend(backend, address, workers)
    # absolute: a pool process or Ray worker does not share this working folder
    dataset = Path(dataset).absolute()
    root = Path(out).absolute()
    if cfg.init is not None:
        cfg = dataclasses.replace(cfg, init=str(Path(cfg.init).absolute()))
    threads = _threads_per_job(cfg.threads, backend, workers, len(seeds))
    base = dataclasses.replace(cfg, threads=threads)
    ds = Dataset.open(dataset, verify=False)
    mhash = manifest_hash(ds)
    configs = {k: dataclasses.replace(base, seed=k).to_dict() for k in seeds}

    # what is done already (a folder of another configuration is an error before any work)
    todo, done = [], []
    for k in seeds:
        complete, why = seed_status(seed_folder(root, k), configs[k], mhash)
        (done if complete else todo).append(k)
    if done:
        log(
            f"{root}: seed{'s' if len(done) > 1 else ''} {', '.join(map(str, done))} already trained "
            f"(complete folder{'s' if len(done) > 1 else ''}), {len(todo)} to train"
        )
    make_folder(root)
    if todo:
        _precompute_features(dataset, base, log)
        for k in todo:
            folder = seed_folder(root, k)
            if folder.is_dir():
                remove_stale_temporaries(folder)
        sequential = backend == "local" and (workers <= 1 or len(todo) <= 1)
        jobs = [
            SeedJob(
                k,
                str(dataset),
                str(seed_folder(root, k)),
                configs[k],
                verbose=sequential,
                progress=sequential and progress,
            )
            for k in todo
        ]
        where = (
            "one after another in this process"
            if sequential
            else f"as Ray tasks ({address or f'a local instance of {workers} CPUs'})"
            if backend == "ray"
            else f"in {min(workers, len(todo))} local processes"
        )
        log(
            f"training seed{'s' if len(todo) > 1 else ''} {', '.join(map(str, todo))} {where}, "
            f"torch threads per job: {threads if threads is not None else f'every core ({os.cpu_count()})'}"
        )
        failed: dict[int, str] = {}
        t_run = time.perf_counter()
        if sequential:
            results = ((i, _announce(job, log, i, len(jobs))) for i, job in enumerate(jobs))
        else:
            results = map_unordered(
                train_one_seed,
                jobs,
                backend=backend,
                workers=workers,
                address=address,
                label=lambda job: f"seed {job.seed}",
            )
        try:
            finished = list(_report(results, log, failed, len(jobs)))
        except JobFailed:
            # every job has ended: what a killed worker staged is removed, finished seeds stay
            for k in todo:
                if seed_folder(root, k).is_dir():
                    remove_stale_temporaries(seed_folder(root, k))
            raise
        log(f"trained {len(finished)} seed(s) in {time.perf_counter() - t_run:.1f} s")
        if failed:
            kept = [k for k in seeds if k not in failed]
            first = next(iter(failed))
            others = (
                "" if len(failed) == 1 else f" (also failed: seeds {', '.join(map(str, list(failed)[1:]))})"
            )
            raise SweepError(
                f"seed {first} failed: {failed[first]}{others}; "
                + (
                    f"seed{'s' if len(kept) > 1 else ''} {', '.join(map(str, kept))} "
                    f"{'are' if len(kept) > 1 else 'is'} complete in {root}; "
                    if kept
                    else ""
                )
                + "re-run the same command to train the missing seeds"
            )

    summary = summarise(root, seeds, base.to_dict(), ds, mhash, backend)
    from estimators.model import write_json_atomic

    write_json_atomic(root / "seeds.json", summary)
    log(format_spread(summary))
    log(f"wrote {root}: {', '.join(f'seed_{k}' for k in seeds)}, seeds.json")
    return summary


def _report(results, log: Callable[[str], None], failed: dict[int, str], total: int) -> Iterator[int]:
    """Log every finished job; record the failed ones in ``failed``; yield the seeds trained."""
    for n, (_, res) in enumerate(results, start=1):
        k = res["seed"]
        if "error" in res:
            failed[k] = res["error"]
            log(f"seed {k}: FAILED after {res['seconds']:.1f} s: {res['error']}")
        else:
            log(f"seed {k}: trained in {res['seconds']:.1f} s ({n} of {total} done)")
            yield k


def _announce(job: SeedJob, log: Callable[[str], None], i: int, n: int) -> dict[str, Any]:
    log(f"--- seed {job.seed} ({i + 1} of {n}) -> {job.out}")
    return train_one_seed(job)


# ------------------------------------------------------------------------------- the spread
def flatten_figures(networks: dict[str, Any]) -> dict[str, float]:
    """The numeric test-split figures of a ``metrics.json``'s ``networks``, keyed
    ``<net>.<group>.<figure>[.<axis>]`` (e.g. ``velocity.network.mae_in_air.x``); per-flight
    details are summed into ``<net>.<group>.spurious_transitions``; ``None`` figures are left out."""
    out: dict[str, float] = {}

    def walk(prefix: str, v: Any) -> None:
        if isinstance(v, bool) or v is None:
            return
        if isinstance(v, (int, float)):
            if math.isfinite(float(v)):
                out[prefix] = float(v)
            return
        if isinstance(v, dict):
            for k, sub in v.items():
                if k == "per_flight":
                    spur = [f.get("spurious_transitions") for f in sub.values() if isinstance(f, dict)]
                    if spur and all(isinstance(s, int) for s in spur):
                        out[f"{prefix}.spurious_transitions"] = float(sum(spur))
                    continue
                if k in ("init", "substitutes"):
                    continue
                walk(f"{prefix}.{k}" if prefix else k, sub)

    walk("", networks)
    return out


def spread(values: Sequence[float]) -> dict[str, Any]:
    """n, mean, sample standard deviation (``n - 1``; None for one value), min and max."""
    n = len(values)
    mean = math.fsum(values) / n
    std = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else None
    return {"n": n, "mean": mean, "std": std, "min": min(values), "max": max(values)}


def summarise(
    root: Path, seeds: Sequence[int], config: dict[str, Any], ds, mhash: str, backend: str
) -> dict[str, Any]:
    """The content of ``seeds.json`` from the seeds' ``metrics.json``."""
    import json

    per_seed: dict[str, Any] = {}
    flat: dict[int, dict[str, float]] = {}
    for k in seeds:
        m = json.loads((seed_folder(root, k) / "metrics.json").read_text(encoding="utf-8"))
        per_seed[str(k)] = {
            "folder": f"seed_{k}",
            "threads": m["config"].get("threads"),
            "networks": m["networks"],
        }
        flat[k] = flatten_figures(m["networks"])
    keys: list[str] = []
    for k in seeds:
        keys.extend(key for key in flat[k] if key not in keys)
    figures = {}
    for key in keys:
        vals = [flat[k][key] for k in seeds if key in flat[k]]
        figures[key] = spread(vals)
    common = {k: v for k, v in config.items() if k != "seed"}
    return {
        "format": SWEEP_FORMAT,
        "schema_version": 1,
        "dataset": {"path": str(ds.root), "manifest_hash": mhash},
        "config": common,
        "seeds": list(seeds),
        "backend": backend,
        "std": "sample standard deviation (n - 1) across the seeds; null for one seed",
        "per_seed": per_seed,
        "spread": figures,
    }


def _pm(s: dict[str, Any] | None, scale: float = 1.0, digits: int = 4) -> str:
    if s is None:
        return "n/a"
    mean = s["mean"] * scale
    if s["std"] is None:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {s['std'] * scale:.{digits}f}"


def format_spread(summary: dict[str, Any]) -> str:
    """The table printed after a sweep: mean ± std per network and axis, beside the baseline."""
    fig = summary["spread"]
    seeds = summary["seeds"]
    lines = [
        f"spread across {len(seeds)} seed{'s' if len(seeds) != 1 else ''} ({', '.join(map(str, seeds))}): "
        "mean ± sample std (n - 1)"
    ]
    nets = list(summary["per_seed"][str(seeds[0])]["networks"])
    w = 19
    for name in nets:
        if name in ("velocity", "acceleration"):
            key = "mae" if name == "velocity" else "rmse"
            unit = "m/s" if name == "velocity" else "m/s^2"
            head = f"{name} {key.upper()} {unit}"
            lines.append(f"{head:22s}" + "".join(f"{a:>{w}s}" for a in "xyz"))
            rows = [
                ("network", f"{name}.network.{key}"),
                ("  in the air", f"{name}.network.{key}_in_air"),
                ("baseline", f"{name}.baseline_figures.{key}"),
                ("  in the air", f"{name}.baseline_figures.{key}_in_air"),
            ]
            if name == "acceleration":
                rows += [
                    ("ratio", f"{name}.ratio_to_baseline"),
                    ("  in the air", f"{name}.ratio_to_baseline_in_air"),
                ]
            for label, prefix in rows:
                cells = [fig.get(f"{prefix}.{a}") for a in "xyz"]
                if all(c is None for c in cells):
                    continue
                digits = 3 if prefix.split(".")[1].startswith("ratio") else 4
                lines.append(f"  {label:20s}" + "".join(f"{_pm(c, digits=digits):>{w}s}" for c in cells))
        elif name == "status":
            lines.append(f"{'status':22s}{'network':>{w}s}{'baseline':>{w}s}")
            for label, key, scale, digits in (
                ("accuracy %", "accuracy", 100.0, 3),
                ("takeoff |delay| s", "takeoff_delay_abs_mean_s", 1.0, 3),
                ("touchdown |delay| s", "touchdown_delay_abs_mean_s", 1.0, 3),
                ("missed events", "missed_events", 1.0, 1),
                ("spurious transitions", "spurious_transitions", 1.0, 1),
            ):
                a = fig.get(f"status.network.{key}")
                b = fig.get(f"status.baseline_figures.{key}")
                lines.append(f"  {label:20s}{_pm(a, scale, digits):>{w}s}{_pm(b, scale, digits):>{w}s}")
        else:
            lines.append(f"{name}: no figures")
    return "\n".join(lines)
