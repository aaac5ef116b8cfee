"""Shared fixtures: the real-log folder and a small multi-rate flight builder.

* ``real_data`` -- Path of the real logs (``$AIO_REAL_DATA`` or ``../shared/data/real`` next to
  the repository); the test is skipped with a clear message when the folder is absent.
* ``make_flight`` -- the function :func:`build_flight`, building a small flight with the paper's
  streams at their rates (imu/mag/attitude 400 Hz, baro 200 Hz, anemometer 500 Hz, esc 800 Hz,
  battery 100 Hz, mocap 120 Hz, truth 1 kHz); contents are smooth known signals plus noise.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pytest

from flightlog import FieldSpec, Flight, Stream

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_REAL_DATA = REPO_ROOT.parent / "shared" / "data" / "real"

#: stream -> rate in Hz (paper Sec. V; truth at a 1 kHz simulator step)
RATES_HZ: dict[str, float] = {
    "imu": 400.0,
    "mag": 400.0,
    "baro": 200.0,
    "anemometer": 500.0,
    "esc": 800.0,
    "battery": 100.0,
    "attitude": 400.0,
    "mocap": 120.0,
    "truth": 1000.0,
}


def real_data_path() -> Path:
    """Where the real logs are expected (``$AIO_REAL_DATA`` overrides the default)."""
    env = os.environ.get("AIO_REAL_DATA")
    return Path(env).expanduser().resolve() if env else DEFAULT_REAL_DATA


@pytest.fixture(scope="session")
def real_data() -> Path:
    """Path of the real logs; skips the test when the folder is absent."""
    path = real_data_path()
    if not path.is_dir():
        pytest.skip(f"real logs not found at {path}: set AIO_REAL_DATA or provide ../shared/data/real")
    return path


@pytest.fixture(scope="session")
def ray_instance():
    """One local Ray instance of two CPUs for the tests of the Ray backend (``sim.parallel``),
    shut down at the end of the session; skips, saying why, without the optional extra."""
    ray = pytest.importorskip(
        "ray", reason='Ray is an optional extra (pip install -e ".[ray]"); the Ray backend tests need it'
    )
    from sim import parallel

    started = parallel.ray_init(2, None)
    yield ray
    if started:
        ray.shutdown()


def replay_test_flight(t, accel, cmd, pos, vel, rng, source: str) -> Flight:
    """A level flight for the gap replay's tests: ``imu`` (``accel`` and a small random gyro),
    ``esc.command`` and ``mocap`` (position, velocity, level attitude) on one clock ``t``."""
    q = np.tile([1.0, 0, 0, 0], (len(t), 1))
    return Flight(
        [
            Stream(
                "imu",
                t,
                {"accel": accel, "gyro": 0.01 * rng.standard_normal((len(t), 3))},
                {"accel": "m/s^2", "gyro": "rad/s"},
            ),
            Stream("esc", t, {"command": cmd}, {"command": "1"}),
            Stream(
                "mocap",
                t,
                {"position": pos, "velocity": vel, "q": q},
                {"position": "m", "velocity": "m/s", "q": "1"},
            ),
        ],
        {"source": source},
    )


def _yaw_quats(t: np.ndarray, rate_rad_s: float = 0.5) -> np.ndarray:
    """Level attitude yawing at a constant rate: q = (cos(psi/2), 0, 0, sin(psi/2))."""
    half = 0.5 * rate_rad_s * t
    return np.stack([np.cos(half), np.zeros_like(t), np.zeros_like(t), np.sin(half)], axis=1)


def _stream_fields(
    name: str, t: np.ndarray, rng: np.random.Generator, n_anemometers: int, t0: float, duration_s: float
) -> tuple[dict[str, np.ndarray], dict[str, FieldSpec]]:
    """Fields and specs of one stream of :func:`build_flight` on the clock ``t``."""
    n = t.size
    fields: dict[str, np.ndarray] = {}
    specs: dict[str, FieldSpec] = {}

    def add(key: str, values: np.ndarray, spec: FieldSpec) -> None:
        fields[key] = values
        specs[key] = spec

    if name == "imu":
        add(
            "accel",
            np.array([0.0, 0.0, -9.81]) + 0.05 * rng.normal(size=(n, 3)),
            FieldSpec("m/s^2", "frd"),
        )
        add("gyro", np.array([0.0, 0.0, 0.5]) + 0.01 * rng.normal(size=(n, 3)), FieldSpec("rad/s", "frd"))
    elif name == "mag":
        add(
            "field",
            np.tile([0.2, 0.0, 0.4], (n, 1)) + 0.001 * rng.normal(size=(n, 3)),
            FieldSpec("gauss", "frd"),
        )
    elif name == "baro":
        add("pressure", 101325.0 - 12.0 * t + rng.normal(size=n), FieldSpec("Pa"))
        add("temperature", (25.0 + 0.01 * rng.normal(size=n)).astype(np.float32), FieldSpec("degC"))
    elif name == "anemometer":
        add("flow", 0.3 * rng.normal(size=(n, n_anemometers)), FieldSpec("m/s", "sensor"))
    elif name == "esc":
        add(
            "command",
            np.clip(0.45 + 0.05 * rng.normal(size=(n, 4)), 0, 1),
            FieldSpec("1", "rotor", "hold"),
        )
    elif name == "battery":
        add("voltage", 16.0 - 0.01 * t, FieldSpec("V"))
        add("current", 8.0 + 0.1 * rng.normal(size=n), FieldSpec("A"))
    elif name == "attitude":
        add("q", _yaw_quats(t), FieldSpec("1", "body->ned", "quat"))
    elif name == "mocap":
        add("position", np.stack([t, 0.5 * t, -1.0 - 0 * t], axis=1), FieldSpec("m", "ned"))
        add("q", _yaw_quats(t), FieldSpec("1", "body->ned", "quat"))
    elif name == "truth":
        add("position", np.stack([t, 0.5 * t, -1.0 - 0 * t], axis=1), FieldSpec("m", "ned"))
        add("velocity", np.tile([1.0, 0.5, 0.0], (n, 1)), FieldSpec("m/s", "ned"))
        add("q", _yaw_quats(t), FieldSpec("1", "body->ned", "quat"))
        add("induced_flow", rng.normal(size=(n, n_anemometers, 3)), FieldSpec("m/s", "frd"))
        add("on_ground", t < t0 + 0.2 * duration_s, FieldSpec("bool", "", "hold"))
        add("phase", (t > t0 + 0.5 * duration_s).astype(np.int32), FieldSpec("label", "", "hold"))
    else:
        raise ValueError(f"build_flight: unknown stream {name!r}")
    return fields, specs


def build_flight(
    duration_s: float = 1.0,
    streams: Iterable[str] | None = None,
    seed: int = 0,
    t0: float = 0.0,
    rates_hz: dict[str, float] | None = None,
    n_anemometers: int = 4,
    metadata: dict | None = None,
) -> Flight:
    """A small valid flight with the named streams (default all of :data:`RATES_HZ`).

    Each clock starts at ``t0`` with a small per-stream offset, so streams are not aligned.
    """
    rng = np.random.default_rng(seed)
    rates = {**RATES_HZ, **(rates_hz or {})}
    names = list(RATES_HZ) if streams is None else list(streams)
    out = []
    for k, name in enumerate(names):
        rate = rates[name]
        n = max(2, int(round(duration_s * rate)))
        t = t0 + 1e-4 * k + np.arange(n) / rate
        fields, specs = _stream_fields(name, t, rng, n_anemometers, t0, duration_s)
        out.append(Stream(name, t, fields, specs))
    meta = {"source": "test", "seed": seed, "vehicle": {"mass_kg": 0.5, "arms_m": [0.1, 0.1]}}
    meta.update(metadata or {})
    return Flight(out, meta)


@pytest.fixture
def make_flight() -> Callable[..., Flight]:
    """The :func:`build_flight` function (call it with the arguments you need)."""
    return build_flight


def fly_crazyflie(cfg: dict | None = None, seed: int = 3, duration: float = 6.0):
    """One manual flight of the Crazyflie preset with the ``--config`` fragment ``cfg`` (a
    candidate's ``sim_config``), as ``aio generate --config`` flies it."""
    from sim.dataset import GenerateConfig, fly_one

    cfg = cfg or {}
    g = GenerateConfig(
        flights=1, duration=duration, seed=seed, plan="manual", effects=cfg.get("effects", ""),
        vehicle=cfg.get("vehicle", {}), arena=(6.0, 6.0, 3.0), vehicle_preset="crazyflie",
    )  # fmt: skip
    return fly_one(g, 0)


def crazypad_like(flight):
    """``flight`` as a CrazyPAD log holds it: motor commands, battery, and the state estimate's
    position, velocity and acceleration; no attitude quaternion, no IMU (the gap tests of the
    rotor candidates on the Crazyflie's channels)."""
    from flightlog import Flight
    from flightlog.stream import Stream

    mo = flight["mocap"]
    keep = {k: mo.fields[k] for k in ("position", "velocity", "acceleration") if k in mo.fields}
    streams = [flight["esc"], Stream("mocap", mo.t, keep, {k: mo.specs[k] for k in keep})]
    if "battery" in flight:
        streams.append(flight["battery"])
    return Flight(streams, flight.metadata)
