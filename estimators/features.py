"""Feature definitions of the three networks and their computation from a :class:`flightlog.Flight`.

A *feature definition* is a JSON-serialisable dict::

    {"name": "velocity", "version": 1, "rate_hz": 100.0, "window_s": 1.0,
     "inputs": [{"name": "anemometer.flow", "op": "bin_mean", "stream": "anemometer",
                 "field": "flow"}, ...],
     "target": {"op": "velocity_body"} | {"op": "acceleration_ned"} | {"op": "on_ground"}}

``inputs`` is an ordered list of named channels; each says which stream and field it reads and by
which operation (:data:`OPS`, a registry: a new way of computing a channel is one function and one
entry), optionally with ``columns`` (a subset of the field's columns) and ``"shift": "first"``
(subtract the channel's value at the first clock step). The input array of a network is the
concatenation of its channels' columns in that order.
Nothing here is simulator-specific: a real log with the same streams gives the same features
(targets need ``truth``; a real log's ground truth is ``mocap`` and is not used here).

The clock: 100 Hz
-----------------
All inputs are brought to one clock of ``rate_hz`` = 100 Hz, on the absolute grid ``t_k = k / rate``.
The paper's sensors run at 100 Hz (battery) to 800 Hz (ESC), with the anemometers at 500 Hz, IMU and
attitude at 400 Hz and the barometer at 200 Hz (Sec. V-B, Data Collection). 100 Hz is the slowest of
them, so no channel is invented between samples (the battery monitor gives one new sample per
step), and it keeps the networks' windows (1 s and 0.5 s, Sec. V-C) at 100 and 50 steps: a GRU
unrolled over 100 steps trains and runs on a small CPU, over 500-800 steps it would be 5-8 times
slower for signals whose useful bandwidth (motor lag 30-40 ms, vehicle dynamics a few Hz) lies far
below 50 Hz. The paper's kernels then span 50 ms (kernel 5) and 120 ms (kernel 12), the scale of
the motor time constant, which is what a denoising front end should see.

Downsampling is by the mean over each step (``bin_mean``): channel value at ``t_k`` = mean of the
stream's samples with ``t`` in ``(t_{k-1}, t_k]`` (a box anti-alias filter, causal, so the
streaming form computes the same numbers as samples arrive). A step with no sample holds the last
value. Quaternions are taken as the last sample at or before ``t_k`` (``last``), and the attitude
enters the acceleration network as the 9 entries of its rotation matrix (body FRD -> NED, row-major):
continuous, with no quaternion sign ambiguity and no yaw wrap.

The clock starts at the first grid point at or after the latest first sample of the streams read
and ends at the last grid point at or before the earliest last sample.

Targets (from ``truth``, at ``t_k``; from ``mocap`` in a log without simulator truth)
-------------------------------------------------------------------------------------
``velocity_body``: ``truth.velocity`` (NED) rotated into the body by ``truth.q`` (FRD);
``acceleration_ned``: ``truth.acceleration`` (NED, kinematic); ``on_ground``: ``truth.on_ground``.
Continuous targets are interpolated linearly (``q`` by slerp) at ``t_k``, the label is held.
A real log has no ``truth``: its ground truth is the ``mocap`` stream (issue 16), and the targets
come from there: ``mocap.velocity`` rotated by ``mocap.q``; ``mocap.acceleration`` (DIDO's
``gt_acc``) or else the central difference of ``mocap.velocity``; on-ground labels from motors and
height (:func:`ground_labels`, i.e. :mod:`flightlog.status_labels`). Which source each flight's
targets came from is kept with its features (``metadata[fid]["targets"]``,
:func:`target_sources`) and printed by ``aio train``.

Substitutes (real logs)
-----------------------
Real logs offer other inputs than the paper's testbed: rotor speed (``esc.rpm``) or motor PWM
(``esc.pwm``) instead of the ESC command, the log's ``mocap.q`` instead of an onboard ``attitude``
estimate, no anemometers, no battery monitor, no barometer, no IMU. :func:`apply_substitutes` rewrites a
definition for such choices (:data:`SUBSTITUTES`; ``aio train --features motors=rpm,attitude=mocap,
anemometer=none,battery=none``), and the choices are part of the definition saved with a model
(``"substitutes"``), so a model reads what it was trained on, and a flight that lacks one of its
inputs is refused with one error naming them (:func:`check_inputs`). A battery declared constant
(``battery=11.1:2.0``) becomes channels of op ``constant`` (the same input width as the paper's
definition, e.g. to fine-tune a model that read a battery); the streaming form does not take them.

Standardisation (:class:`Normaliser`): per-column mean and standard deviation of the inputs (and of
regression targets) over the train split's samples only; saved with the model.

Cache (:func:`dataset_features`): the per-flight arrays of one definition are cached beside the
dataset as ``<dataset>/.features/<key>.npz``; the key hashes the manifest's flight ids and SHA-256
checksums, the definition and :data:`FEATURES_CODE_VERSION`, so a changed flight or definition
makes a new entry. Written to a temporary name and renamed.
"""

from __future__ import annotations

import copy
import hashlib
import io
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from flightlog import Dataset, Flight
from flightlog.errors import FlightLogError, FormatError, MissingStreamError
from flightlog.pressure_altitude import altitude_from_pressure
from flightlog.resample import resample_field
from flightlog.storage import write_bytes_atomic

#: Bump when the computation of any op changes, so cached features are recomputed.
FEATURES_CODE_VERSION = 1
#: The clock of every default definition (see the module docstring).
DEFAULT_RATE_HZ = 100.0
#: Tolerance (in clock steps) when placing a sample time on the grid; keeps k/rate in bin k.
_GRID_EPS = 1e-6


class FeatureError(FlightLogError):
    """A feature definition is invalid, or a flight cannot give the features it asks for."""


# ----------------------------------------------------------------------------------- the grid
def bin_index(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """Clock step ``k`` of each sample time: the ``k`` with ``t`` in ``((k-1)/rate, k/rate]``."""
    return np.ceil(np.asarray(t, dtype=np.float64) * rate_hz - _GRID_EPS).astype(np.int64)


def clock_for(flight: Flight, streams: Sequence[str], rate_hz: float) -> np.ndarray:
    """Grid steps ``k`` (int64) on which every stream in ``streams`` has a sample at or before."""
    flight.require(*streams)
    first = max(float(flight[s].t[0]) for s in streams)
    last = min(float(flight[s].t[-1]) for s in streams)
    k0 = int(bin_index(np.array([first]), rate_hz)[0])
    k1 = int(np.floor(last * rate_hz + _GRID_EPS))
    if k1 < k0:
        src = flight.metadata.get("source", "flight")
        raise FeatureError(f"{src}: streams {list(streams)} do not overlap in time")
    return np.arange(k0, k1 + 1, dtype=np.int64)


def _bin_mean(t: np.ndarray, values: np.ndarray, k: np.ndarray, rate_hz: float) -> np.ndarray:
    """Mean of the samples in each step ``k`` (see module docstring); an empty step holds."""
    v = np.asarray(values, dtype=np.float64).reshape(len(t), -1)
    b = bin_index(t, rate_hz)
    # samples at or before the start of the clock belong to the first step's hold value only
    lo = np.searchsorted(b, k, side="left")
    hi = np.searchsorted(b, k, side="right")
    count = hi - lo
    mean = np.empty((len(k), v.shape[1]))
    full = count > 0
    if np.any(full):
        # sums over [lo, hi) of each non-empty step by one reduceat over (lo, hi) pairs (the odd
        # segments, between steps, are discarded): exact per-step sums, no cumulative rounding
        padded = np.concatenate([v, np.zeros((1, v.shape[1]))], axis=0)
        edges = np.stack([lo[full], hi[full]], axis=1).reshape(-1)
        sums = np.add.reduceat(padded, edges, axis=0)[::2]
        mean[full] = sums / count[full][:, None]
    empty = ~full
    if np.any(empty):
        last = np.clip(hi - 1, 0, len(t) - 1)  # last sample at or before t_k
        mean[empty] = v[last[empty]]
    return mean


def _last(t: np.ndarray, values: np.ndarray, k: np.ndarray, rate_hz: float) -> np.ndarray:
    b = bin_index(t, rate_hz)
    hi = np.searchsorted(b, k, side="right")
    return np.asarray(values, dtype=np.float64).reshape(len(t), -1)[np.clip(hi - 1, 0, len(t) - 1)]


# ------------------------------------------------------------------------------ channel ops
#: An op maps a stream's sample times ``t`` (m,), the channel's field columns ``v`` (m, cols),
#: the clock steps ``k`` and the rate to an (n, columns) float64 array. Ops see arrays only, so the
#: streaming form (:mod:`estimators.inference`) calls the same functions on its buffered samples.
Op = Callable[[np.ndarray, np.ndarray, np.ndarray, float], np.ndarray]


def channel_samples(flight: Flight, spec: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Sample times and the selected columns (all, or ``columns``) of a channel's field."""
    stream, field = spec["stream"], spec["field"]
    flight.require(f"{stream}.{field}")
    s = flight[stream]
    v = np.asarray(s[field], dtype=np.float64).reshape(len(s), -1)
    cols = spec.get("columns")
    src = flight.metadata.get("source", "flight")
    if cols is not None:
        if max(cols) >= v.shape[1]:
            raise FeatureError(
                f"{src}: channel '{spec['name']}' needs columns {cols} of {stream}.{field}, "
                f"which has {v.shape[1]}"
            )
        v = v[:, cols]
    elif v.shape[1] != 1:
        raise FeatureError(
            f"{src}: channel '{spec['name']}' reads {stream}.{field} as a scalar, but it has "
            f"{v.shape[1]} columns (list them in 'columns')"
        )
    return s.t, v


def op_bin_mean(t, v, k, rate_hz):
    """The field's columns (all, or ``columns``), mean over each clock step."""
    return _bin_mean(t, v, k, rate_hz)


def op_mean_columns(t, v, k, rate_hz):
    """Mean across the listed columns, then the step mean (one column)."""
    return _bin_mean(t, v.mean(axis=1, keepdims=True), k, rate_hz)


def op_diff_columns(t, v, k, rate_hz):
    """``columns[0] - columns[1]``, then the step mean (one column)."""
    return _bin_mean(t, v[:, :1] - v[:, 1:2], k, rate_hz)


def op_norm(t, v, k, rate_hz):
    """Euclidean norm of the vector at each sample, then the step mean (one column)."""
    return _bin_mean(t, np.linalg.norm(v, axis=1, keepdims=True), k, rate_hz)


def op_rotation_matrix(t, v, k, rate_hz):
    """The last quaternion (w, x, y, z, body->NED) of each step as its 9 matrix entries, row-major."""
    q = _last(t, v, k, rate_hz)
    return Rotation.from_quat(q, scalar_first=True).as_matrix().reshape(len(k), 9)


def op_pressure_altitude(t, v, k, rate_hz):
    """Height (m, up) from the pressure by the paper's formula (``flightlog.pressure_altitude``,
    ISA sea-level reference), step mean. With ``"shift": "first"`` in the channel (the default
    status definition) the first clock step is subtracted, as the paper does."""
    if np.any(~(v > 0)):
        raise FeatureError("pressure_altitude: non-positive pressures")
    return _bin_mean(t, altitude_from_pressure(v), k, rate_hz)


#: op name -> function. A new way of computing a channel is one function and one entry here.
OPS: dict[str, Op] = {
    "bin_mean": op_bin_mean,
    "mean_columns": op_mean_columns,
    "diff_columns": op_diff_columns,
    "norm": op_norm,
    "rotation_matrix": op_rotation_matrix,
    "pressure_altitude": op_pressure_altitude,
}


# ---------------------------------------------------------------------------------- targets
def _src(flight: Flight) -> str:
    return str(flight.metadata.get("source", "flight"))


def _has(flight: Flight, need: str) -> bool:
    name, _, fld = need.partition(".")
    return name in flight.streams and (not fld or fld in flight.streams[name].fields)


def target_velocity_body(flight: Flight, t: np.ndarray) -> np.ndarray:
    """``truth.velocity`` (NED) rotated into the body (FRD) by ``truth.q``, at ``t``; a log without
    simulator truth: ``mocap.velocity`` rotated by ``mocap.q``."""
    src = "truth" if _has(flight, "truth.velocity") else "mocap"
    flight.require(f"{src}.velocity", f"{src}.q")
    tr = flight[src]
    v = resample_field(tr.t, tr["velocity"], t, "linear")
    q = resample_field(tr.t, tr["q"], t, "quat")
    return Rotation.from_quat(q, scalar_first=True).apply(v, inverse=True)


def target_acceleration_ned(flight: Flight, t: np.ndarray) -> np.ndarray:
    """``truth.acceleration`` (kinematic, NED), at ``t``. A log without simulator truth:
    ``mocap.acceleration`` where the source gives it (DIDO's ``gt_acc``), else the central
    difference of ``mocap.velocity`` (``numpy.gradient`` on the mocap's own times)."""
    for need in ("truth.acceleration", "mocap.acceleration"):
        if _has(flight, need):
            s = flight[need.split(".")[0]]
            return resample_field(s.t, s["acceleration"], t, "linear").reshape(len(t), 3)
    if _has(flight, "mocap.velocity"):
        s = flight["mocap"]
        a = np.gradient(np.asarray(s["velocity"], np.float64), s.t, axis=0)
        return resample_field(s.t, a, t, "linear").reshape(len(t), 3)
    flight.require("truth.acceleration")  # raises, naming what is missing
    raise AssertionError  # pragma: no cover


def ground_labels(flight: Flight, t: np.ndarray) -> np.ndarray:
    """On-ground labels (0/1) at ``t`` of a log without simulator truth, from motors and height:
    :func:`flightlog.status_labels.status_labels` (the one rule the evaluation uses too; its
    docstring gives the thresholds and their sources), as a :class:`MissingStreamError` when the
    log has neither a position nor motors."""
    from flightlog.status_labels import status_labels

    try:
        return status_labels(flight, np.asarray(t, np.float64)).on_ground.astype(np.float64)
    except ValueError as exc:
        raise MissingStreamError(f"{exc} (on-ground labels of the features)") from None


def target_on_ground(flight: Flight, t: np.ndarray) -> np.ndarray:
    """``truth.on_ground`` held at ``t``, as 0/1 (one column); a log without simulator truth: the
    labels from motors and height (:func:`ground_labels`)."""
    if not _has(flight, "truth.on_ground"):
        return ground_labels(flight, t).reshape(-1, 1)
    tr = flight["truth"]
    return resample_field(tr.t, np.asarray(tr["on_ground"]).astype(np.float64), t, "hold").reshape(-1, 1)


def target_sources(flight: Flight, target_op: str) -> dict[str, str]:
    """Where the targets of a flight come from: ``{"target": ..., "on_ground": ...}``, e.g.
    ``truth.acceleration`` or ``mocap.acceleration`` / ``labels from motors and height``."""
    if target_op == "velocity_body":
        tgt = "truth.velocity" if _has(flight, "truth.velocity") else "mocap.velocity (rotated by mocap.q)"
    elif target_op == "acceleration_ned":
        tgt = next(
            (n for n in ("truth.acceleration", "mocap.acceleration") if _has(flight, n)),
            "mocap.velocity (differentiated)",
        )
    else:
        tgt = ""
    if _has(flight, "truth.on_ground"):
        og = "truth.on_ground"
    else:
        from flightlog.status_labels import status_labels

        try:
            og = f"labels from {status_labels(flight).source}"
        except ValueError:
            og = "no labels (neither mocap.position nor motors)"
    if target_op == "on_ground":
        tgt = og
    return {"target": tgt, "on_ground": og}


TARGETS: dict[str, Callable[[Flight, np.ndarray], np.ndarray]] = {
    "velocity_body": target_velocity_body,
    "acceleration_ned": target_acceleration_ned,
    "on_ground": target_on_ground,
}


# ------------------------------------------------------------------------------ definitions
def _ch(name: str, op: str, stream: str, field: str, columns: list[int] | None = None) -> dict[str, Any]:
    d: dict[str, Any] = {"name": name, "op": op, "stream": stream, "field": field}
    if columns is not None:
        d["columns"] = columns
    return d


#: The paper's three input sets (Sec. III-B/C/D). Anemometer columns 2 and 3 are the two vertical
#: channels of the testbed's mounting (``anemometer_axes_frd`` in ``assets/quadrotor.toml``).
DEFINITIONS: dict[str, dict[str, Any]] = {
    "velocity": {
        "name": "velocity",
        "version": 1,
        "rate_hz": DEFAULT_RATE_HZ,
        "window_s": 1.0,
        "inputs": [
            _ch("anemometer.flow", "bin_mean", "anemometer", "flow", [0, 1, 2, 3]),
            _ch("imu.gyro", "bin_mean", "imu", "gyro", [0, 1, 2]),
        ],
        "target": {"op": "velocity_body", "unit": "m/s", "frame": "frd"},
    },
    "acceleration": {
        "name": "acceleration",
        "version": 1,
        "rate_hz": DEFAULT_RATE_HZ,
        "window_s": 0.5,
        "inputs": [
            _ch("anemometer.flow", "bin_mean", "anemometer", "flow", [0, 1, 2, 3]),
            _ch("esc.command", "bin_mean", "esc", "command", [0, 1, 2, 3]),
            _ch("attitude.R", "rotation_matrix", "attitude", "q", [0, 1, 2, 3]),
            _ch("battery.voltage", "bin_mean", "battery", "voltage"),
            _ch("battery.current", "bin_mean", "battery", "current"),
        ],
        "target": {"op": "acceleration_ned", "unit": "m/s^2", "frame": "ned"},
    },
    "status": {
        "name": "status",
        "version": 1,
        "rate_hz": DEFAULT_RATE_HZ,
        "window_s": 0.5,
        "inputs": [
            _ch("anemometer.vertical_mean", "mean_columns", "anemometer", "flow", [2, 3]),
            _ch("anemometer.vertical_diff", "diff_columns", "anemometer", "flow", [2, 3]),
            _ch("esc.command_mean", "mean_columns", "esc", "command", [0, 1, 2, 3]),
            _ch("battery.voltage", "bin_mean", "battery", "voltage"),
            _ch("battery.current", "bin_mean", "battery", "current"),
            {**_ch("baro.altitude", "pressure_altitude", "baro", "pressure"), "shift": "first"},
            _ch("imu.accel_norm", "norm", "imu", "accel", [0, 1, 2]),
            _ch("imu.gyro_norm", "norm", "imu", "gyro", [0, 1, 2]),
        ],
        "target": {"op": "on_ground", "unit": "1", "frame": ""},
    },
}


def get_definition(name: str) -> dict[str, Any]:
    """A deep copy of a default definition."""
    try:
        return copy.deepcopy(DEFINITIONS[name])
    except KeyError:
        raise FeatureError(f"no feature definition '{name}' (have {sorted(DEFINITIONS)})") from None


# ------------------------------------------------------------------------------ substitutes
#: The substitutes a definition accepts for inputs that real logs lack or offer differently
#: (issue 16): ``key -> {choice: description}``; the first choice of each key is the paper's input.
#: :func:`apply_substitutes` rewrites a definition accordingly and records the non-default choices
#: in its ``"substitutes"`` entry, so the saved feature definition of a model says what it reads.
SUBSTITUTES: dict[str, dict[str, str]] = {
    "motors": {
        "command": "ESC command 0..1 (esc.command), the paper's input",
        "rpm": "rotor speed in rpm (esc.rpm) instead of the ESC command",
        "pwm": "motor PWM (esc.pwm) instead of the ESC command",
        "none": "no motor input (status network only: NeuroMHE's PX4 exports carry no motors)",
    },
    "attitude": {
        "attitude": "the onboard attitude estimate (attitude.q), the paper's input",
        "mocap": "the log's ground-truth or external attitude (mocap.q)",
        "truth": "the simulator's true attitude (truth.q; simulated flights only)",
    },
    "anemometer": {
        "yes": "the anemometers (acceleration: raw flow; status: vertical mean and difference)",
        "none": "no anemometer inputs (the velocity network has no substitute for them)",
    },
    "battery": {
        "yes": "battery voltage and current",
        "none": "no battery inputs",
        "V:A": "declared constants, e.g. 11.1:2.0 (volts : amperes), as channels of op 'constant'",
    },
    "baro": {
        "yes": "the barometric altitude (status network)",
        "none": "no barometer input",
    },
    "imu": {
        "yes": "the accelerometer and gyro (status: their norms; velocity: the gyro)",
        "none": "no IMU inputs (CrazyPAD's motor logs; the velocity network keeps its gyro)",
    },
}
#: Which (stream, field) a choice reads in place of the paper's.
_MOTOR_FIELDS = {"command": "command", "rpm": "rpm", "pwm": "pwm"}
_ATTITUDE_STREAMS = {"attitude": "attitude", "mocap": "mocap", "truth": "truth"}


def parse_substitutes(text: str | Sequence[str] | Mapping[str, str] | None) -> dict[str, str]:
    """``"motors=rpm,attitude=mocap"`` (or several such strings, or a mapping) -> a checked dict."""
    if not text:
        return {}
    items: list[tuple[str, str]] = []
    if isinstance(text, Mapping):
        items = [(str(k), str(v)) for k, v in text.items()]
    else:
        parts = [text] if isinstance(text, str) else list(text)
        for part in parts:
            for item in str(part).split(","):
                item = item.strip()
                if not item:
                    continue
                key, eq, val = item.partition("=")
                if not eq:
                    raise FeatureError(f"features: {item!r} is not NAME=CHOICE (e.g. motors=rpm)")
                items.append((key.strip(), val.strip()))
    out: dict[str, str] = {}
    for key, val in items:
        if key not in SUBSTITUTES:
            raise FeatureError(f"features: unknown input {key!r} (have {', '.join(SUBSTITUTES)})")
        if key == "battery" and val not in SUBSTITUTES["battery"]:
            _battery_constants(val)  # raises unless "V:A"
        elif val not in SUBSTITUTES[key] or val == "V:A":
            raise FeatureError(
                f"features: {key}={val!r} is not one of {', '.join(c for c in SUBSTITUTES[key])}"
            )
        if key in out and out[key] != val:
            raise FeatureError(f"features: {key} given twice ({out[key]} and {val})")
        out[key] = val
    return out


def _battery_constants(val: str) -> tuple[float, float]:
    try:
        v, a = (float(x) for x in val.split(":"))
    except ValueError:
        raise FeatureError(
            f"features: battery={val!r} is not yes, none or VOLTS:AMPERES (e.g. battery=11.1:2.0)"
        ) from None
    if not (np.isfinite(v) and np.isfinite(a) and v > 0):
        raise FeatureError(f"features: battery={val!r}: the voltage must be positive and finite")
    return v, a


def apply_substitutes(defn: Mapping[str, Any], choices: Mapping[str, str] | str | None) -> dict[str, Any]:
    """A copy of ``defn`` reading the substitutes ``choices`` (:data:`SUBSTITUTES`).

    ``motors`` renames the ESC-command channels (``esc.command`` -> ``esc.rpm``,
    ``esc.command_mean`` -> ``esc.rpm_mean``) and reads the chosen field; ``attitude`` reads the
    chosen stream's ``q`` (the channel keeps its name ``attitude.R``); ``anemometer=none``,
    ``battery=none``, ``baro=none`` and ``motors=none`` (status network only) drop those channels;
    ``battery=V:A`` replaces them by constant channels (op ``constant``). Choices equal to the
    paper's inputs, or concerning inputs this definition does not read (``baro`` for the
    acceleration network), leave it as it is (the
    same hash, so the same cache and models); one set of choices thus serves every network. The
    choices that changed a channel are recorded as ``defn["substitutes"]``."""
    choices = parse_substitutes(choices)
    out = copy.deepcopy(dict(defn))
    prior = dict(out.get("substitutes") or {})
    changed = {k: v for k, v in choices.items() if v != next(iter(SUBSTITUTES[k]))}
    if not changed:
        return out
    for key in changed:
        if key in prior and prior[key] != changed[key]:
            raise FeatureError(
                f"feature definition {out['name']!r} already reads {key}={prior[key]}, not {changed[key]}"
            )
    inputs = []
    used: set[str] = set()  # the choices that changed a channel of this definition
    for ch in out["inputs"]:
        ch = dict(ch)
        stream, fld = ch.get("stream"), ch.get("field")
        if stream == "esc" and fld == "command" and changed.get("motors") == "none":
            if out["name"] != "status":
                raise FeatureError(
                    f"the {out['name']} network reads the motors and has no substitute for them (motors=none)"
                )
            used.add("motors")
            continue
        if stream == "esc" and fld == "command" and "motors" in changed:
            new = _MOTOR_FIELDS[changed["motors"]]
            ch["field"] = new
            ch["name"] = ch["name"].replace("esc.command", f"esc.{new}")
            used.add("motors")
        elif stream == "attitude" and fld == "q" and "attitude" in changed:
            ch["stream"] = _ATTITUDE_STREAMS[changed["attitude"]]
            used.add("attitude")
        elif stream == "anemometer" and changed.get("anemometer") == "none":
            used.add("anemometer")
            continue
        elif stream == "baro" and changed.get("baro") == "none":
            used.add("baro")
            continue
        elif stream == "imu" and changed.get("imu") == "none" and out["name"] != "velocity":
            used.add("imu")
            continue
        elif stream == "battery" and "battery" in changed:
            used.add("battery")
            if changed["battery"] == "none":
                continue
            volts, amps = _battery_constants(changed["battery"])
            ch = {
                "name": ch["name"],
                "op": "constant",
                "stream": "",
                "field": "",
                "value": [volts if fld == "voltage" else amps],
            }
        inputs.append(ch)
    if out["name"] == "velocity" and changed.get("anemometer") == "none":
        raise FeatureError(
            "the velocity network reads the anemometers and has no substitute for them "
            "(leave it out: --nets acceleration,status)"
        )
    if not inputs:
        raise FeatureError(f"feature definition {out['name']!r}: the substitutes {changed} leave no input")
    if not used:
        return out  # none of the choices concerns this network's inputs
    out["inputs"] = inputs
    out["substitutes"] = {**prior, **{k: v for k, v in changed.items() if k in used}}
    return out


def describe_substitutes(defn: Mapping[str, Any]) -> str:
    """``"motors=rpm, attitude=mocap"`` or ``"the paper's inputs"``."""
    subs = defn.get("substitutes") or {}
    return ", ".join(f"{k}={v}" for k, v in subs.items()) if subs else "the paper's inputs"


def missing_inputs(flight: Flight, defn: Mapping[str, Any]) -> list[str]:
    """The ``stream.field`` inputs of ``defn`` that ``flight`` lacks (constants need none)."""
    need = []
    for ch in defn["inputs"]:
        if ch["op"] == "constant":
            continue
        item = f"{ch['stream']}.{ch['field']}"
        if not _has(flight, item) and item not in need:
            need.append(item)
    return need


def check_inputs(flight: Flight, defn: Mapping[str, Any]) -> None:
    """One :class:`~flightlog.errors.MissingStreamError` naming every input of ``defn`` that the
    flight lacks, the substitutes the definition was built with, and what the flight offers."""
    need = missing_inputs(flight, defn)
    if not need:
        return
    offers = []
    for key, alts in (
        ("motors", ("esc.command", "esc.rpm", "esc.pwm")),
        ("attitude", ("attitude.q", "mocap.q", "truth.q")),
    ):
        have = [a for a in alts if _has(flight, a)]
        if have:
            offers.append(f"{key}: {', '.join(have)}")
    raise MissingStreamError(
        f"{_src(flight)}: lacks {', '.join(need)}, read by the {defn['name']} network's features "
        f"({describe_substitutes(defn)})"
        + (f"; the flight offers {'; '.join(offers)}" if offers else "")
        + f" (choose substitutes with aio train --features NAME=CHOICE, NAME one of {', '.join(SUBSTITUTES)})"
    )


def validate_definition(defn: Mapping[str, Any]) -> None:
    """Raise :class:`FeatureError` unless ``defn`` is a well-formed definition."""
    try:
        json.dumps(defn, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise FeatureError(f"feature definition is not JSON: {exc}") from None
    for key in ("name", "version", "rate_hz", "window_s", "inputs", "target"):
        if key not in defn:
            raise FeatureError(f"feature definition {defn.get('name', '?')!r} lacks '{key}'")
    if not (float(defn["rate_hz"]) > 0 and float(defn["window_s"]) > 0):
        raise FeatureError(f"feature definition {defn['name']!r}: rate and window must be positive")
    if not defn["inputs"]:
        raise FeatureError(f"feature definition {defn['name']!r}: no inputs")
    for ch in defn["inputs"]:
        for key in ("name", "op", "stream", "field"):
            if key not in ch:
                raise FeatureError(f"feature definition {defn['name']!r}: a channel lacks '{key}': {ch}")
        if ch["op"] == "constant":
            val = ch.get("value")
            if not isinstance(val, list) or not val or not all(isinstance(v, (int, float)) for v in val):
                raise FeatureError(f"channel '{ch['name']}': constant needs a list of numbers in 'value'")
            continue
        if ch["op"] not in OPS:
            raise FeatureError(f"channel '{ch['name']}': unknown op {ch['op']!r} (have {sorted(OPS)})")
        if ch["op"] == "diff_columns" and len(ch.get("columns") or []) != 2:
            raise FeatureError(f"channel '{ch['name']}': diff_columns needs exactly two columns")
        if ch["op"] == "rotation_matrix" and len(ch.get("columns") or []) != 4:
            raise FeatureError(f"channel '{ch['name']}': rotation_matrix needs the 4 quaternion columns")
        if ch["op"] in ("mean_columns", "norm") and not ch.get("columns"):
            raise FeatureError(f"channel '{ch['name']}': {ch['op']} needs 'columns'")
        if ch.get("shift") not in (None, "first"):
            raise FeatureError(f"channel '{ch['name']}': unknown shift {ch['shift']!r}")
    if defn["target"].get("op") not in TARGETS:
        raise FeatureError(f"feature definition {defn['name']!r}: unknown target {defn['target']}")


def window_length(defn: Mapping[str, Any]) -> int:
    """Samples per window: ``round(window_s * rate_hz)``."""
    return int(round(float(defn["window_s"]) * float(defn["rate_hz"])))


def definition_hash(defn: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a definition and the features code version."""
    text = json.dumps({"def": defn, "code": FEATURES_CODE_VERSION}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def needed_streams(defn: Mapping[str, Any]) -> list[str]:
    """The streams the inputs read, in first-use order."""
    out: list[str] = []
    for ch in defn["inputs"]:
        if ch["op"] != "constant" and ch["stream"] not in out:
            out.append(ch["stream"])
    return out


# ------------------------------------------------------------------------------- computation
@dataclass
class FlightFeatures:
    """One flight's features on the clock: ``t`` (n,), ``x`` (n, c) float32 inputs, ``y`` targets
    (n, k) or None, ``on_ground`` (n,) 0/1 from truth or None."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray | None
    on_ground: np.ndarray | None


def compute_inputs(
    flight: Flight, defn: Mapping[str, Any], steps: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Times ``t`` (n,) and inputs (n, c) float64 of a flight (no truth needed), on the clock steps
    ``steps`` (default :func:`clock_for` the definition's streams)."""
    validate_definition(defn)
    check_inputs(flight, defn)
    rate = float(defn["rate_hz"])
    k = clock_for(flight, needed_streams(defn), rate) if steps is None else np.asarray(steps, dtype=np.int64)
    cols = []
    for ch in defn["inputs"]:
        if ch["op"] == "constant":  # a declared value in place of an input the flight lacks
            cols.append(np.tile(np.asarray(ch["value"], dtype=np.float64), (len(k), 1)))
            continue
        try:
            t, v = channel_samples(flight, ch)
        except MissingStreamError as exc:
            raise MissingStreamError(f"{exc} (needed by feature channel '{ch['name']}')") from None
        try:
            col = OPS[ch["op"]](t, v, k, rate)
        except FeatureError as exc:
            src = flight.metadata.get("source", "flight")
            raise FeatureError(f"{src}: channel '{ch['name']}': {exc}") from None
        if ch.get("shift") == "first":
            col = col - col[:1]
        cols.append(col)
    return k / rate, np.concatenate(cols, axis=1)


def compute_flight(flight: Flight, defn: Mapping[str, Any], targets: bool = True) -> FlightFeatures:
    """Inputs, and with ``targets`` the truth targets and the on-ground flag, of one flight."""
    t, x = compute_inputs(flight, defn)
    y = og = None
    if targets:
        y = TARGETS[defn["target"]["op"]](flight, t)
        og = target_on_ground(flight, t)[:, 0]
    return FlightFeatures(t, x.astype(np.float32), None if y is None else y.astype(np.float32), og)


def channel_width(ch: Mapping[str, Any]) -> int:
    """Columns a channel contributes (fixed by the definition: ``columns`` or a scalar field)."""
    if ch["op"] in ("mean_columns", "diff_columns", "norm", "pressure_altitude"):
        return 1
    if ch["op"] == "rotation_matrix":
        return 9
    if ch["op"] == "constant":
        return len(ch["value"])
    return len(ch["columns"]) if ch.get("columns") is not None else 1


def channel_names(defn: Mapping[str, Any]) -> list[str]:
    """Column names of the input array: the channel name, with ``[i]`` for multi-column channels."""
    names: list[str] = []
    for ch in defn["inputs"]:
        w = channel_width(ch)
        names += [ch["name"]] if w == 1 else [f"{ch['name']}[{i}]" for i in range(w)]
    return names


# ------------------------------------------------------------------------------ normaliser
@dataclass
class Normaliser:
    """Per-column standardisation ``(v - mean) / std``; ``std`` floored at 1e-6 of the scale."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, arrays: Sequence[np.ndarray]) -> Normaliser:
        a = np.concatenate([np.asarray(x, dtype=np.float64) for x in arrays], axis=0)
        mean = a.mean(axis=0)
        std = a.std(axis=0)
        std = np.where(std > 1e-9, std, 1.0)
        return cls(mean, std)

    def apply(self, x: np.ndarray) -> np.ndarray:
        return ((np.asarray(x, dtype=np.float64) - self.mean) / self.std).astype(np.float32)

    def invert(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z, dtype=np.float64) * self.std + self.mean

    def to_dict(self) -> dict[str, list[float]]:
        return {"mean": [float(v) for v in self.mean], "std": [float(v) for v in self.std]}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], width: int | None = None, where: str = "") -> Normaliser:
        try:
            mean = np.asarray(d["mean"], dtype=np.float64)
            std = np.asarray(d["std"], dtype=np.float64)
        except (KeyError, TypeError, ValueError):
            raise FormatError(f"{where} is invalid") from None
        if mean.ndim != 1 or mean.shape != std.shape or not np.all(np.isfinite(mean)) or np.any(~(std > 0)):
            raise FormatError(f"{where} is invalid (shape or values)")
        if width is not None and mean.size != width:
            raise FormatError(f"{where} has {mean.size} columns, the network reads {width}")
        return cls(mean, std)


# ---------------------------------------------------------------------------------- caching
def dataset_key(ds: Dataset, defn: Mapping[str, Any]) -> str:
    """Cache key: hash of the manifest's (id, sha256) pairs and the definition hash."""
    pairs = sorted((e["id"], e["sha256"]) for e in ds.entries)
    text = json.dumps({"flights": pairs, "def": definition_hash(defn)}, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def manifest_hash(ds: Dataset) -> str:
    """SHA-256 of the manifest's (id, split, sha256) triples: identifies the data a model saw."""
    triples = sorted((e["id"], e["split"], e["sha256"]) for e in ds.entries)
    return hashlib.sha256(json.dumps(triples, separators=(",", ":")).encode()).hexdigest()


#: What of a flight's metadata the cache keeps (the baselines read the vehicle parameters).
_META_KEYS = ("source", "vehicle")


def _save_npz_atomic(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes_atomic(path, buf.getvalue())


@dataclass
class DatasetFeatures:
    """Per-flight features of one definition over a whole dataset."""

    definition: dict[str, Any]
    flights: dict[str, FlightFeatures]
    splits: dict[str, str]  # flight id -> split
    metadata: dict[str, dict[str, Any]]  # flight id -> the kept metadata
    cache_path: Path | None = None
    from_cache: bool = False

    def ids(self, split: str) -> list[str]:
        return sorted(fid for fid, s in self.splits.items() if s == split)


def dataset_features(
    ds: Dataset, defn: Mapping[str, Any], cache: bool = True, progress: Callable[[str], None] | None = None
) -> DatasetFeatures:
    """Features of every flight of ``ds`` with targets; read from / written to the cache."""
    validate_definition(defn)
    defn = json.loads(json.dumps(defn))
    path = ds.root / ".features" / f"{dataset_key(ds, defn)}.npz"
    splits = {e["id"]: e["split"] for e in ds.entries}
    if cache and path.is_file():
        try:
            return _load_cache(path, defn, splits)
        except (OSError, ValueError, KeyError, FormatError):
            pass  # unreadable cache entry: recompute and overwrite
    flights: dict[str, FlightFeatures] = {}
    meta: dict[str, dict[str, Any]] = {}
    for fid in ds.ids():
        if progress:
            progress(fid)
        f = ds.load(fid)
        try:
            flights[fid] = compute_flight(f, defn)
        except FlightLogError as exc:
            raise type(exc)(f"{ds.path(fid)}: {exc}") from None
        meta[fid] = {k: f.metadata[k] for k in _META_KEYS if k in f.metadata}
        meta[fid]["targets"] = target_sources(f, defn["target"]["op"])
    out = DatasetFeatures(defn, flights, splits, meta, path, False)
    if cache:
        arrays: dict[str, np.ndarray] = {"definition": np.array(json.dumps(defn))}
        for fid, ff in flights.items():
            arrays[f"{fid}/t"] = ff.t
            arrays[f"{fid}/x"] = ff.x
            arrays[f"{fid}/y"] = ff.y
            arrays[f"{fid}/on_ground"] = ff.on_ground
            arrays[f"{fid}/meta"] = np.array(json.dumps(meta[fid]))
        try:
            _save_npz_atomic(path, arrays)
        except OSError:
            out.cache_path = None  # a read-only dataset folder: features are just not cached
    return out


def _load_cache(path: Path, defn: Mapping[str, Any], splits: Mapping[str, str]) -> DatasetFeatures:
    with np.load(path, allow_pickle=False) as z:
        if json.loads(str(z["definition"])) != defn:
            raise FormatError(f"{path}: cached definition differs")
        flights, meta = {}, {}
        for fid in splits:
            flights[fid] = FlightFeatures(z[f"{fid}/t"], z[f"{fid}/x"], z[f"{fid}/y"], z[f"{fid}/on_ground"])
            meta[fid] = json.loads(str(z[f"{fid}/meta"]))
    return DatasetFeatures(dict(defn), flights, dict(splits), meta, path, True)


__all__ = [
    "DEFINITIONS",
    "SUBSTITUTES",
    "apply_substitutes",
    "check_inputs",
    "describe_substitutes",
    "ground_labels",
    "missing_inputs",
    "parse_substitutes",
    "target_sources",
    "DatasetFeatures",
    "FeatureError",
    "FlightFeatures",
    "Normaliser",
    "OPS",
    "TARGETS",
    "compute_flight",
    "compute_inputs",
    "dataset_features",
    "definition_hash",
    "get_definition",
    "manifest_hash",
    "validate_definition",
    "window_length",
]
