"""Synthetic datasets: many flights in parallel, reproducible, resumable.

:func:`generate` writes ``N`` flights into a :class:`flightlog.dataset.Dataset` folder. Flight ``i``
gets the id ``flight_<i>`` and its own seed ``SeedSequence([seed, i])``, so a flight is the same
whichever worker flies it and in whatever order; the train/val/test split is by whole flight
(:func:`flightlog.dataset.split_ids`). Each flight file is written atomically and entered into the
manifest with its sha256. Re-running the same command resumes: finished flights whose checksum
verifies are skipped, missing or corrupt ones are flown again, and temporary files left by a killed
run are removed.

Generation configuration (``--config FILE``, TOML or JSON)::

    effects = "-ground_effect,+wind"       # switches, as --effects (the command line wins)
    [vehicle]                              # parameter overrides, nested like assets/quadrotor.toml
    motor = { tau_up = 0.03 }
    [randomize]                            # domain randomisation: uniform ranges per flight
    "vehicle.mass" = [0.45, 0.55]
    "motor.tau_up" = [0.02, 0.04]
    "wind.mean_speed" = [0.0, 1.0]

Every flight's metadata records the enabled effects, all parameter values actually used (after
randomisation) and the sampled values under ``metadata["randomized"]``.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightlog.dataset import Dataset, split_ids
from flightlog.errors import FormatError, ValidationError

from .pilots import Circle, Figure8, FlightScript, Hover, ManualPilot, Plan, RandomWaypoints

PLANS = ("manual", "hover", "circle", "figure8", "waypoints")


@dataclass(frozen=True)
class GenerateConfig:
    """What ``aio generate`` was asked for; stored as the dataset's generating configuration."""

    flights: int = 4
    duration: float = 180.0
    seed: int = 0
    plan: str = "manual"
    effects: str = ""
    vehicle: dict[str, Any] = field(default_factory=dict)
    randomize: dict[str, list[float]] = field(default_factory=dict)
    arena: tuple[float, float, float] = (8.0, 8.0, 3.0)
    splits: tuple[float, float, float] = (0.5, 0.25, 0.25)
    #: flights flown together in one MuJoCo model (:func:`sim.flight.fly_batch`); 1: one by one
    batch: int = 1

    def __post_init__(self) -> None:
        if self.flights < 1:
            raise ValidationError(f"--flights must be >= 1, got {self.flights}")
        if not isinstance(self.batch, int) or self.batch < 1:
            raise ValidationError(f"--batch must be >= 1, got {self.batch}")
        if self.batch > 1 and self.randomize:
            raise ValidationError(
                "--batch: the vehicles of a batch share one vehicle model, so it cannot be used with "
                f"randomised parameters ({', '.join(sorted(self.randomize))}); use --batch 1"
            )
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValidationError(f"--duration must be > 0 s, got {self.duration}")
        if self.plan not in PLANS:
            raise ValidationError(f"--plan must be one of {', '.join(PLANS)}, got {self.plan!r}")
        for key, rng in self.randomize.items():
            if (
                not isinstance(rng, (list, tuple))
                or len(rng) != 2
                or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in rng)
                or rng[0] > rng[1]
            ):
                raise ValidationError(f"randomize.{key}: need [low, high] with low <= high, got {rng!r}")
            if "." not in key:
                raise ValidationError(f"randomize.{key}: name a parameter as 'section.name'")

    def to_dict(self) -> dict[str, Any]:
        return {
            "flights": self.flights,
            "duration": self.duration,
            "seed": self.seed,
            "plan": self.plan,
            "effects": self.effects,
            "vehicle": self.vehicle,
            "randomize": self.randomize,
            "arena": list(self.arena),
            "splits": list(self.splits),
            # recorded only when used: a batched flight agrees with its single flight to rounding,
            # not bit for bit, so resuming must fly the same way (and older datasets stay valid)
            **({"batch": self.batch} if self.batch > 1 else {}),
        }


def read_config_file(path: str | Path) -> dict[str, Any]:
    """A generation configuration file (TOML or JSON) as a dict; bad files raise FormatError."""
    p = Path(path)
    try:
        text = p.read_bytes()
    except OSError as exc:
        raise FormatError(f"{p}: cannot read configuration ({exc.strerror or exc})") from None
    try:
        if p.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            data = tomllib.loads(text.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise FormatError(
            f"{p}: not a valid {'JSON' if p.suffix == '.json' else 'TOML'} file ({exc})"
        ) from None
    if not isinstance(data, dict):
        raise FormatError(f"{p}: configuration must be a table/object")
    unknown = set(data) - {"effects", "vehicle", "randomize", "arena", "splits"}
    if unknown:
        raise FormatError(f"{p}: unknown configuration keys {sorted(unknown)}")
    return data


def make_plan(name: str, seed: int, duration: float, arena: tuple[float, float, float]) -> Plan:
    """The pilot plan ``name`` lasting about ``duration`` seconds."""
    start = (0.0, 0.0, -1.0)
    if name == "manual":
        return ManualPilot(seed, arena=arena, duration=duration, start=start)
    if name == "hover":
        return Hover(start=start, duration=duration)
    if name == "circle":
        return Circle(start=start, duration=duration)
    if name == "figure8":
        return Figure8(start=start, duration=duration)
    if name == "waypoints":
        n = max(2, int(round(duration / 6.0)))
        return RandomWaypoints(seed, start=start, arena=arena, n_waypoints=n)
    raise ValidationError(f"unknown plan {name!r} (choose from {', '.join(PLANS)})")


def flight_ids(n: int) -> list[str]:
    width = max(4, len(str(n - 1)))
    return [f"flight_{i:0{width}d}" for i in range(n)]


def _sample_overrides(cfg: GenerateConfig, rng: np.random.Generator) -> tuple[dict, dict[str, float]]:
    """Vehicle overrides for one flight: the fixed ones plus one uniform draw per randomised key."""
    overrides = json.loads(json.dumps(cfg.vehicle))
    sampled: dict[str, float] = {}
    for key in sorted(cfg.randomize):
        lo, hi = cfg.randomize[key]
        value = float(rng.uniform(lo, hi))
        sampled[key] = value
        parts = key.split(".")
        if parts[0] == "vehicle":
            parts = parts[1:]
        node = overrides
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return overrides, sampled


def _flight_setup(cfg: GenerateConfig, index: int):
    """Flight ``index``'s simulator configuration, script, seed and metadata (deterministic)."""
    from .vehicle import SimConfig, load_vehicle

    seq = np.random.SeedSequence([int(cfg.seed), int(index)])
    s_params, s_plan, s_fly = (int(s.generate_state(1)[0]) for s in seq.spawn(3))
    overrides, sampled = _sample_overrides(cfg, np.random.default_rng(s_params))
    vehicle = load_vehicle(overrides=overrides or None)
    config = SimConfig.from_effects_spec(cfg.effects, vehicle=vehicle)
    plan = make_plan(cfg.plan, s_plan % (2**31), cfg.duration, cfg.arena)
    meta = {"dataset_index": int(index), "randomized": sampled, "generate": cfg.to_dict()}
    return config, FlightScript(plan), s_fly, meta


def fly_one(cfg: GenerateConfig, index: int, overlap_sensors: bool = True):
    """Fly flight ``index`` of the dataset described by ``cfg`` (deterministic; ``overlap_sensors``
    as in :func:`sim.flight.fly`, the same numbers either way)."""
    from .flight import fly

    config, script, seed, meta = _flight_setup(cfg, index)
    return fly(script, config, seed=seed, metadata=meta, overlap_sensors=overlap_sensors)


def fly_together(cfg: GenerateConfig, indices: list[int]) -> list:
    """Flights ``indices`` of the dataset described by ``cfg`` flown as one batch
    (:func:`sim.flight.fly_batch`): each with the script, seeds and metadata :func:`fly_one`
    gives it, its physics equal to that single flight to rounding."""
    from .flight import fly_batch

    setups = [_flight_setup(cfg, i) for i in indices]
    return fly_batch(
        [s[1] for s in setups], setups[0][0], seeds=[s[2] for s in setups], metadata=[s[3] for s in setups]
    )


def _config_from_dict(cfg_dict: dict) -> GenerateConfig:
    return GenerateConfig(
        **{**cfg_dict, "arena": tuple(cfg_dict["arena"]), "splits": tuple(cfg_dict["splits"])}
    )


def _worker(args: tuple[str, dict, int, str, str, bool]) -> int:
    """Fly one flight and add it to the dataset (atomically); returns the flights added (1)."""
    root, cfg_dict, index, fid, split, overlap = args
    flight = fly_one(_config_from_dict(cfg_dict), index, overlap_sensors=overlap)
    ds = Dataset.open(root, verify=False)
    ds.add(flight, fid, split)
    return 1


def _batch_worker(args: tuple[str, dict, list[tuple[int, str, str]]]) -> int:
    """Fly one batch of flights together and add each to the dataset (each file atomically)."""
    root, cfg_dict, members = args
    flights = fly_together(_config_from_dict(cfg_dict), [i for i, _, _ in members])
    ds = Dataset.open(root, verify=False)
    for flight, (_, fid, split) in zip(flights, members, strict=True):
        ds.add(flight, fid, split)
    return len(members)


def _remove_stale_temporaries(root: Path) -> int:
    n = 0
    for p in root.glob(".*.tmp-*"):
        try:
            p.unlink()
            n += 1
        except OSError:
            pass
    return n


#: peak resident memory of a flight being flown, per second of flight (the truth at 1 kHz is
#: 0.63 MB/s of it with the sensor biases, the sensor streams the rest): 0.96-1.03 MB measured as
#: the peak RSS of ``fly_batch`` of 8 and of 4 three-minute manual flights with every sensor
MEMORY_PER_FLIGHT_SECOND = 1.1e6
#: a worker process before its first flight (imports, compiled code, MuJoCo): 183 MB measured
MEMORY_PER_WORKER = 2.0e8
#: floor, takeoff and landing around a plan: a 180 s manual plan is a 200 s flight
_AROUND_PLAN_S = 25.0


def _available_memory() -> float | None:
    """Memory the system can give without swapping (``MemAvailable``), bytes; None if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(cfg: GenerateConfig, workers: int) -> float:
    """The memory ``workers`` processes flying ``cfg.batch`` flights each at once need, bytes;
    raises a one-line :class:`ValidationError` when that exceeds 90 % of the available memory
    (the out-of-memory killer would otherwise stop a worker part way)."""
    at_once = min(workers, cfg.flights)
    flights = min(at_once * cfg.batch, cfg.flights)
    need = at_once * MEMORY_PER_WORKER + flights * (cfg.duration + _AROUND_PLAN_S) * MEMORY_PER_FLIGHT_SECOND
    avail = _available_memory()
    if avail is not None and need > 0.9 * avail:
        raise ValidationError(
            f"--workers {workers} --batch {cfg.batch}: {flights} flights of {cfg.duration:g} s in the air "
            f"at once need about {need / 1e9:.1f} GB of memory (~{MEMORY_PER_FLIGHT_SECOND / 1e6:.1f} MB "
            f"per second of flight each), {avail / 1e9:.1f} GB is available: use a smaller --batch or "
            "fewer --workers"
        )
    return need


def generate(
    out: str | Path,
    cfg: GenerateConfig,
    workers: int = 1,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> Dataset:
    """Generate (or finish) the dataset ``out`` described by ``cfg`` with ``workers`` processes."""
    from tqdm import tqdm

    if workers < 1:
        raise ValidationError(f"--workers must be >= 1, got {workers}")
    # validate everything a worker would, before any work starts
    from .vehicle import SimConfig, load_vehicle

    sim_cfg = SimConfig.from_effects_spec(cfg.effects, vehicle=load_vehicle(overrides=cfg.vehicle or None))
    make_plan(cfg.plan, 0, cfg.duration, cfg.arena)
    check_memory(cfg, workers)
    if log and sim_cfg.on("wind") and sim_cfg.vehicle.wind.mode == "off":
        log(
            "note: the wind effect is on, but the vehicle's wind mode is 'off', so there is no wind; "
            'choose one in --config, e.g. [vehicle.wind] mode = "dryden"'
        )

    root = Path(out)
    ds = Dataset.create(root, cfg.to_dict(), exist_ok=True)
    _remove_stale_temporaries(root)
    ids = flight_ids(cfg.flights)
    split_of = {
        fid: name for name, members in split_ids(ids, cfg.splits, seed=cfg.seed).items() for fid in members
    }
    todo = [(i, fid) for i, fid in enumerate(ids) if not ds.has_valid(fid)]
    done = len(ids) - len(todo)
    if log and done:
        log(f"{root}: {done} of {len(ids)} flights already done and verified, {len(todo)} to fly")
    # one worker: the sensors of each flight in a second thread; several: every core is busy
    # flying already, and the bulk sensor suite is the less work (sim.flight.fly)
    overlap = workers <= 1
    if cfg.batch > 1:
        # the flights still to fly, in batches of cfg.batch (a resumed run batches what is left)
        fn = _batch_worker
        jobs = [
            (str(root), cfg.to_dict(), [(i, fid, split_of[fid]) for i, fid in todo[b : b + cfg.batch]])
            for b in range(0, len(todo), cfg.batch)
        ]
    else:
        fn = _worker
        jobs = [(str(root), cfg.to_dict(), i, fid, split_of[fid], overlap) for i, fid in todo]
    bar = tqdm(total=len(ids), initial=done, unit="flight", desc="generate", disable=not progress)
    try:
        if workers <= 1 or len(jobs) <= 1:
            for job in jobs:
                bar.update(fn(job))
        else:
            import multiprocessing as mp

            ctx = mp.get_context("spawn" if os.name != "posix" else "forkserver")
            with ctx.Pool(processes=min(workers, len(jobs))) as pool:
                for n_done in pool.imap_unordered(fn, jobs):
                    bar.update(n_done)
    finally:
        bar.close()
    # every flight was verified before the run (``has_valid``) or hashed from its staged file when
    # written (``Dataset.add``): hashing them all once more here would only repeat that work
    ds = Dataset.open(root, verify=False)
    listed = set(ds.ids())
    missing = [fid for fid in ids if fid not in listed or not ds.path(fid).is_file()]
    if missing:
        raise FormatError(f"{root}: flights missing after generation: {', '.join(missing)}")
    return ds
