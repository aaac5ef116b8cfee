"""Reader for DIDO sequences (``data.hdf5``) into a :class:`~flightlog.flight.Flight`.

Source: Zhang et al., "DIDO: Deep Inertial Quadrotor Dynamical Odometry", RA-L 2022 (repository
zhangkunyi/DIDO): one ``data.hdf5`` per sequence, 400 Hz, in flight only. Datasets (the repository's
README): ``ts`` time; ``acc``, ``gyr`` IMU measurements; ``gt_p``, ``gt_v``, ``gt_q`` (w, x, y, z),
``gt_acc`` ground truth of the IMU frame in the gravity frame; ``gt_gyr`` ground-truth angular
velocity in the IMU frame; ``gt_alpha`` angular acceleration; ``meas_rpm`` rotor speeds;
``dynamic_params`` (nine numbers the README does not describe; kept in the metadata as given).

A DIDO file is told from a project flight file by its datasets: it has ``ts`` and ``acc``,
``gyr``, ``gt_*`` or ``meas_rpm`` at the root and no ``streams`` group (:func:`is_dido_file`);
``ts``, ``acc`` and ``gyr`` are required.

Conventions of the source and what this reader does with them
--------------------------------------------------------------
* Time ``ts``: UNIX time in seconds. Stream times are seconds from the first sample;
  ``metadata["time_origin_unix_s"]`` holds ``ts[0]``.
* Gravity (world) frame: z up (``gt_acc`` is about 0 in hover, ``gt_p`` z about 1 m). Taken as ENU
  and converted to NED with :func:`flightlog.frames.ned_from_enu`, ``(x, y, z) -> (y, x, -z)``.
* IMU/body frame: FLU (``acc`` is about +9.8 m/s^2 on z at hover: specific force, z up); converted
  to FRD with :func:`flightlog.frames.frd_from_flu`; so the specific force at rest reads
  (0, 0, -9.81) in FRD as the data model wants.
* ``gt_q``: (w, x, y, z), IMU frame -> gravity frame; converted with
  :func:`flightlog.frames.q_ned_frd_from_q_enu_flu`.
* ``gt_alpha``: angular acceleration in the body frame: on the shared sequences it equals the time
  derivative of ``gt_gyr`` to 1e-3 rad/s^2 rms (the derivative of the world-frame rate differs by
  0.02-1 rad/s^2), although the data set's README groups it with the gravity-frame values; so it
  is converted FLU -> FRD.
* ``meas_rpm``: rotor speeds in units of 1e4 rpm (about 1.45, i.e. 14 500 rpm, in hover); in some
  files a first column holds a timestamp (100 times ``ts``, the same clock) -- a 5-column array
  whose first column is within 1e-3 s of ``100 * ts`` has that column dropped. Stored as
  ``esc.rpm`` (rpm, one column per rotor, in the file's order). The source does not say which
  rotor each column is; ``metadata["motor_labels"]`` names them ``meas_rpm[1..4]`` (the rotor
  columns after a dropped timestamp) and ``metadata["motor_layout"]`` is None (unknown).

Streams
-------
========  ===================================================================================
``imu``   ``accel`` (specific force, m/s^2 FRD), ``gyro`` (rad/s FRD) from ``acc``, ``gyr``
``esc``   ``rpm`` (rpm), from ``meas_rpm``
``mocap`` ``position``, ``velocity``, ``acceleration`` (NED), ``q`` (FRD -> NED),
          ``angular_velocity``, ``angular_acceleration`` (FRD): DIDO's ground truth (``gt_*``,
          from motion capture); provenance in ``metadata["mocap_provenance"]``
========  ===================================================================================

Errors: a missing file, a file that is not HDF5 or lacks DIDO's datasets, datasets of mismatched
lengths or shapes, non-finite values, or time that does not strictly increase -> one
:class:`~flightlog.errors.FlightLogError` line naming the file.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .errors import FormatError, ValidationError
from .flight import Flight
from .frames import frd_from_flu, ned_from_enu, q_ned_frd_from_q_enu_flu
from .stream import FieldSpec, Stream

#: Datasets a DIDO file must have; it is recognised by ``ts`` plus any of :data:`DIDO_MARKERS`.
DIDO_SIGNATURE = ("ts", "acc", "gyr")
DIDO_MARKERS = ("acc", "gyr", "gt_p", "gt_q", "meas_rpm")
#: Ground-truth datasets used when present (name -> (mocap field, shape[1], kind)).
GT_DATASETS = {
    "gt_p": ("position", 3, "ned"),
    "gt_v": ("velocity", 3, "ned"),
    "gt_acc": ("acceleration", 3, "ned"),
    "gt_q": ("q", 4, "quat"),
    "gt_gyr": ("angular_velocity", 3, "frd"),
    "gt_alpha": ("angular_acceleration", 3, "frd"),
}
#: ``meas_rpm`` is stored in units of this many rpm.
RPM_SCALE = 1e4
#: A 5-column ``meas_rpm`` whose first column is ``RPM_STAMP_FACTOR * ts`` holds a timestamp.
RPM_STAMP_FACTOR = 100.0

_SPECS = {
    "position": FieldSpec("m", "ned"),
    "velocity": FieldSpec("m/s", "ned"),
    "acceleration": FieldSpec("m/s^2", "ned"),
    "q": FieldSpec("1", "body->ned", "quat"),
    "angular_velocity": FieldSpec("rad/s", "frd"),
    "angular_acceleration": FieldSpec("rad/s^2", "frd"),
}


def is_dido_file(h5: Any) -> bool:
    """True for an open h5py File with DIDO's root ``ts`` (and one of its other datasets) and no
    project ``streams`` group."""
    return "streams" not in h5 and "ts" in h5 and any(k in h5 for k in DIDO_MARKERS)


def _array(src: str, h5: Any, key: str, n: int | None, width: int | None) -> np.ndarray:
    try:
        a = np.asarray(h5[key][()], dtype=np.float64)
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise FormatError(f"{src}: cannot read dataset '{key}' ({exc})") from None
    if n is not None and (a.ndim == 0 or a.shape[0] != n):
        raise FormatError(f"{src}: dataset '{key}' has {a.shape[0] if a.ndim else 0} rows, 'ts' has {n}")
    if width is not None and (a.ndim != 2 or a.shape[1] != width):
        raise FormatError(f"{src}: dataset '{key}' has shape {a.shape}, expected (n, {width})")
    if not np.all(np.isfinite(a)):
        bad = np.flatnonzero(~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1))
        raise ValidationError(
            f"{src}: dataset '{key}' has non-finite values (NaN or inf) at row {int(bad[0])}, "
            f"{bad.size} rows in all"
        )
    return a


def read_dido(path: str | os.PathLike[str]) -> Flight:
    """Read one DIDO ``data.hdf5`` (see the module docstring for the mapping)."""
    import h5py

    src = str(path)
    try:
        h5 = h5py.File(path, "r")
    except FileNotFoundError:
        raise FormatError(f"{src}: no such file") from None
    except OSError as exc:
        raise FormatError(f"{src}: not a readable HDF5 file ({exc})") from None
    with h5:
        if not is_dido_file(h5):
            raise FormatError(f"{src}: not a DIDO file (needs root datasets ts and acc, gyr)")
        missing = [k for k in DIDO_SIGNATURE if k not in h5]
        if missing:
            raise FormatError(
                f"{src}: DIDO file without dataset{'s' if len(missing) > 1 else ''} {', '.join(missing)}"
            )
        ts = _array(src, h5, "ts", None, None).reshape(-1)
        n = ts.size
        if n < 2:
            raise FormatError(f"{src}: 'ts' has {n} samples")
        d = np.diff(ts)
        if not np.all(d > 0):
            i = int(np.flatnonzero(d <= 0)[0])
            raise ValidationError(
                f"{src}: 'ts' is not strictly increasing at row {i + 1} ({ts[i]!r} then {ts[i + 1]!r})"
            )
        t = ts - ts[0]
        notes: list[str] = []
        acc = _array(src, h5, "acc", n, 3)
        gyr = _array(src, h5, "gyr", n, 3)
        streams = [
            Stream(
                "imu",
                t,
                {"accel": frd_from_flu(acc), "gyro": frd_from_flu(gyr)},
                {"accel": FieldSpec("m/s^2", "frd"), "gyro": FieldSpec("rad/s", "frd")},
            )
        ]
        if "meas_rpm" in h5:
            rpm = _array(src, h5, "meas_rpm", n, None)
            if rpm.ndim != 2 or rpm.shape[1] not in (4, 5):
                raise FormatError(
                    f"{src}: dataset 'meas_rpm' has shape {rpm.shape}, expected (n, 4) or (n, 5)"
                )
            if rpm.shape[1] == 5:
                lag = rpm[:, 0] / RPM_STAMP_FACTOR - ts
                if np.max(np.abs(lag)) > 1e-3:
                    raise FormatError(
                        f"{src}: 'meas_rpm' has 5 columns but the first is not a timestamp "
                        f"({RPM_STAMP_FACTOR:g} * ts, off by up to {np.max(np.abs(lag)):.3g} s)"
                    )
                notes.append(
                    f"meas_rpm: first column is a timestamp ({RPM_STAMP_FACTOR:g} * ts, within "
                    f"{np.max(np.abs(lag)):.2g} s); dropped"
                )
                rpm = rpm[:, 1:]
            streams.append(Stream("esc", t, {"rpm": rpm * RPM_SCALE}, {"rpm": FieldSpec("rpm", "rotor")}))
            notes.append(f"esc.rpm = meas_rpm * {RPM_SCALE:g}")
        else:
            notes.append("no meas_rpm dataset: no esc stream")
        gt: dict[str, np.ndarray] = {}
        for key, (field, width, kind) in GT_DATASETS.items():
            if key not in h5:
                continue
            a = _array(src, h5, key, n, width)
            if kind == "ned":
                gt[field] = ned_from_enu(a)
            elif kind == "frd":
                gt[field] = frd_from_flu(a)
            else:
                norm = np.linalg.norm(a, axis=1)
                if np.any(np.abs(norm - 1.0) > 1e-3):
                    i = int(np.flatnonzero(np.abs(norm - 1.0) > 1e-3)[0])
                    raise FormatError(f"{src}: 'gt_q' row {i} has norm {norm[i]:.4f}, not a unit quaternion")
                gt[field] = q_ned_frd_from_q_enu_flu(a / norm[:, None])
        if gt:
            streams.append(Stream("mocap", t, gt, {k: _SPECS[k] for k in gt}))
        else:
            notes.append("no gt_* dataset: no mocap stream")
        params = (
            np.asarray(h5["dynamic_params"][()], dtype=np.float64).ravel().tolist()
            if "dynamic_params" in h5
            else None
        )
    meta: dict[str, Any] = {
        "source": src,
        "format": "dido-hdf5",
        "reader": "flightlog.dido.read_dido",
        "dataset": "DIDO (Zhang et al., RA-L 2022)",
        "time_reference": "seconds from the first sample; UNIX time = t + time_origin_unix_s",
        "time_origin_unix_s": float(ts[0]),
        "source_frames": {
            "world": "gravity frame, z up, taken as ENU; converted to NED by (x, y, z) -> (y, x, -z)",
            "body": "IMU frame FLU; converted to FRD by (x, y, z) -> (x, -y, -z)",
            "quaternion": "gt_q w, x, y, z IMU -> gravity frame; stored body FRD -> NED",
        },
        "mocap_provenance": "DIDO's ground truth (gt_p, gt_v, gt_q, gt_acc, gt_gyr, gt_alpha), "
        "from motion capture; real data, not simulator truth",
        "notes": notes,
        "t_start_s": 0.0,
        "t_end_s": float(t[-1]),
        "duration_s": float(t[-1]),
        "vehicle": {"name": "DIDO quadrotor"},
    }
    if params is not None:
        meta["dynamic_params"] = params
        meta["dynamic_params_note"] = "as stored in the file; the source does not document their meaning"
    esc = next((s for s in streams if s.name == "esc"), None)
    if esc is not None:
        n_rotors = np.asarray(esc.fields["rpm"]).reshape(len(esc.t), -1).shape[1]
        meta["motor_labels"] = [f"meas_rpm[{i + 1}]" for i in range(n_rotors)]
        meta["motor_layout"] = None
    return Flight(streams, meta)
