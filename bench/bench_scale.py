"""Scaling dataset generation beyond one machine: the local backend against Ray (``sim.parallel``).

In one run, each measured in this run:

(a) the baseline: ``aio generate``'s library call (:func:`sim.dataset.generate`) with the local
    backend, one process, ``--flights`` manual flights of ``--duration`` s into a fresh folder (one
    process flies each flight's sensor streams in a second thread, ``sim.flight.fly``, so it
    already keeps a second core partly busy);
(b) the local backend with ``--workers`` processes (default: this machine's cores): flights per
    minute, and the ratio to (a);
(c) the Ray backend on a local Ray instance of the same number of CPUs, started by the run as one
    ``aio generate --backend ray`` starts it (its start-up and the workers' first imports
    included); (c') the same again on the running instance (warm workers, as on a cluster that
    stays up): flights per minute, the ratio to (b), and a check that the files are bit-identical
    to (b)'s; the **per-core cost** of one flight is (c')'s CPUs x wall time / flights (each task
    holds one CPU for one flight, its sensors in the same thread);
(d) the overhead per task: ``--tasks`` trivial jobs through each backend (in-process call, local
    pool, Ray) minus the call itself, per task (with Ray's tasks kept in flight on every CPU, the
    figure is what the driver and scheduler spend per task); and the serial part on the driver's
    side: one manifest rewrite (:meth:`flightlog.dataset.Dataset.record` re-reads, merges and
    rewrites ``manifest.json`` under the folder lock), timed on manifests of 100 and 10 000 entries.
    ``generate`` rewrites it at most once a second for every flight finished meanwhile
    (``sim.dataset.RECORD_EVERY_S``); rewriting it per flight, as it first did (with the indenting
    JSON encoder), cost 229 ms per flight at 10 000 entries here (machine under load) and capped
    such a run at 262 flights per minute whatever the cluster;
(e) the **projection** (a model, not a measurement) for 8, 64 and 512 cores: each core flies one
    flight in ``per-core cost + Ray overhead per task``; the driver handles one finished task per
    ``Ray overhead per task``; and the output must reach the shared file system
    (``--storage-mb-s``, an assumed bandwidth, default 500 MB/s) at the measured bytes per flight.
    Projected flights per minute = min(cores x 60 / (cost + overhead), 60 / overhead,
    60 x bandwidth / bytes per flight). Not counted: node start-up, the cluster's own scheduling
    latency beyond what the local instance shows, and stragglers.

Run: ``python bench/bench_scale.py [--flights 24] [--duration 60] [--workers N] [--tasks 200]
[--storage-mb-s 500]`` (about 1 min on 2 cores with the defaults). Needs the ``ray`` extra.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from flightlog.dataset import Dataset, sha256_file
from sim import parallel
from sim.dataset import RECORD_EVERY_S, GenerateConfig, generate


def _generate_timed(root: Path, cfg: GenerateConfig, workers: int, backend: str) -> float:
    t0 = time.perf_counter()
    generate(root, cfg, workers=workers, progress=False, backend=backend)
    return time.perf_counter() - t0


def _overhead(backend: str, workers: int, tasks: int) -> float:
    """Seconds per trivial task through ``backend`` (``math.sqrt`` of a float), the call itself
    subtracted."""
    jobs = [float(i) for i in range(tasks)]
    t0 = time.perf_counter()
    for x in jobs:
        math.sqrt(x)
    direct = (time.perf_counter() - t0) / tasks
    # once to warm the pool or the Ray workers up, then timed
    list(parallel.map_unordered(math.sqrt, jobs[: 2 * workers], backend=backend, workers=workers))
    t0 = time.perf_counter()
    out = dict(parallel.map_unordered(math.sqrt, jobs, backend=backend, workers=workers))
    per = (time.perf_counter() - t0) / tasks
    assert len(out) == tasks
    return per - direct


def _manifest_record_s(n_entries: int, tmp: Path) -> float:
    """One :meth:`Dataset.record` of one entry on a manifest of ``n_entries`` entries (the driver's
    rewrite under the folder lock: re-read, merge, sort, write), best of 3, s."""
    root = tmp / f"manifest_{n_entries}"
    ds = Dataset.create(root, {"bench": True})

    def entry(name: str) -> dict:
        return {
            "id": name,
            "file": f"{name}.h5",
            "duration_s": 200.0,
            "split": "train",
            "sha256": "0" * 64,
            "n_streams": 11,
        }

    ds.record([entry(f"flight_{i:05d}") for i in range(n_entries)])
    best = math.inf
    for k in range(3):
        t0 = time.perf_counter()
        ds.record([entry(f"extra_{k}")])
        best = min(best, time.perf_counter() - t0)
    shutil.rmtree(root)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--flights", type=int, default=24)
    ap.add_argument("--duration", type=float, default=60.0, help="plan duration per flight, s")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--tasks", type=int, default=200)
    ap.add_argument("--storage-mb-s", type=float, default=500.0)
    args = ap.parse_args(argv)
    try:
        import ray
    except ImportError:
        print('bench_scale needs Ray: pip install -e ".[ray]"', file=sys.stderr)
        return 2

    cfg = GenerateConfig(flights=args.flights, duration=args.duration, seed=5)
    tmp = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    try:
        # compile and cache outside the timing: one flight of the same configuration
        generate(tmp / "warm", GenerateConfig(flights=1, duration=2.0, seed=1), progress=False)

        t_one = _generate_timed(tmp / "one", cfg, 1, "local")
        ds_one = Dataset.open(tmp / "one")
        flight_s = sum(e["duration_s"] for e in ds_one.entries) / args.flights
        bytes_per_flight = sum(ds_one.path(f).stat().st_size for f in ds_one.ids()) / args.flights

        t_local = _generate_timed(tmp / "local", cfg, args.workers, "local")
        # cold: as one `aio generate --backend ray` runs, the instance's start-up and the workers'
        # imports of the compiled code included
        t0 = time.perf_counter()
        parallel.ray_init(args.workers, None)
        t_ray_start = time.perf_counter() - t0
        t_ray_cold = t_ray_start + _generate_timed(tmp / "ray_cold", cfg, args.workers, "ray")
        # warm: the same instance and workers again, as on a running cluster
        t_ray = _generate_timed(tmp / "ray", cfg, args.workers, "ray")
        # every Ray task holds one CPU for one flight (sensors in the same thread): the per-core cost
        per_flight = args.workers * t_ray / args.flights
        same = all(
            sha256_file(tmp / "ray" / f"{fid}.h5") == sha256_file(tmp / "local" / f"{fid}.h5")
            for fid in ds_one.ids()
        )
        o_ray = _overhead("ray", args.workers, args.tasks)
        ray.shutdown()
        o_pool = _overhead("local", args.workers, args.tasks)
        o_call = _overhead("local", 1, args.tasks)
        m100 = _manifest_record_s(100, tmp)
        m10k = _manifest_record_s(10_000, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    fpm = lambda t: 60.0 * args.flights / t  # noqa: E731
    print(
        f"# bench_scale: {args.flights} manual flights of a {args.duration:g} s plan "
        f"({flight_s:.1f} s floor to floor), {args.workers} workers, {os.cpu_count()} cores"
    )
    print()
    print("| run | wall s | flights/min | ratio |")
    print("|---|---|---|---|")
    print(f"| (a) local, 1 process (baseline) | {t_one:.1f} | {fpm(t_one):.1f} | 1.00 |")
    print(
        f"| (b) local, {args.workers} processes | {t_local:.1f} | {fpm(t_local):.1f} | "
        f"{t_one / t_local:.2f} x (a) |"
    )
    print(
        f"| (c) Ray, a local instance of {args.workers} CPUs started by the run | {t_ray_cold:.1f} | "
        f"{fpm(t_ray_cold):.1f} | {t_local / t_ray_cold:.2f} x (b) |"
    )
    print(
        f"| (c') Ray, the same instance again (warm workers, as on a running cluster) | {t_ray:.1f} | "
        f"{fpm(t_ray):.1f} | {t_local / t_ray:.2f} x (b) |"
    )
    print()
    print(
        f"- per-core cost of one flight: {per_flight:.2f} s of one CPU ({flight_s / per_flight:.0f}x real "
        f"time; from (c'): CPUs x wall / flights), {bytes_per_flight / 1e6:.1f} MB on disk; (a) flies the "
        f"sensor streams in a second thread, so it already uses more than one core"
    )
    print(f"- Ray instance start-up: {t_ray_start:.1f} s (in (c))")
    print(f"- Ray files bit-identical to the local backend's: {'yes' if same else 'NO'}")
    print(
        f"- overhead per task: in-process {o_call * 1e6:.1f} µs, local pool {o_pool * 1e3:.2f} ms, "
        f"Ray {o_ray * 1e3:.2f} ms ({o_ray / per_flight:.2%} of a flight)"
    )
    print(
        f"- manifest rewrite (serial, by the driver, at most once every {RECORD_EVERY_S:g} s for every "
        f"flight finished meanwhile): {m100 * 1e3:.2f} ms at 100 entries, {m10k * 1e3:.1f} ms at "
        f"10 000 ({m10k / RECORD_EVERY_S:.1%} of the driver's time); one rewrite per flight would "
        f"cap a 10 000-flight run at {60 / m10k:.0f} flights/min"
    )
    print()
    print("Projection (a model from the figures above, not a measurement): flights per minute")
    print()
    print("| cores | compute bound | driver bound | storage bound | projected | 10 000 flights take |")
    print("|---|---|---|---|---|---|")
    driver_bound = 60.0 / o_ray if o_ray > 0 else math.inf
    storage_bound = 60.0 * args.storage_mb_s * 1e6 / bytes_per_flight
    for cores in (8, 64, 512):
        compute = cores * 60.0 / (per_flight + o_ray)
        proj = min(compute, driver_bound, storage_bound)
        print(
            f"| {cores} | {compute:.0f} | {driver_bound:.0f} | {storage_bound:.0f} | {proj:.0f} | "
            f"{10_000 / proj:.1f} min |"
        )
    print()
    print(f"(storage bound: an assumed {args.storage_mb_s:g} MB/s shared file system, --storage-mb-s)")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
