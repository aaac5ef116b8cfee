"""Running independent jobs on this machine's processes or on a Ray cluster: one interface.

Dataset generation (:func:`sim.dataset.generate`), training several seeds (``aio train --seeds``)
and the gap selftest's flights and cases are each a list of independent jobs, every job a call
``fn(job)`` of a module-level function on picklable arguments, whose result depends on the job
alone (seeds travel in the job). :func:`map_unordered` runs such a list and yields
``(index, result)`` as jobs finish, with one of two backends:

``local``
    one job after another in this process (``workers=1``), or a ``multiprocessing`` pool of
    ``workers`` processes (``forkserver`` on POSIX).
``ray``
    each job a Ray task (https://docs.ray.io) asking for one CPU. ``address`` joins a running
    cluster (``"auto"``, ``"ray://host:10001"``, ``"host:6379"``); without it a local Ray instance
    of ``workers`` CPUs is started for the run and shut down after it. Every node must have this
    package installed (the same version: checked) and see the files the jobs read and write at the
    same absolute paths (a shared file system); Ray does not move the output files.

The result of a job does not depend on the backend, so a dataset generated on a cluster is
bit-identical to the one the same command writes locally (``tests/test_ray_backend.py``).

Failures: a job that raises, or whose worker dies (killed, out of memory, a lost node), stops the
run. The other jobs are cancelled (Ray interrupts a running one with ``KeyboardInterrupt``; the
local pool is terminated), their ends are waited for, and :class:`JobFailed` is raised with one line
naming the job (on the local backend the job's own exception propagates); what the finished jobs
wrote stays. Writers stage files under a temporary name and
rename them (``flightlog.storage``, ``flightlog.dataset``), so neither an interrupted nor a killed
worker leaves a partial file under a final name (the caller removes the staged leftovers of a killed
one, :func:`sim.dataset.generate` does), and a re-run of the same command does the jobs that are
missing. Ray's own retry of a task whose worker died is off by default
(``retries=0``) so that a failure is reported, not hidden; ``retries`` turns it on.

Ray is an optional dependency (``pip install -e ".[ray]"``); asking for the ``ray`` backend
without it is one clear error.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from flightlog.errors import ValidationError

BACKENDS = ("local", "ray")


class JobFailed(ValidationError):
    """A job of :func:`map_unordered` raised or lost its worker (one line: which job, why)."""


def check_backend(backend: str, address: str | None = None, workers: int = 1) -> None:
    """One-line :class:`ValidationError` for an unknown backend, ``--address`` without Ray,
    a worker count below 1, the ``ray`` backend without Ray installed, or an ``--address`` where
    nothing answers (checked before anything is written)."""
    if backend not in BACKENDS:
        raise ValidationError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if not isinstance(workers, int) or workers < 1:
        raise ValidationError(f"--workers must be an integer >= 1, got {workers!r}")
    if address is not None and backend != "ray":
        raise ValidationError("--address joins a Ray cluster: it needs --backend ray")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ValidationError(
                '--backend ray needs Ray, an optional dependency: pip install -e ".[ray]"'
            ) from None
        if address is not None:
            _check_reachable(address)


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """One-line error when ``address`` (``host:port`` or ``ray://host:port``) does not accept a TCP
    connection within ``timeout_s`` (Ray itself retries an unreachable address for minutes);
    ``auto`` and the like are left to Ray."""
    import socket

    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ValidationError(
            f"--address {address}: no Ray cluster answers there ({_one_line(exc)}); start one with "
            "`ray start --head` or leave --address out for a local instance"
        ) from None


def _software_version() -> str:
    from flightlog.storage import software_version

    return software_version()


def _probe(_: Any) -> dict[str, Any]:
    """What a Ray worker runs first: the version of this package it imports, its host and pid."""
    import socket

    return {"version": _software_version(), "host": socket.gethostname(), "pid": os.getpid()}


def _call(fn: Callable[[Any], Any], job: Any) -> Any:
    """A Ray task: ``fn(job)`` (``fn`` travels as an argument, so builtins and any importable
    callable work; the task is named after ``fn``)."""
    return fn(job)


def _describe(jobs: Sequence[Any], i: int, label: Callable[[Any], str] | None) -> str:
    if label is not None:
        try:
            return label(jobs[i])
        except Exception:  # noqa: BLE001 - a label must never hide the failure it describes
            pass
    return f"job {i + 1} of {len(jobs)}"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def map_unordered(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    *,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    retries: int = 0,
    label: Callable[[Any], str] | None = None,
) -> Iterator[tuple[int, Any]]:
    """Run ``fn(job)`` for every job of ``jobs`` and yield ``(index, result)`` in the order the jobs
    finish (module docstring). ``label(job)`` names a job in the error of a failure."""
    check_backend(backend, address, workers)
    jobs = list(jobs)
    if not jobs:
        return
    if backend == "ray":
        yield from _ray_map(fn, jobs, workers=workers, address=address, retries=retries, label=label)
        return
    if workers <= 1 or len(jobs) <= 1:
        for i, job in enumerate(jobs):
            yield i, fn(job)
        return
    import multiprocessing as mp

    ctx = mp.get_context("forkserver" if os.name == "posix" else "spawn")
    with ctx.Pool(processes=min(workers, len(jobs))) as pool:
        yield from pool.imap_unordered(_Indexed(fn), list(enumerate(jobs)))


class _Indexed:
    """``fn`` over ``(index, job)``, returning ``(index, fn(job))`` (picklable for a pool)."""

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn

    def __call__(self, item: tuple[int, Any]) -> tuple[int, Any]:
        i, job = item
        return i, self.fn(job)


def ray_init(workers: int, address: str | None) -> bool:
    """Connect to the cluster at ``address``, or start a local Ray instance of ``workers`` CPUs;
    True when this call started (and so must shut down) the connection."""
    import logging

    import ray

    if ray.is_initialized():
        return False
    common = {"logging_level": logging.WARNING, "log_to_driver": False, "configure_logging": True}
    try:
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False, **common)
        else:
            ray.init(address=address, **common)
    except Exception as exc:  # noqa: BLE001 - Ray raises ConnectionError, RuntimeError, ValueError
        where = f"the Ray cluster at {address}" if address else "a local Ray instance"
        raise ValidationError(f"could not start or join {where}: {_one_line(exc)}") from None
    return True


def _ray_map(
    fn: Callable[[Any], Any],
    jobs: list[Any],
    *,
    workers: int,
    address: str | None,
    retries: int,
    label: Callable[[Any], str] | None,
) -> Iterator[tuple[int, Any]]:
    import ray
    from ray.exceptions import RayTaskError

    started = ray_init(workers, address)
    try:
        probe = ray.get(ray.remote(num_cpus=1)(_probe).remote(None))
        if probe["version"] != _software_version():
            raise ValidationError(
                f"the Ray workers import aio-testbed {probe['version']} on {probe['host']}, this "
                f"process {_software_version()}: install the same version on every node"
            )
        task = ray.remote(num_cpus=1, max_retries=int(retries), retry_exceptions=False)(_call).options(
            name=getattr(fn, "__name__", "job")
        )
        refs = {task.remote(fn, job): i for i, job in enumerate(jobs)}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            ref = done[0]
            i = refs[ref]
            try:
                result = ray.get(ref)
            except Exception as exc:  # noqa: BLE001 - re-raised as one line below
                _drain(pending)
                cause = exc.cause if isinstance(exc, RayTaskError) and exc.cause is not None else exc
                raise JobFailed(
                    f"{_describe(jobs, i, label)} failed on the Ray backend: {_one_line(cause)}; "
                    "what the finished jobs wrote is kept, re-run the same command to finish"
                ) from None
            yield i, result
    finally:
        if started:
            ray.shutdown()


def _drain(pending: list) -> None:
    """Cancel the other jobs (a running one gets ``KeyboardInterrupt``) and wait for their ends."""
    import ray

    for ref in pending:
        try:
            ray.cancel(ref, force=False)
        except Exception:  # noqa: BLE001 - a task that already finished cannot be cancelled
            pass
    for ref in pending:
        try:
            ray.get(ref)
        except Exception:  # noqa: BLE001 - cancelled or failed: only its end is waited for
            pass
