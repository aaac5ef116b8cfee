"""Reader for the Neural-Fly experiment CSVs into a :class:`~flightlog.flight.Flight`.

Source: O'Connell, Shi et al., "Neural-Fly enables rapid learning for agile flight in strong
winds", Science Robotics 2022 (repository aerorobotics/neural-fly, ``data/experiment``): one CSV
per flight, 50 Hz, a custom PX4 quadrotor flying a figure-8 in front of a fan array. Columns (the
first, unnamed, is a row index): ``t, p, p_d, v, v_d, q, R, w, T_sp, q_sp, hover_throttle, fa,
pwm``; vectors are written as bracketed lists.

Conventions of the source and what this reader does with them
--------------------------------------------------------------
* Time ``t``: seconds from the start of the flight (0 at the first row); kept as is.
* World frame: z up (``p`` z is about 2 m in flight). It is taken as ENU (x east, y north, z up),
  as the project's simulator does for its z-up frames, and converted to NED with
  :func:`flightlog.frames.ned_from_enu`: ``(x, y, z)_ENU -> (y, x, -z)_NED``. The motion-capture
  frame is not geo-referenced, so "north" is the source's y axis.
* Body frame: FLU (x forward, y left, z up, thrust along +z), converted to FRD with
  :func:`flightlog.frames.frd_from_flu`. Checked on the nine flights
  (``tests/test_real_readers.py``): ``w`` integrates to the change of ``q`` with gain 1.00 on the
  tilt axes, and the thrust tilted by ``q`` follows the acceleration from ``v``.
* Attitude ``q``: scalar-last (x, y, z, w), rotating body vectors into the world frame; ``R`` is the
  same rotation as a matrix (the reader checks that they agree, to 1e-3, and records the largest
  difference). Converted to (w, x, y, z) body FRD -> NED with
  :func:`flightlog.frames.q_ned_frd_from_q_enu_flu`.
* ``w``: body angular velocity (rad/s, FLU) as logged (the source does not say whether raw gyro or
  the flight controller's filtered rate); there is no accelerometer, barometer or battery column.
* ``pwm``: four motor commands in the flight controller's output units. The source does not state
  their range; on the nine shared flights the mean of the four fits ``115 + 1870 * T_sp`` (T_sp the
  normalised collective thrust set point, 0..1) with correlation 0.99, i.e. a 0..2000 scale, so
  ``command = pwm / 2000`` clipped to [0, 1]; the raw values are kept in ``esc.pwm``. The
  source does not give the motor order; the vehicle runs PX4, so the columns are taken as PX4's
  outputs 1-4 of a quad-x frame (front-right, rear-left, front-left, rear-right; an assumption):
  ``metadata["motor_labels"] = ["pwm[0]", ..., "pwm[3]"]`` and ``metadata["motor_layout"]``.
* ``fa``: the residual aerodynamic force the Neural-Fly authors computed (N, world frame).

Streams
-------
* ``mocap``: ``position`` (m NED), ``velocity`` (m/s NED), ``q`` (body FRD -> NED): the state as
  logged by the Neural-Fly controller (the shared files do not say whether it is raw motion
  capture or an onboard estimate fused with it);
  provenance in ``metadata["mocap_provenance"]``.
* ``imu``: ``gyro`` only (rad/s FRD), from ``w``.
* ``esc``: ``command`` (0..1, ``pwm / 2000``), ``pwm`` (raw, unit "1").
* ``setpoint``: ``position``, ``velocity`` (NED), ``q`` (FRD -> NED), ``thrust`` (0..1, ``T_sp``),
  ``hover_throttle`` (0..1), ``residual_force`` (N NED, from ``fa``).

The wind speed and controller come from the file name (``nowind`` 0 m/s, ``35wind`` 4.2 m/s,
``70wind`` 8.5 m/s; ``baseline``, ``indi``, ``L1``) into ``metadata["wind_speed_m_s"]`` and
``metadata["controller"]`` when the name says so.

Errors: a missing or truncated file, a missing column, a cell that is not a number or list,
non-finite values or time that does not strictly increase -> one
:class:`~flightlog.errors.FlightLogError` line naming the file.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ._csv import Table, check_time
from .errors import FormatError
from .flight import Flight
from .frames import frd_from_flu, ned_from_enu, q_ned_frd_from_q_enu_flu, rotation_from_wxyz, wxyz_from_xyzw
from .stream import FieldSpec, Stream

#: Columns that identify a Neural-Fly CSV (the header's named columns).
SIGNATURE_COLUMNS = ("t", "p", "v", "q")
#: Columns this reader needs.
NEURALFLY_COLUMNS = ("t", "p", "v", "q", "w", "pwm")
#: Optional columns this reader uses when present.
OPTIONAL_COLUMNS = ("p_d", "v_d", "q_sp", "T_sp", "hover_throttle", "fa", "R")
#: ``command = pwm / PWM_FULL_SCALE`` (see the module docstring for where 2000 comes from).
PWM_FULL_SCALE = 2000.0
#: Fan-array wind speed by file-name tag (README of the shared set, from the Neural-Fly paper).
WIND_TAGS = {"nowind": 0.0, "35wind": 4.2, "70wind": 8.5}
#: Largest allowed disagreement between ``R`` and the matrix of ``q``.
R_Q_TOLERANCE = 1e-3

_POS = FieldSpec("m", "ned")
_VEL = FieldSpec("m/s", "ned")
_QUAT = FieldSpec("1", "body->ned", "quat")
_GYRO = FieldSpec("rad/s", "frd")
_CMD = FieldSpec("1", "rotor", "hold")
_RATIO = FieldSpec("1", "", "hold")
_FORCE = FieldSpec("N", "ned")


def is_neuralfly_header(header: list[str]) -> bool:
    """True when a CSV header has the Neural-Fly state columns (``t, p, v, q``)."""
    return set(SIGNATURE_COLUMNS) <= set(header)


def _quat_ned(q_xyzw: np.ndarray) -> np.ndarray:
    q = wxyz_from_xyzw(q_xyzw)
    return q_ned_frd_from_q_enu_flu(q / np.linalg.norm(q, axis=1, keepdims=True))


def read_neuralfly(path: str | os.PathLike[str]) -> Flight:
    """Read one Neural-Fly experiment CSV (see the module docstring for the mapping)."""
    src = str(path)
    tab = Table(path)
    tab.require(NEURALFLY_COLUMNS, "a Neural-Fly CSV needs t, p, v, q, w, pwm")
    t = tab.column("t")
    check_time(src, "t", t)
    p = tab.vectors("p")
    v = tab.vectors("v")
    q = tab.vectors("q")
    w = tab.vectors("w")
    pwm = tab.vectors("pwm")
    for name, arr, k in (("p", p, 3), ("v", v, 3), ("q", q, 4), ("w", w, 3)):
        if arr.shape[1] != k:
            raise FormatError(f"{src}: column '{name}' has {arr.shape[1]} numbers per row, expected {k}")
    norm = np.linalg.norm(q, axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-2):
        i = int(np.flatnonzero(np.abs(norm - 1.0) > 1e-2)[0])
        raise FormatError(
            f"{src}: line {i + 2}: quaternion 'q' has norm {norm[i]:.4f}, not a unit quaternion"
        )
    notes: list[str] = []
    q_ned = _quat_ned(q)
    r_err = None
    if "R" in tab:
        rm = tab.vectors("R")
        if rm.shape[1] == 9:
            r_err = float(
                np.max(np.abs(rotation_from_wxyz(wxyz_from_xyzw(q)).as_matrix().reshape(-1, 9) - rm))
            )
            if r_err > R_Q_TOLERANCE:
                raise FormatError(
                    f"{src}: columns 'q' (read as x,y,z,w) and 'R' disagree by {r_err:.3g}; "
                    "not the Neural-Fly convention"
                )
    streams = [
        Stream(
            "mocap",
            t,
            {"position": ned_from_enu(p), "velocity": ned_from_enu(v), "q": q_ned},
            {"position": _POS, "velocity": _VEL, "q": _QUAT},
        ),
        Stream("imu", t, {"gyro": frd_from_flu(w)}, {"gyro": _GYRO}),
    ]
    cmd = pwm / PWM_FULL_SCALE
    clipped = int(np.count_nonzero((cmd < 0) | (cmd > 1)))
    streams.append(
        Stream("esc", t, {"command": np.clip(cmd, 0.0, 1.0), "pwm": pwm}, {"command": _CMD, "pwm": _CMD})
    )
    notes.append(f"esc.command = pwm / {PWM_FULL_SCALE:g} clipped to [0, 1] ({clipped} values clipped)")
    sp_fields: dict[str, np.ndarray] = {}
    sp_specs: dict[str, FieldSpec] = {}
    if "p_d" in tab:
        sp_fields["position"], sp_specs["position"] = ned_from_enu(tab.vectors("p_d")), _POS
    if "v_d" in tab:
        sp_fields["velocity"], sp_specs["velocity"] = ned_from_enu(tab.vectors("v_d")), _VEL
    if "q_sp" in tab:
        sp_fields["q"], sp_specs["q"] = _quat_ned(tab.vectors("q_sp")), _QUAT
    if "T_sp" in tab:
        sp_fields["thrust"], sp_specs["thrust"] = tab.vectors("T_sp")[:, 0], _RATIO
    if "hover_throttle" in tab:
        sp_fields["hover_throttle"], sp_specs["hover_throttle"] = tab.vectors("hover_throttle")[:, 0], _RATIO
    if "fa" in tab:
        sp_fields["residual_force"], sp_specs["residual_force"] = ned_from_enu(tab.vectors("fa")), _FORCE
    if sp_fields:
        streams.append(Stream("setpoint", t, sp_fields, sp_specs))
    meta: dict[str, Any] = {
        "source": src,
        "format": "neural-fly-csv",
        "reader": "flightlog.neuralfly.read_neuralfly",
        "motor_labels": [f"pwm[{i}]" for i in range(pwm.shape[1])],
        "motor_layout": ["front-right", "rear-left", "front-left", "rear-right"][: pwm.shape[1]],
        "dataset": "Neural-Fly (O'Connell, Shi et al., Science Robotics 2022), data/experiment",
        "time_reference": "seconds from the start of the flight (column t)",
        "source_frames": {
            "world": "z up, taken as ENU; converted to NED by (x, y, z) -> (y, x, -z)",
            "body": "FLU; converted to FRD by (x, y, z) -> (x, -y, -z)",
            "quaternion": "x, y, z, w body -> world (agrees with R); stored w, x, y, z body FRD -> NED",
        },
        "mocap_provenance": (
            "the Neural-Fly controller's logged state (p, v, q); the source does not say whether it "
            "is the raw motion capture or an onboard estimate fused with it. Real data, not "
            "simulator truth"
        ),
        "imu_provenance": "gyro only: column w, the logged body rate; no accelerometer",
        "notes": notes,
        "t_start_s": float(t[0]),
        "t_end_s": float(t[-1]),
        "duration_s": float(t[-1] - t[0]),
        "vehicle": {"name": "Neural-Fly custom PX4 quadrotor"},
    }
    if r_err is not None:
        meta["q_vs_R_max_difference"] = r_err
    stem = Path(src).stem
    for tag, speed in WIND_TAGS.items():
        if re.search(rf"(^|_){tag}($|_)", stem):
            meta["wind_speed_m_s"] = speed
    m = re.search(r"(^|_)(baseline|indi|L1)(_|$)", stem)
    if m:
        meta["controller"] = m.group(2)
    return Flight(streams, meta)
