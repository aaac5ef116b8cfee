"""One report over every shared real set: ``aio validate [--real PATH] --out DIR`` (issue 16, item 6).

No public log carries the paper's anemometers, so the validation runs, on every file of every real
set (``../shared/data/real/``, or ``$AIO_REAL_DATA``, or ``--real PATH``), the parts of the pipeline
that the file's streams support and says what it skipped and why. Four sections, each a table
printed by the command and a section of ``DIR/report.md`` / ``DIR/report.html`` (PNGs beside and
embedded), with the numbers in ``DIR/summary.json``:

1. **Reading and frame checks** (:func:`read_sets`). Every file of every set of :data:`SETS` is
   read with :func:`flightlog.readers.read_flight`; per set: files read / failed (with the one-line
   error), durations, streams, and the frame checks below against the bounds of
   :data:`FRAME_CRITERIA` (the bounds ``tests/test_real_readers.py`` asserts, which also imports
   the check functions from here):

   * at rest (motors off, or the first second of a log without motors) the specific force is about
     (0, 0, -9.81) m/s^2 in FRD (:func:`rest_check`);
   * the IMU specific force rotated to NED by the log's attitude plus gravity matches the ground
     truth acceleration (given, or differentiated from the ground-truth velocity), both low-passed
     at :data:`ACCEL_BAND_HZ`: per-axis gain and correlation (:func:`accel_check`);
   * the gyro integrated over :data:`GYRO_SPAN_S` windows gives the attitude change of the log's
     attitude (:func:`gyro_check`);
   * without an accelerometer (Neural-Fly) the ground truth's own specific force lies along body
     -z (:func:`thrust_axis_check`) and a thrust-only model follows the ground-truth acceleration
     (:func:`thrust_model_check`);
   * the ground-truth velocity is the derivative of its position (:func:`velocity_check`);
     quaternions are unit (:func:`unit_quaternions`).

   A check a file cannot run (no accelerometer, no attitude, no rest period, too little motion on
   an axis) is "n/a" with the reason, not a pass.

2. **Capability map** (:func:`flightlog.capabilities.capabilities`): per set, in how many files each
   part is supported; per flight, one line per part skipped, with what it lacks.

3. **Attitude filter against the ground-truth attitude** on DIDO and NeuroMHE
   (:func:`attitude_validation`): the project's Mahony filter (:mod:`observer.attitude`, default
   gains) on the log's IMU, run by the observer's compiled loop (:func:`observer.aio.run_observer_rows`)
   on a copy of the flight that carries only ``imu``, a zero magnetometer (these logs have none, and
   ``alpha10 = 0``: the yaw is the gyro's alone) and a ``network`` stream whose ``acceleration`` is
   either the ground truth's kinematic acceleration (:func:`kinematic_acceleration`: what a perfect
   acceleration network would give) or nothing (``use_network_acceleration=False``). Initial state:

   * the yaw is taken from the reference at the first IMU sample (no magnetometer: nothing else
     observes the heading);
   * roll and pitch from the mean specific force of the first :data:`INIT_S` s and the gyro bias
     from the mean gyro there, when the log starts at rest (NeuroMHE starts on the floor); else
     (DIDO is recorded in flight only) roll and pitch from the reference too and the gyro bias at
     zero, since a specific force in flight does not point along gravity.

   The reference is the log's attitude that :mod:`flightlog.capabilities` names: DIDO's ``gt_q``
   (motion capture: ``mocap.q``); NeuroMHE has no independent attitude, so its reference is PX4's
   ``vehicle_attitude`` (``attitude.q``), the onboard EKF2 output, itself fused with the motion
   capture (which the flight controller received as external vision): the row says so. The
   onboard estimate the log carries is listed beside: for NeuroMHE it *is* the reference (nothing
   to compare it with), DIDO carries none. RMSE of roll, pitch, yaw (deg, ZYX angles of
   ``R_ref^T R_est``) over the flight in the air (the whole log for DIDO; NeuroMHE's floor
   segments, from :func:`eval.gap.phases.segment_phases`, left out). One PNG of the errors over
   time per set (its longest flight).

4. **Flight-status labels** on the Crazyflie sets and NeuroMHE (:func:`status_validation`): labels
   ``on the ground`` = phase ``floor`` of :func:`eval.gap.phases.segment_phases` (motors off, or
   within 5 cm of the floor level and still), on a 100 Hz clock; per flight the on-ground share
   and the takeoff / touchdown times. Where ``esc.command`` exists, the status baseline of
   :mod:`estimators.baselines` (:class:`~estimators.baselines.CommandThresholdBaseline`: on the
   ground below a threshold of the mean ESC command, the threshold maximising the accuracy on the
   training flights) is fitted leave-one-flight-out within the set and scored on the held-out
   flight: accuracy, and the delay of each of its takeoff / touchdown transitions after the label's
   (the nearest of the same kind within :data:`TRANSITION_MATCH_S`). Where the labels come from the
   motors alone (arpl: no position), the baseline reads the same motors, so its accuracy is near 1
   by construction: the table says which labels each set has. The status network's row reads "not
   run" and names ``bench/real_status.py --train-network``, which trains and scores status networks
   on these logs.

:func:`validate` runs it all and returns the summary; :func:`write_report` writes the three files
(each to a temporary name, then renamed). The command is :mod:`eval.cli_validate`.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.signal import butter, sosfiltfilt
from scipy.spatial.transform import Rotation

from flightlog import FieldSpec, Flight, Stream
from flightlog.errors import FlightLogError
from flightlog.frames import rotation_from_wxyz
from flightlog.storage import write_bytes_atomic

from .json_safe import json_safe

G = 9.80665
#: Low-pass band of the acceleration comparison (Hz): the manoeuvres, not vibration.
ACCEL_BAND_HZ = 2.0
#: Span of one gyro-integration window (s).
GYRO_SPAN_S = 0.25
#: Seconds at the start of a log from which the filter's initial roll, pitch and gyro bias are taken.
INIT_S = 0.5
#: Low-pass band (Hz) of the ground truth's kinematic acceleration fed to the attitude filter in
#: place of the acceleration network's output (which the paper's network gives at 100 Hz from
#: 0.5 s windows: a smoothed acceleration; 5 Hz keeps the manoeuvres of these flights, < 2 Hz).
KINEMATIC_BAND_HZ = 5.0
#: A faster accelerometer gain (rad/s) run beside the default, with the kinematic acceleration:
#: the default (0.1 rad/s) was chosen on simulated flights; on NeuroMHE's 50 Hz IMU snapshots the
#: gyro integrates errors of several degrees over its 10 s time constant, which a faster
#: crossover removes once manoeuvres no longer tilt the estimate (the kinematic acceleration).
FAST_ALPHA9 = 1.0
#: Rate of the ``network`` stream fed to the filter (Hz): the networks' output rate.
NETWORK_RATE_HZ = 100.0
#: Clock of the flight-status labels and of the status baseline (Hz): the features' clock.
STATUS_RATE_HZ = 100.0
#: A predicted transition further than this from the label's is not matched to it (s).
TRANSITION_MATCH_S = 2.0

#: set folder -> (expected format, glob of its files; a trailing "/" globs folders)
SETS: dict[str, tuple[str, str]] = {
    "neural-fly": ("neural-fly", "*.csv"),
    "neuromhe-px4": ("px4-csv", "*/"),
    "dido": ("dido", "*/data.hdf5"),
    "crazyflie-arpl": ("crazyflie", "*.csv"),
    "crazypad": ("crazyflie", "*/*.csv"),
    "px4-ulog": ("ulog", "*.ulg"),
}
#: the sets the attitude filter is validated on (they carry an attitude to compare with)
ATTITUDE_SETS = ("dido", "neuromhe-px4")
#: the sets the flight-status labels are validated on (motors and height)
STATUS_SETS = ("crazyflie-arpl", "crazypad", "neuromhe-px4")


def real_data_root(path: str | os.PathLike[str] | None = None) -> Path:
    """The real-log folder: ``path``, else ``$AIO_REAL_DATA``, else ``../shared/data/real`` beside
    the repository (the default of ``tests/conftest.py``)."""
    if path is not None:
        return Path(path).expanduser().resolve()
    env = os.environ.get("AIO_REAL_DATA")
    if env:
        return Path(env).expanduser().resolve()
    return Path(__file__).resolve().parents[2] / "shared" / "data" / "real"


def set_files(root: Path, name: str) -> list[Path]:
    """The files (or folders) of set ``name`` under ``root``, sorted."""
    _, pattern = SETS[name]
    files = sorted(p for p in (root / name).glob(pattern))
    if pattern.endswith("/"):
        files = [p for p in files if p.is_dir()]
    return files


def _sets_with_files(
    root: Path, sets: Sequence[str], max_files: int | None, res: dict[str, Any]
) -> Iterator[tuple[str, list[Path]]]:
    """``(set, its first max_files files)`` for each of ``sets`` that has files under ``root``; for
    each that has none (or no folder), ``res[set]`` is set to the "not run" entry."""
    for name in sets:
        files = set_files(root, name) if (root / name).is_dir() else []
        if max_files is not None:
            files = files[:max_files]
        if not files:
            res[name] = {"present": False, "note": f"not run: no {name} files under {root}"}
            continue
        yield name, files


def _readable_flights(
    root: Path, name: str, files: Sequence[Path], flights: list[dict[str, Any]]
) -> Iterator[tuple[str, Flight]]:
    """``(path relative to the set, flight)`` for each of ``files`` that reads; for each that does
    not, a row ``{"file", "skipped": the reader's message on one line}`` appended to ``flights``."""
    from flightlog.readers import read_flight

    for f in files:
        rel = str(f.relative_to(root / name))
        try:
            fl = read_flight(f)
        except FlightLogError as exc:
            flights.append({"file": rel, "skipped": " ".join(str(exc).split())})
            continue
        yield rel, fl


# ------------------------------------------------------------------------------ frame checks
def lowpass(x: np.ndarray, rate: float, band: float = ACCEL_BAND_HZ) -> np.ndarray:
    """Zero-phase 4th-order Butterworth low-pass along axis 0."""
    sos = butter(4, band / (0.5 * rate), output="sos")
    return sosfiltfilt(sos, x, axis=0)


def gain_corr(ref: np.ndarray, est: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per axis: least-squares gain of ``est`` on ``ref`` (means removed) and correlation.

    ``est`` is the signal under test (the noisier one: a subsampled IMU, a differentiated
    position), so regressing it on the reference keeps its noise from biasing the gain.
    """
    r = ref - ref.mean(axis=0)
    e = est - est.mean(axis=0)
    gain = (r * e).sum(axis=0) / np.maximum((r * r).sum(axis=0), 1e-12)
    corr = (r * e).sum(axis=0) / np.maximum(np.sqrt((r * r).sum(axis=0) * (e * e).sum(axis=0)), 1e-12)
    return gain, corr


def attitude_of(flight: Flight) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, q) of the log's attitude: the flight controller's, else the ground truth's."""
    for name in ("attitude", "mocap"):
        if name in flight and "q" in flight[name]:
            return flight[name].t, flight[name]["q"]
    return None


def _attitude_stream(flight: Flight) -> Stream:
    return flight["attitude" if "attitude" in flight and "q" in flight["attitude"] else "mocap"]


def truth_acceleration(flight: Flight) -> tuple[np.ndarray, np.ndarray, str] | None:
    """(t, a_ned, how) of the ground truth: given, or the derivative of its velocity."""
    if "mocap" not in flight:
        return None
    m = flight["mocap"]
    if "acceleration" in m:
        return m.t, m["acceleration"], "given"
    if "velocity" in m:
        return m.t, np.gradient(m["velocity"], m.t, axis=0), "d(velocity)/dt"
    return None


def accel_check(flight: Flight) -> dict | None:
    """IMU specific force rotated to NED plus gravity against the ground-truth acceleration."""
    att = attitude_of(flight)
    truth = truth_acceleration(flight)
    if att is None or truth is None or "imu" not in flight or "accel" not in flight["imu"]:
        return None
    imu = flight["imu"]
    t0 = max(imu.t[0], att[0][0], truth[0][0])
    t1 = min(imu.t[-1], att[0][-1], truth[0][-1])
    rate = min(imu.rate_hz, 100.0)
    trim = min(1.0, 0.1 * (t1 - t0))  # filter edges
    t = np.arange(t0 + trim, t1 - trim, 1.0 / rate)
    f = imu.resample(t)["accel"]
    q = _attitude_stream(flight).resample(t)["q"]
    a_imu = rotation_from_wxyz(q).apply(f) + np.array([0.0, 0.0, G])
    a_ref = np.stack([np.interp(t, truth[0], truth[1][:, k]) for k in range(3)], axis=1)
    a_imu, a_ref = lowpass(a_imu, rate), lowpass(a_ref, rate)
    gain, corr = gain_corr(a_ref, a_imu)
    return {"gain": gain, "corr": corr, "std_ref": a_ref.std(axis=0), "truth": truth[2]}


def gyro_check(flight: Flight) -> dict | None:
    """Gyro integrated over short spans against the attitude change over the same spans."""
    att = attitude_of(flight)
    if att is None or "imu" not in flight or "gyro" not in flight["imu"]:
        return None
    imu = flight["imu"]
    t_att, _ = att
    t0, t1 = max(imu.t[0], t_att[0]), min(imu.t[-1], t_att[-1])
    sel = (imu.t >= t0) & (imu.t <= t1)
    ti, w = imu.t[sel], imu["gyro"][sel]
    r_att = rotation_from_wxyz(np.asarray(_attitude_stream(flight).resample(ti)["q"]))
    dt = np.diff(ti)
    steps = Rotation.from_rotvec(0.5 * (w[1:] + w[:-1]) * dt[:, None])
    n_span = max(2, int(round(GYRO_SPAN_S * imu.rate_hz)))
    d_gyro, d_att = [], []
    for s in range(0, len(ti) - n_span, n_span):
        acc = Rotation.identity()
        for k in range(s, s + n_span):
            acc = acc * steps[k]
        d_gyro.append(acc.as_rotvec())
        d_att.append((r_att[s].inv() * r_att[s + n_span]).as_rotvec())
    if len(d_att) < 3:
        return None
    d_gyro, d_att = np.array(d_gyro), np.array(d_att)
    gain, corr = gain_corr(d_att, d_gyro)
    return {"gain": gain, "corr": corr, "std_ref": d_att.std(axis=0), "windows": len(d_att)}


def thrust_axis_check(flight: Flight) -> dict | None:
    """Ground-truth specific force (a - g) in the body frame: mean direction, should be -z."""
    truth = truth_acceleration(flight)
    att = attitude_of(flight)
    if truth is None or att is None:
        return None
    t = truth[0]
    rate = 1.0 / np.median(np.diff(t))
    a = lowpass(truth[1], rate)
    q = _attitude_stream(flight).resample(t)["q"]
    f_body = rotation_from_wxyz(q).apply(a - np.array([0.0, 0.0, G]), inverse=True)
    mean = f_body.mean(axis=0)
    return {"mean_specific_force_frd": mean, "cos_to_minus_z": float(-mean[2] / np.linalg.norm(mean))}


def thrust_model_check(flight: Flight) -> dict | None:
    """Acceleration of a thrust-only model, ``R(q) (0, 0, -|a - g|) + g``, against the ground truth's.

    Where there is no accelerometer this ties the attitude to the world: the thrust tilts the way
    the vehicle accelerates. A wrong quaternion order or an unconverted z-up frame gives a
    correlation near zero or negative on the horizontal axes.
    """
    truth = truth_acceleration(flight)
    if truth is None or "mocap" not in flight or "q" not in flight["mocap"]:
        return None
    t = truth[0]
    rate = 1.0 / np.median(np.diff(t))
    a = lowpass(truth[1], rate)
    n = np.linalg.norm(a - np.array([0.0, 0.0, G]), axis=1)
    thrust = np.stack([np.zeros_like(n), np.zeros_like(n), -n], axis=1)
    a_model = rotation_from_wxyz(flight["mocap"].resample(t)["q"]).apply(thrust) + np.array([0.0, 0.0, G])
    gain, corr = gain_corr(a, a_model)
    return {"gain": gain, "corr": corr, "std_ref": a.std(axis=0)}


def rest_check(flight: Flight) -> dict | None:
    """Mean specific force while the motors are off (or in the first second when there is no esc)."""
    if "imu" not in flight or "accel" not in flight["imu"]:
        return None
    imu = flight["imu"]
    if "esc" in flight and "command" in flight["esc"]:
        off = flight["esc"].resample(imu.t)["command"].max(axis=1) <= 0.0
        how = "motors off"
    elif "esc" in flight:
        return None
    else:
        off = imu.t <= imu.t[0] + 1.0
        how = "first second"
    gyro_ok = np.linalg.norm(imu["gyro"], axis=1) < 0.1 if "gyro" in imu else np.ones(len(imu), bool)
    off &= gyro_ok
    if np.count_nonzero(off) < 20:
        return None
    return {"mean": imu["accel"][off].mean(axis=0), "n": int(np.count_nonzero(off)), "how": how}


def velocity_check(flight: Flight) -> dict | None:
    """Ground-truth velocity against the derivative of its position."""
    if "mocap" not in flight or "velocity" not in flight["mocap"] or "position" not in flight["mocap"]:
        return None
    m = flight["mocap"]
    rate = m.rate_hz
    dp = lowpass(np.gradient(m["position"], m.t, axis=0), rate)
    v = lowpass(m["velocity"], rate)
    gain, corr = gain_corr(v, dp)
    return {"gain": gain, "corr": corr, "std_ref": v.std(axis=0)}


def unit_quaternions(flight: Flight) -> float:
    """Largest | |q| - 1 | over every quaternion field."""
    worst = 0.0
    for s in flight:
        for k, spec in s.specs.items():
            if spec.interp == "quat":
                worst = max(worst, float(np.max(np.abs(np.linalg.norm(s[k], axis=1) - 1.0))))
    return worst


def all_checks(flight: Flight) -> dict:
    """Every check of the module docstring on one flight (None where the flight cannot run it)."""
    return {
        "rest": rest_check(flight),
        "accel": accel_check(flight),
        "gyro": gyro_check(flight),
        "thrust_axis": thrust_axis_check(flight),
        "thrust_model": thrust_model_check(flight),
        "velocity": velocity_check(flight),
        "quat_norm_error": unit_quaternions(flight),
    }


def axes_out_of_range(
    res: dict, lo: float = 0.8, hi: float = 1.25, min_corr: float = 0.8, min_std: float = 0.0
) -> list[str]:
    """Axes (with enough motion) whose gain or correlation is out of range."""
    bad = []
    for k, axis in enumerate("xyz"):
        if res["std_ref"][k] < min_std:
            continue
        if not (lo <= res["gain"][k] <= hi and res["corr"][k] >= min_corr):
            bad.append(f"{axis}: gain {res['gain'][k]:.3f}, corr {res['corr'][k]:.3f}")
    return bad


# ------------------------------------------------------------------------ frame-check criteria
@dataclass(frozen=True)
class AxesBound:
    """Gain in ``[lo, hi]`` and correlation >= ``min_corr`` on each of ``axes`` whose reference
    moves (standard deviation >= ``min_std``)."""

    check: str
    lo: float
    hi: float
    min_corr: float
    min_std: float = 0.0
    axes: str = "xyz"

    def judge(self, res: dict | None) -> tuple[bool | None, str]:
        if res is None:
            return None, f"n/a: the log lacks the streams of the {self.check} check"
        moving = [a for a in self.axes if res["std_ref"]["xyz".index(a)] >= self.min_std]
        if not moving:
            return None, f"n/a: no axis of {self.axes} moves (std < {self.min_std:g})"
        bad = [
            b for b in axes_out_of_range(res, self.lo, self.hi, self.min_corr, self.min_std) if b[0] in moving
        ]
        g = ", ".join(
            f"{a} {res['gain']['xyz'.index(a)]:.2f}/{res['corr']['xyz'.index(a)]:.2f}" for a in moving
        )
        return (not bad), f"gain/corr {g}" + (f"; out of range: {'; '.join(bad)}" if bad else "")

    def text(self) -> str:
        std = f", where std >= {self.min_std:g}" if self.min_std else ""
        return f"gain {self.lo:g}..{self.hi:g}, corr >= {self.min_corr:g} on {self.axes}{std}"


@dataclass(frozen=True)
class RestBound:
    """Mean specific force at rest within ``atol`` of (0, 0, -g) on each axis, or, with
    ``max_tilt_deg``, of magnitude g within ``atol`` and tilted at most that much (a board on a
    desk that is not level)."""

    atol: float
    max_tilt_deg: float | None = None
    check: str = "rest"

    def judge(self, res: dict | None) -> tuple[bool | None, str]:
        if res is None:
            return None, "n/a: no accelerometer or no rest period (motors off, or first second)"
        m = np.asarray(res["mean"])
        txt = f"mean ({m[0]:+.2f}, {m[1]:+.2f}, {m[2]:+.2f}) m/s^2 ({res['how']})"
        if self.max_tilt_deg is None:
            return bool(np.all(np.abs(m - [0, 0, -G]) <= self.atol)), txt
        tilt = math.degrees(math.acos(min(1.0, -m[2] / np.linalg.norm(m))))
        ok = abs(np.linalg.norm(m) - G) <= self.atol and tilt <= self.max_tilt_deg
        return ok, txt + f", tilt {tilt:.1f} deg"

    def text(self) -> str:
        if self.max_tilt_deg is None:
            return f"within {self.atol:g} m/s^2 of (0, 0, -g)"
        return f"|f| within {self.atol:g} of g, tilt <= {self.max_tilt_deg:g} deg"


@dataclass(frozen=True)
class ThrustAxisBound:
    """Ground-truth specific force in the body frame within ``acos(min_cos)`` of body -z."""

    min_cos: float
    check: str = "thrust_axis"

    def judge(self, res: dict | None) -> tuple[bool | None, str]:
        if res is None:
            return None, "n/a: no ground-truth acceleration and attitude"
        c = res["cos_to_minus_z"]
        return c >= self.min_cos, f"cos to -z {c:.4f}"

    def text(self) -> str:
        return f"cos to body -z >= {self.min_cos:g}"


#: Per set, the checks and their bounds: those of ``tests/test_real_readers.py`` (which asserts a
#: few more, set-specific properties). The accelerometer check on DIDO needs a sequence long
#: enough for the 2 Hz low-pass (the tests take those over 10 s); shorter ones are judged alike.
FRAME_CRITERIA: dict[str, tuple[Any, ...]] = {
    "dido": (
        AxesBound("accel", 0.9, 1.1, 0.95, 0.3),
        AxesBound("gyro", 0.9, 1.1, 0.95, 0.005),
        AxesBound("velocity", 0.95, 1.05, 0.99),
        ThrustAxisBound(0.99),
    ),
    "neuromhe-px4": (
        RestBound(0.3),
        AxesBound("accel", 0.7, 1.35, 0.6, 0.3),
        AxesBound("gyro", 0.9, 1.15, 0.85, 0.005),
        AxesBound("velocity", -math.inf, math.inf, 0.9),
    ),
    "neural-fly": (
        AxesBound("gyro", 0.9, 1.1, 0.95, 0.02),
        ThrustAxisBound(0.94),
        AxesBound("thrust_model", 0.8, 1.2, 0.85, axes="y"),
        AxesBound("thrust_model", 0.95, 1.05, 0.98, axes="z"),
        AxesBound("velocity", 0.97, 1.03, 0.99, axes="yz"),
    ),
    "crazyflie-arpl": (RestBound(0.4),),
    # not from the tests: the onboard estimate's velocity against its position's derivative, on
    # the axes it moves (x moves by 2-6 cm/s std in these flights: noise)
    "crazypad": (AxesBound("velocity", 0.95, 1.05, 0.95, 0.1),),
    # a still vehicle's EKF corrects its heading by up to 6 mrad per 0.25 s window with no rotation
    # (sample_log_small.ulg): only axes turned by more than 10 mrad per window are judged
    "px4-ulog": (RestBound(0.3, max_tilt_deg=10.0), AxesBound("gyro", 0.95, 1.05, 0.99, 0.01)),
}


def judge_flight(name: str, flight: Flight) -> list[dict[str, Any]]:
    """The frame checks of set ``name`` on one flight: ``[{"check", "criterion", "pass" (True,
    False or None for n/a), "detail"}]``, the unit-quaternion check first."""
    res = all_checks(flight)
    qerr = res["quat_norm_error"]
    has_q = any(spec.interp == "quat" for s in flight for spec in s.specs.values())
    out = [
        {
            "check": "unit quaternions",
            "criterion": "| |q| - 1 | < 1e-6",
            "pass": bool(qerr < 1e-6) if has_q else None,
            "detail": f"max | |q| - 1 | {qerr:.1e}" if has_q else "n/a: no quaternion in the log",
        }
    ]
    for bound in FRAME_CRITERIA.get(name, ()):
        ok, detail = bound.judge(res[bound.check])
        label = bound.check if getattr(bound, "axes", "xyz") == "xyz" else f"{bound.check} ({bound.axes})"
        out.append({"check": label, "criterion": bound.text(), "pass": ok, "detail": detail})
    return out


# ------------------------------------------------------------------------------ 1. reading
def read_sets(root: Path, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Read every file of every set; frame checks and capabilities per file (module docstring).

    Returns ``{set: {"present", "format", "files", "read", "failed": [{"file", "error"}],
    "duration_s": {"total", "min", "max"}, "streams": {stream: files}, "frame_checks": {"passed",
    "failed", "n/a", "by_check": {check: {"criterion", "passed", "failed", "n/a"}}, "failures":
    [...]}, "capabilities": {part: {"supported", "of"}}, "flights": [{"file", "duration_s",
    "streams", "checks", "skipped": [lines]}]}}``.
    """
    from flightlog.capabilities import capabilities
    from flightlog.readers import detect_format, read_flight

    out: dict[str, Any] = {}
    for name, (fmt, _) in SETS.items():
        entry: dict[str, Any] = {"present": (root / name).is_dir(), "format": fmt}
        files = set_files(root, name) if entry["present"] else []
        entry["files"] = len(files)
        flights, failed, durations = [], [], []
        streams: dict[str, int] = {}
        caps: dict[str, dict[str, int]] = {}
        checks: dict[str, dict[str, Any]] = {}
        failures: list[str] = []
        for f in files:
            rel = str(f.relative_to(root / name))
            if progress:
                progress(f"{name}/{rel}")
            try:
                kind = detect_format(f)
                if kind != fmt:
                    raise FlightLogError(f"{f}: detected as {kind!r}, expected {fmt!r}")
                fl = read_flight(f)
            except FlightLogError as exc:
                failed.append({"file": rel, "error": " ".join(str(exc).split())})
                continue
            durations.append(fl.duration)
            for s in fl.streams:
                streams[s] = streams.get(s, 0) + 1
            judged = judge_flight(name, fl)
            for r in judged:
                c = checks.setdefault(
                    r["check"], {"criterion": r["criterion"], "passed": 0, "failed": 0, "n/a": 0}
                )
                c["passed" if r["pass"] else "n/a" if r["pass"] is None else "failed"] += 1
                if r["pass"] is False:
                    failures.append(f"{rel}: {r['check']}: {r['detail']}")
            skipped = []
            for row in capabilities(fl):
                c = caps.setdefault(row["part"], {"supported": 0, "of": 0})
                c["of"] += 1
                c["supported"] += int(row["supported"])
                if not row["supported"]:
                    skipped.append(f"{row['part']}: lacks {'; '.join(row['lacks'])}")
            flights.append(
                {
                    "file": rel,
                    "duration_s": round(fl.duration, 3),
                    "streams": {s: sorted(st.fields) for s, st in fl.streams.items()},
                    "checks": judged,
                    "skipped": skipped,
                }
            )
        entry.update(
            {
                "read": len(flights),
                "failed": failed,
                "duration_s": {
                    "total": round(float(np.sum(durations)), 2) if durations else 0.0,
                    "min": round(float(np.min(durations)), 2) if durations else None,
                    "max": round(float(np.max(durations)), 2) if durations else None,
                },
                "streams": streams,
                "frame_checks": {
                    "passed": sum(c["passed"] for c in checks.values()),
                    "failed": sum(c["failed"] for c in checks.values()),
                    "n/a": sum(c["n/a"] for c in checks.values()),
                    "by_check": checks,
                    "failures": failures,
                },
                "capabilities": caps,
                "flights": flights,
            }
        )
        out[name] = entry
    return out


# ------------------------------------------------------------------------ 3. attitude filter
def _yaw_of(q: np.ndarray) -> float:
    return float(Rotation.from_quat(np.asarray(q), scalar_first=True).as_euler("ZYX")[0])


def kinematic_acceleration(flight: Flight, t: np.ndarray) -> tuple[np.ndarray, str] | None:
    """The ground truth's kinematic acceleration (NED) at ``t``, low-passed at
    :data:`KINEMATIC_BAND_HZ`, and how it was obtained (given, or the derivative of the velocity)."""
    truth = truth_acceleration(flight)
    if truth is None:
        return None
    tt, a, how = truth
    rate = 1.0 / float(np.median(np.diff(tt)))
    if rate > 2.5 * KINEMATIC_BAND_HZ:
        a = lowpass(np.asarray(a, float), rate, KINEMATIC_BAND_HZ)
    return np.stack([np.interp(t, tt, a[:, k]) for k in range(3)], axis=1), how


def floor_mask(flight: Flight, t: np.ndarray) -> tuple[np.ndarray, str] | None:
    """On-the-ground flags at ``t`` from :func:`eval.gap.phases.segment_phases` (phase ``floor``),
    and the rule's height reference; None when the flight has neither motors nor position."""
    from eval.gap.phases import segment_phases

    try:
        ph = segment_phases(flight, np.asarray(t, float))
    except ValueError:
        return None
    return ph.labels == "floor", ph.height_reference


@dataclass
class FilterRun:
    """One run of the attitude filter on a flight: IMU times, estimate, reference, errors."""

    t: np.ndarray
    q: np.ndarray
    q_ref: np.ndarray
    errors_deg: np.ndarray  # (n, 3) roll, pitch, yaw
    init: str


def run_attitude_filter(
    flight: Flight,
    reference: str,
    kinematic: np.ndarray | None,
    on_ground: np.ndarray | None = None,
    alpha9: float | None = None,
) -> FilterRun:
    """The observer's attitude filter on the flight's IMU (module docstring, section 3).

    ``reference``: ``stream.field`` of the reference quaternion; ``kinematic``: (n, 3) kinematic
    acceleration (NED) on the IMU clock to subtract from the specific force (None: none);
    ``on_ground``: flags on the IMU clock (the correction uses no kinematic acceleration there,
    as the observer does on the ground); None: in the air throughout. ``alpha9``: the
    accelerometer gain (default :class:`observer.AttitudeParams`'s).
    """
    from observer import AttitudeParams, InitialState, ObserverConfig, attitude_errors_deg
    from observer.aio import run_observer_rows
    from observer.attitude import initial_attitude
    from observer.core import S_Q

    imu = flight["imu"]
    t = np.asarray(imu.t, float)
    accel, gyro = np.asarray(imu["accel"], float), np.asarray(imu["gyro"], float)
    stream, _, fld = reference.partition(".")
    q_ref = np.asarray(flight[stream].resample(t)[fld], float)
    # network stream: the kinematic acceleration (or zero) and the status, at the networks' rate
    tn = np.arange(t[0], t[-1] + 1e-9, 1.0 / NETWORK_RATE_HZ)
    acc_n = (
        np.zeros((len(tn), 3))
        if kinematic is None
        else np.stack([np.interp(tn, t, kinematic[:, k]) for k in range(3)], axis=1)
    )
    pg = np.zeros(len(tn))
    if on_ground is not None:
        idx = np.clip(np.searchsorted(t, tn, side="right") - 1, 0, len(t) - 1)
        pg = np.asarray(on_ground, float)[idx]
    net = Stream(
        "network",
        tn,
        {"velocity_body": np.zeros((len(tn), 3)), "acceleration": acc_n, "on_ground_probability": pg},
        {
            "velocity_body": FieldSpec("m/s", "frd"),
            "acceleration": FieldSpec("m/s^2", "ned"),
            "on_ground_probability": FieldSpec("1", ""),
        },
    )
    mag = Stream("mag", t, {"field": np.zeros((len(t), 3))}, {"field": FieldSpec("gauss", "frd")})
    fl = Flight([imu, mag, net], {"source": str(flight.metadata.get("source", "flight"))})
    # initial state: yaw from the reference; roll, pitch and gyro bias from a rest period if any
    sel = t <= t[0] + INIT_S
    a_mean, w_mean = accel[sel].mean(axis=0), gyro[sel].mean(axis=0)
    at_rest = (
        abs(np.linalg.norm(a_mean) - G) < 0.3
        and float(np.max(np.linalg.norm(gyro[sel], axis=1))) < 0.1
        and (on_ground is None or bool(np.all(np.asarray(on_ground)[sel])))
    )
    yaw0 = _yaw_of(q_ref[0])
    if at_rest:
        q_tilt = initial_attitude(a_mean, np.array([1.0, 0.0, 0.0]))
        _, pitch, roll = Rotation.from_quat(q_tilt, scalar_first=True).as_euler("ZYX")
        q0 = Rotation.from_euler("ZYX", [yaw0, pitch, roll]).as_quat(scalar_first=True)
        bg0 = w_mean
        init = f"roll/pitch and gyro bias from the first {INIT_S:g} s at rest, yaw from {reference}"
    else:
        q0 = q_ref[0]
        bg0 = np.zeros(3)
        init = f"attitude from {reference} at the first sample (log starts in flight), gyro bias 0"
    q0 = np.asarray(q0, float) * (1.0 if q0[0] >= 0 else -1.0)
    init_state = InitialState(q0, bg0, np.zeros(3), np.zeros(3), None, None, np.zeros(3))
    gains = {} if alpha9 is None else {"alpha9": float(alpha9)}
    config = ObserverConfig(
        attitude=AttitudeParams(
            alpha10=0.0, use_network_acceleration=kinematic is not None, declination_deg=0.0, **gains
        ),
        use_baro=False,
        # only the attitude is read here, and the attitude filter does not depend on the position
        # observer's reading; the printed one runs at any IMU rate (NeuroMHE's is 50 Hz)
        accel_bias_in_air="alpha",
        baro_bias_order=2,
    )
    _, rows, _ = run_observer_rows(fl, config, network="network", init=init_state)
    q = rows[:, S_Q : S_Q + 4]
    return FilterRun(t, q, q_ref, attitude_errors_deg(q, q_ref), init)


def _rmse(err: np.ndarray, mask: np.ndarray | None = None) -> list[float]:
    e = err if mask is None else err[mask]
    return [round(float(x), 3) for x in np.sqrt(np.mean(e**2, axis=0))]


def _reference_of(flight: Flight) -> tuple[str, str] | None:
    """(``stream.field``, description) of the attitude filter's reference per the capability map."""
    from flightlog.capabilities import capabilities

    row = next(r for r in capabilities(flight) if r["part"] == "attitude filter")
    if not row["supported"] or not row["reference"]:
        return None
    text = row["reference"]["ground-truth attitude"]
    return text.split(" ", 1)[0], text


#: What each set's reference and onboard attitude are (read from the set's README and readers).
REFERENCE_TEXT = {
    "dido": "DIDO gt_q: motion capture (mocap.q)",
    "neuromhe-px4": "PX4 vehicle_attitude (attitude.q): the onboard EKF2 output, fused with the motion "
    "capture; not an independent ground truth",
}
ONBOARD_TEXT = {
    "dido": "not in the log (DIDO carries no onboard attitude estimate)",
    "neuromhe-px4": "PX4 vehicle_attitude: it is the reference itself (the log's only attitude)",
}


def attitude_validation(
    root: Path, sets: Sequence[str] = ATTITUDE_SETS, out_dir: Path | None = None, max_files: int | None = None
) -> dict[str, Any]:
    """Section 3 of the module docstring: per set, per flight, RMSE roll/pitch/yaw (deg) of the
    filter with and without the kinematic acceleration; the mean over flights; a PNG per set."""
    res: dict[str, Any] = {}
    for name, files in _sets_with_files(root, sets, max_files, res):
        flights, runs = [], {}
        for rel, fl in _readable_flights(root, name, files, flights):
            ref = _reference_of(fl)
            if ref is None:
                flights.append({"file": rel, "skipped": "no IMU or no attitude reference"})
                continue
            t = fl["imu"].t
            fm = floor_mask(fl, t)
            # floor segments only where the log starts or ends on the floor (not DIDO's motor dips)
            ground = fm[0] if fm is not None and fm[0].any() and fm[1].startswith("floor level") else None
            kin = kinematic_acceleration(fl, t)
            without = run_attitude_filter(fl, ref[0], None, ground)
            row: dict[str, Any] = {"file": rel, "duration_s": round(fl.duration, 2), "reference": ref[1]}
            air = None if ground is None else ~ground
            row["evaluated_on"] = (
                "whole log (in flight throughout)"
                if air is None
                else (f"in the air ({float(np.mean(air)) * 100:.0f} % of the log; floor from segment_phases)")
            )
            row["init"] = without.init
            row["rmse_deg_without_kinematic"] = _rmse(without.errors_deg, air)
            with_k = None
            if kin is not None:
                with_k = run_attitude_filter(fl, ref[0], kin[0], ground)
                row["rmse_deg_with_kinematic"] = _rmse(with_k.errors_deg, air)
                fast = run_attitude_filter(fl, ref[0], kin[0], ground, alpha9=FAST_ALPHA9)
                row["rmse_deg_with_kinematic_fast"] = _rmse(fast.errors_deg, air)
                row["kinematic_acceleration"] = (
                    f"mocap acceleration ({kin[1]}), low-passed at {KINEMATIC_BAND_HZ:g} Hz"
                )
            flights.append(row)
            runs[rel] = (fl.duration, without, with_k, air)
        ok = [r for r in flights if "rmse_deg_without_kinematic" in r]
        entry: dict[str, Any] = {
            "present": True,
            "reference": REFERENCE_TEXT.get(name, ""),
            "onboard_estimate": ONBOARD_TEXT.get(name, ""),
            "filter": "observer.attitude Mahony filter, default gains (alpha9 0.1 rad/s, alpha8 alpha9/4), "
            "no magnetometer (alpha10 = 0): yaw from the gyro alone, initialised from the reference",
            "flights": flights,
        }
        for key in ("rmse_deg_without_kinematic", "rmse_deg_with_kinematic", "rmse_deg_with_kinematic_fast"):
            vals = [r[key] for r in ok if key in r]
            if vals:
                v = np.array(vals)
                entry[key] = {
                    "mean": [round(float(x), 3) for x in v.mean(axis=0)],
                    "max": [round(float(x), 3) for x in v.max(axis=0)],
                    "flights": len(vals),
                }
        if runs and out_dir is not None:
            rel = max(runs, key=lambda k: runs[k][0])
            png = out_dir / f"attitude_{name}.png"
            _plot_attitude(png, f"{name}/{rel}", *runs[rel][1:])
            entry["figure"] = png.name
            entry["figure_flight"] = rel
        res[name] = entry
    return res


def _plot_attitude(path: Path, title: str, without: FilterRun, with_k: FilterRun | None, air) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 6.5), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    t = without.t - without.t[0]
    for k, (ax, lab) in enumerate(zip(axes, ("roll", "pitch", "yaw"), strict=True)):
        ax.plot(t, without.errors_deg[:, k], lw=0.8, label="filter, no kinematic acceleration")
        if with_k is not None:
            ax.plot(t, with_k.errors_deg[:, k], lw=0.8, label="filter, mocap kinematic acceleration")
        if air is not None:
            ax.fill_between(t, 0, 1, where=~air, transform=ax.get_xaxis_transform(), color="0.85", lw=0)
        ax.set_ylabel(f"{lab} error (deg)")
        ax.grid(alpha=0.3)
    axes[0].set_title(title + (" (grey: on the ground, not scored)" if air is not None else ""), fontsize=9)
    axes[0].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    _atomic_write_bytes(path, lambda f: fig.savefig(f, format="png"))


# --------------------------------------------------------------------- 4. flight status labels
#: The status baseline's input: the mean ESC command, the one channel
#: :class:`estimators.baselines.CommandThresholdBaseline` reads, on the features' 100 Hz clock.
STATUS_BASELINE_DEFINITION: dict[str, Any] = {
    "name": "status-command-baseline",
    "version": 1,
    "rate_hz": STATUS_RATE_HZ,
    "window_s": 0.5,
    "inputs": [
        {
            "name": "esc.command_mean",
            "op": "mean_columns",
            "stream": "esc",
            "field": "command",
            "columns": [0, 1, 2, 3],
        }
    ],
    "target": {"op": "on_ground", "unit": "1", "frame": ""},
}


def transitions(t: np.ndarray, on_ground: np.ndarray) -> tuple[list[float], list[float]]:
    """(takeoff times, touchdown times): the first sample in the air after the ground, and the
    first on the ground after the air."""
    g = np.asarray(on_ground, bool)
    d = np.diff(g.astype(int))
    return [float(t[i + 1]) for i in np.flatnonzero(d == -1)], [
        float(t[i + 1]) for i in np.flatnonzero(d == 1)
    ]


def _delays(label: list[float], pred: list[float]) -> list[float | None]:
    out: list[float | None] = []
    for tl in label:
        near = [tp - tl for tp in pred if abs(tp - tl) <= TRANSITION_MATCH_S]
        out.append(round(min(near, key=abs), 3) if near else None)
    return out


def _label_source(flight: Flight) -> str:
    has_pos = "mocap" in flight and "position" in flight["mocap"]
    has_mot = "esc" in flight
    if has_pos and has_mot:
        return "motors and height"
    if has_pos:
        return "height alone (no motor stream)"
    return "motors alone (no position)"


def status_validation(
    root: Path, sets: Sequence[str] = STATUS_SETS, max_files: int | None = None
) -> dict[str, Any]:
    """Section 4 of the module docstring."""
    try:
        from estimators.baselines import CommandThresholdBaseline
        from estimators.features import compute_inputs

        baseline_error = None
    except ImportError as exc:  # estimators not importable: say so in the table
        CommandThresholdBaseline = compute_inputs = None  # noqa: N806
        baseline_error = f"not run: estimators.baselines not importable ({exc})"
    res: dict[str, Any] = {}
    for name, files in _sets_with_files(root, sets, max_files, res):
        flights: list[dict[str, Any]] = []
        feats: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for rel, fl in _readable_flights(root, name, files, flights):
            if "mocap" not in fl and "esc" not in fl:
                flights.append(
                    {"file": rel, "skipped": "no labels: neither motors (esc) nor position (mocap)"}
                )
                continue
            base = fl["mocap"] if "mocap" in fl and "position" in fl["mocap"] else fl["esc"]
            t = (
                np.arange(math.ceil(base.t[0] * STATUS_RATE_HZ), math.floor(base.t[-1] * STATUS_RATE_HZ) + 1)
                / STATUS_RATE_HZ
            )
            og, _ = floor_mask(fl, t)
            up, down = transitions(t, og)
            row = {
                "file": rel,
                "duration_s": round(fl.duration, 2),
                "labels_from": _label_source(fl),
                "on_ground_share": round(float(np.mean(og)), 3),
                "takeoff_s": [round(x - t[0], 2) for x in up],
                "touchdown_s": [round(x - t[0], 2) for x in down],
            }
            flights.append(row)
            if compute_inputs is not None and "esc" in fl and "command" in fl["esc"]:
                try:
                    tf, x = compute_inputs(fl, STATUS_BASELINE_DEFINITION)
                except FlightLogError as exc:
                    row["baseline"] = f"not run: {exc}"
                    continue
                lab, _ = floor_mask(fl, tf)
                feats[rel] = (tf, x, lab.astype(float))
        entry: dict[str, Any] = {"present": True, "flights": flights}
        labelled = [r for r in flights if "on_ground_share" in r]
        if labelled:
            entry["labels_from"] = sorted({r["labels_from"] for r in labelled})
            entry["on_ground_share_mean"] = round(float(np.mean([r["on_ground_share"] for r in labelled])), 3)
        if baseline_error:
            entry["baseline"] = baseline_error
        elif not feats:
            entry["baseline"] = (
                "not run: no esc.command in these logs (the baseline thresholds the mean ESC command)"
            )
        else:
            entry["baseline"] = _status_baseline(CommandThresholdBaseline, feats, flights)
        entry["network"] = _status_network_line()
        res[name] = entry
    return res


def _status_baseline(cls, feats: dict[str, tuple], flights: list[dict[str, Any]]) -> dict[str, Any]:
    """Leave-one-flight-out threshold baseline: accuracy and transition delays per held-out flight."""
    names = sorted(feats)
    accs, delays_up, delays_down = [], [], []
    fit_on = (
        "the other flights of the set (leave one flight out)"
        if len(names) > 1
        else "the flight itself (one flight)"
    )
    for rel in names:
        train = [k for k in names if k != rel] or [rel]
        model = cls(STATUS_BASELINE_DEFINITION).fit(
            [feats[k][1] for k in train], [feats[k][2] for k in train]
        )
        tf, x, lab = feats[rel]
        pred = model.predict(x) > 0.5
        acc = float(np.mean(pred == (lab > 0.5)))
        lu, ld = transitions(tf, lab > 0.5)
        pu, pd = transitions(tf, pred)
        du, dd = _delays(lu, pu), _delays(ld, pd)
        row = next(r for r in flights if r["file"] == rel)
        row["baseline"] = {
            "threshold": round(float(model.threshold), 4),
            "accuracy": round(acc, 4),
            "takeoff_delay_s": du,
            "touchdown_delay_s": dd,
        }
        accs.append(acc)
        delays_up += [d for d in du if d is not None]
        delays_down += [d for d in dd if d is not None]
    return {
        "method": "estimators.baselines.CommandThresholdBaseline (mean ESC command below a threshold)",
        "fitted_on": fit_on,
        "flights": len(names),
        "accuracy_mean": round(float(np.mean(accs)), 4),
        "accuracy_min": round(float(np.min(accs)), 4),
        "takeoff_delay_s_mean_abs": round(float(np.mean(np.abs(delays_up))), 3) if delays_up else None,
        "touchdown_delay_s_mean_abs": round(float(np.mean(np.abs(delays_down))), 3) if delays_down else None,
        "transitions_matched": len(delays_up) + len(delays_down),
    }


def _status_network_line() -> str:
    try:
        from estimators.model import default_models_path

        have = (default_models_path() / "status").exists() or any(default_models_path().glob("status*"))
    except Exception:  # noqa: BLE001  (any failure to locate models means: none to run)
        have = False
    if not have:
        return "not run: no trained models"
    return (
        "not run: aio validate does not run the trained networks (the shipped status network reads the "
        "anemometers, which no real log has; status networks trained on these logs, leave one flight "
        "out, with the substitutes each set allows: python bench/real_status.py --train-network DIR)"
    )


# ------------------------------------------------------------------------------ everything
def validate(
    root: Path,
    out_dir: Path | None = None,
    max_files: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """The whole validation (module docstring); PNGs into ``out_dir`` when given."""
    from flightlog.capabilities import PARTS

    return {
        "root": str(root),
        "sets": read_sets(root, progress),
        "parts": [p.name for p in PARTS],
        "attitude": attitude_validation(root, out_dir=out_dir, max_files=max_files),
        "status": status_validation(root, max_files=max_files),
    }


# ------------------------------------------------------------------------------ rendering
#: one piece of the report: ("h", level, text) | ("p", text) | ("table", headers, rows) |
#: ("img", file, caption)
Block = tuple


def _f3(v: Sequence[float] | None) -> str:
    return "-" if v is None else " / ".join(f"{x:.2f}" for x in v)


def report_blocks(summary: Mapping[str, Any]) -> list[Block]:
    """The report as blocks, rendered as text, Markdown and HTML alike."""
    b: list[Block] = [
        ("h", 1, "Validation on the shared real logs"),
        ("p", f"Real-log folder: {summary['root']}"),
    ]
    sets = summary["sets"]
    # 1. reading
    b.append(("h", 2, "1. Every file of every set reads; frame checks"))
    rows = []
    for name, e in sets.items():
        if not e["present"]:
            rows.append([name, "absent", "-", "-", "-", "-", "-"])
            continue
        d = e["duration_s"]
        fc = e["frame_checks"]
        rows.append(
            [
                name,
                f"{e['read']}/{e['files']}",
                str(len(e["failed"])),
                f"{d['total']:.0f} ({d['min']}-{d['max']})" if e["read"] else "-",
                ", ".join(f"{s} {n}" for s, n in sorted(e["streams"].items())),
                f"{fc['passed']} / {fc['failed']} / {fc['n/a']}",
                "ok" if not e["failed"] and not fc["failed"] else "FAIL",
            ]
        )
    b.append(
        (
            "table",
            [
                "set",
                "read",
                "failed",
                "duration s total (min-max)",
                "streams (files)",
                "checks pass / fail / n/a",
                "",
            ],
            rows,
        )
    )
    rows = []
    for name, e in sets.items():
        if not e["present"]:
            continue
        for check, c in e["frame_checks"]["by_check"].items():
            rows.append([name, check, c["criterion"], str(c["passed"]), str(c["failed"]), str(c["n/a"])])
    b.append(("table", ["set", "check", "criterion", "pass", "fail", "n/a"], rows))
    fails = [(n, x) for n, e in sets.items() for x in e.get("failed", [])]
    for n, x in fails:
        b.append(("p", f"read failure {n}/{x['file']}: {x['error']}"))
    for n, e in sets.items():
        for line in e.get("frame_checks", {}).get("failures", []):
            b.append(("p", f"check failed {n}/{line}"))
    # 2. capabilities
    b.append(("h", 2, "2. Capability map (files of the set supporting each part)"))
    present = [n for n, e in sets.items() if e["present"] and e["read"]]
    rows = []
    for part in summary["parts"]:
        r = [part]
        for n in present:
            c = sets[n]["capabilities"].get(part, {"supported": 0, "of": 0})
            r.append(f"{c['supported']}/{c['of']}")
        rows.append(r)
    b.append(("table", ["part", *present], rows))
    b.append(("h", 3, "Skipped parts and why (identical lines of a set merged)"))
    rows = []
    for n in present:
        all_files = [fl["file"] for fl in sets[n]["flights"]]
        which: dict[str, list[str]] = {}
        for fl in sets[n]["flights"]:
            for line in fl["skipped"]:
                which.setdefault(line, []).append(fl["file"])
        for line, files in which.items():
            k = len(files)
            rows.append([n, line, f"{k}/{sets[n]['read']}{_which(files, all_files)}"])
    b.append(("table", ["set", "skipped part: lacks", "flights"], rows))
    # 3. attitude
    b.append(("h", 2, "3. Attitude filter against the reference attitude (RMSE roll / pitch / yaw, deg)"))
    rows = []
    notes = []
    for name, e in summary["attitude"].items():
        if not e["present"]:
            rows.append([name, e["note"], "-", "-", "-"])
            continue
        n = len([f for f in e["flights"] if "rmse_deg_without_kinematic" in f])
        for key, label in (
            ("rmse_deg_without_kinematic", "filter, no kinematic acceleration"),
            ("rmse_deg_with_kinematic", "filter, kinematic acceleration from mocap"),
            ("rmse_deg_with_kinematic_fast", f"same, alpha9 = {FAST_ALPHA9:g} rad/s (default 0.1)"),
        ):
            if key in e:
                rows.append([name, label, _f3(e[key]["mean"]), _f3(e[key]["max"]), f"{e[key]['flights']}"])
        rows.append([name, f"onboard estimate: {e['onboard_estimate']}", "-", "-", str(n)])
        notes.append(f"{name}: reference = {e['reference']}. {e['filter']}.")
        inits = sorted({f["init"] for f in e["flights"] if "init" in f})
        evals = sorted({f["evaluated_on"].split(" (")[0] for f in e["flights"] if "evaluated_on" in f})
        notes.append(f"{name}: initial state: {'; '.join(inits)}. Scored on: {', '.join(evals)}.")
    b.append(("table", ["set", "estimate", "mean over flights", "worst flight", "flights"], rows))
    for line in notes:
        b.append(("p", line))
    rows = []
    for name, e in summary["attitude"].items():
        for f in e.get("flights", []):
            if "rmse_deg_without_kinematic" in f:
                rows.append(
                    [
                        name,
                        f["file"],
                        f"{f['duration_s']:.1f}",
                        _f3(f["rmse_deg_without_kinematic"]),
                        _f3(f.get("rmse_deg_with_kinematic")),
                        _f3(f.get("rmse_deg_with_kinematic_fast")),
                    ]
                )
            else:
                rows.append([name, f["file"], "-", f"skipped: {f['skipped']}", "-", "-"])
    b.append(
        (
            "table",
            [
                "set",
                "flight",
                "s",
                "no kinematic acc.",
                "mocap kinematic acc.",
                f"same, alpha9 {FAST_ALPHA9:g}",
            ],
            rows,
        )
    )
    for name, e in summary["attitude"].items():
        if "figure" in e:
            b.append(("img", e["figure"], f"{name}: attitude errors over time, {e['figure_flight']}"))
    # 4. status
    b.append(("h", 2, "4. Flight-status labels (motors and height) and the status baseline"))
    rows = []
    for name, e in summary["status"].items():
        if not e["present"]:
            rows.append([name, e["note"], "-", "-", "-", "-"])
            continue
        bl = e["baseline"]
        if isinstance(bl, dict):
            acc = f"{bl['accuracy_mean']:.4f} (min {bl['accuracy_min']:.4f})"
            dl = f"{bl['takeoff_delay_s_mean_abs']} / {bl['touchdown_delay_s_mean_abs']}"
        else:
            acc, dl = bl, "-"
        rows.append(
            [
                name,
                "; ".join(e.get("labels_from", [])),
                f"{e.get('on_ground_share_mean', '-')}",
                "threshold baseline",
                acc,
                dl,
            ]
        )
        rows.append([name, "", "", "status network", e["network"], "-"])
    b.append(
        (
            "table",
            [
                "set",
                "labels from",
                "on-ground share (mean)",
                "estimator",
                "accuracy",
                "|delay| takeoff / touchdown s",
            ],
            rows,
        )
    )
    b.append(
        (
            "p",
            "Baseline fitted leave-one-flight-out within each set; a delay is the baseline's transition "
            f"minus the label's (nearest of the same kind within {TRANSITION_MATCH_S:g} s). Labels from "
            "the motors alone (no position) make the motor-threshold baseline agree with them by "
            "construction. A negative takeoff delay: the baseline says 'in the air' once the motors "
            "spin up, the labels once the height leaves the floor.",
        )
    )
    rows = []
    for name, e in summary["status"].items():
        for f in e.get("flights", []):
            if "on_ground_share" not in f:
                rows.append([name, f["file"], "-", "-", "-", f"skipped: {f['skipped']}"])
                continue
            bl = f.get("baseline")
            btxt = (
                f"acc {bl['accuracy']:.4f}, delays {bl['takeoff_delay_s']} / {bl['touchdown_delay_s']} s"
                if isinstance(bl, dict)
                else (bl or "-")
            )
            rows.append(
                [
                    name,
                    f["file"],
                    f"{f['on_ground_share']:.3f}",
                    ", ".join(map(str, f["takeoff_s"])) or "-",
                    ", ".join(map(str, f["touchdown_s"])) or "-",
                    btxt,
                ]
            )
    b.append(("table", ["set", "flight", "on ground", "takeoff s", "touchdown s", "baseline"], rows))
    return b


def _which(files: Sequence[str], all_files: Sequence[str], show: int = 3) -> str:
    """Which flights of a set a line concerns: none named when all, else the few (or the few not)."""
    if len(files) == len(all_files):
        return ""
    rest = [f for f in all_files if f not in set(files)]
    names, lead = (files, "") if len(files) <= len(rest) else (rest, "all but ")
    more = f", +{len(names) - show}" if len(names) > show else ""
    return f" ({lead}{', '.join(names[:show])}{more})"


def _cell_md(x: str) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def render_text(blocks: Sequence[Block], with_images: bool = False) -> str:
    out: list[str] = []
    for blk in blocks:
        kind = blk[0]
        if kind == "h":
            out += ["", blk[2], "=" * len(blk[2]) if blk[1] <= 2 else "-" * len(blk[2])]
        elif kind == "p":
            out.append(blk[1])
        elif kind == "table":
            headers, rows = blk[1], blk[2]
            w = [
                max(len(str(h)), *(len(str(r[i])) for r in rows)) if rows else len(str(h))
                for i, h in enumerate(headers)
            ]
            out.append("  ".join(str(h).ljust(w[i]) for i, h in enumerate(headers)).rstrip())
            for r in rows:
                out.append("  ".join(str(c).ljust(w[i]) for i, c in enumerate(r)).rstrip())
        elif kind == "img" and with_images:
            out.append(f"figure: {blk[1]} ({blk[2]})")
    return "\n".join(out).strip() + "\n"


def render_markdown(blocks: Sequence[Block]) -> str:
    out: list[str] = []
    for blk in blocks:
        kind = blk[0]
        if kind == "h":
            out += ["#" * blk[1] + " " + blk[2], ""]
        elif kind == "p":
            out += [blk[1], ""]
        elif kind == "table":
            out.append("| " + " | ".join(_cell_md(h) for h in blk[1]) + " |")
            out.append("|" + "---|" * len(blk[1]))
            out += ["| " + " | ".join(_cell_md(c) for c in r) + " |" for r in blk[2]]
            out.append("")
        elif kind == "img":
            out += [f"![{blk[2]}]({blk[1]})", "", f"*{blk[2]}*", ""]
    return "\n".join(out)


def render_html(blocks: Sequence[Block], out_dir: Path) -> str:
    e = html.escape
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>aio validate</title><style>"
        "body{font-family:sans-serif;max-width:1200px;margin:2em auto;font-size:14px}"
        "table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #ccc;padding:3px 6px;text-align:left}"
        "th{background:#eee}img{max-width:100%}</style></head><body>"
    ]
    for blk in blocks:
        kind = blk[0]
        if kind == "h":
            parts.append(f"<h{blk[1]}>{e(blk[2])}</h{blk[1]}>")
        elif kind == "p":
            parts.append(f"<p>{e(blk[1])}</p>")
        elif kind == "table":
            parts.append("<table><tr>" + "".join(f"<th>{e(str(h))}</th>" for h in blk[1]) + "</tr>")
            parts += ["<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in blk[2]]
            parts.append("</table>")
        elif kind == "img":
            data = base64.b64encode((out_dir / blk[1]).read_bytes()).decode()
            img = f"<img src='data:image/png;base64,{data}' alt='{e(blk[2])}'>"
            parts.append(f"<figure>{img}<figcaption>{e(blk[2])}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _atomic_write_bytes(path: Path, write: Callable[[Any], None]) -> None:
    buf = io.BytesIO()
    write(buf)
    write_bytes_atomic(path, buf.getvalue())


def _atomic_write_text(path: Path, text: str) -> None:
    _atomic_write_bytes(path, lambda f: f.write(text.encode("utf-8")))


def write_report(summary: Mapping[str, Any], out_dir: Path) -> dict[str, Path]:
    """``report.md``, ``report.html`` (PNGs embedded) and ``summary.json`` in ``out_dir``."""
    blocks = report_blocks(summary)
    paths = {
        "markdown": out_dir / "report.md",
        "html": out_dir / "report.html",
        "json": out_dir / "summary.json",
    }
    _atomic_write_text(paths["markdown"], render_markdown(blocks))
    _atomic_write_text(paths["html"], render_html(blocks, out_dir))
    _atomic_write_text(paths["json"], json.dumps(json_safe(summary), indent=1, allow_nan=False) + "\n")
    return paths
