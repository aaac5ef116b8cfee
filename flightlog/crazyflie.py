"""Reader for Crazyflie 2.1 micro-SD logs converted to CSV into a :class:`~flightlog.flight.Flight`.

Sources: the arpl logs (Eschmann et al., data-driven system identification, repository
arplaboratory/data-driven-system-identification, ``logs_crazyflie``, 1 kHz) and CrazyPAD
(Masalimov et al., Data 2024, repository AerialRoboticsUUST/CrazyPAD, ``data/motor_data``, 100 Hz).
One CSV per log: a ``timestamp`` column and one column per logged firmware variable, named
``group.name`` as in the firmware's log table. Logging configurations differ between files; this
reader takes the columns a file has (at least ``timestamp`` and one group below).

Conventions of the source (crazyflie-firmware) and what this reader does with them
----------------------------------------------------------------------------------
* ``timestamp``: milliseconds since the Crazyflie booted -> seconds (``t = timestamp / 1000``),
  not shifted; ``metadata["log_start_s"]`` is the first sample's time.
* Body frame: FLU (x forward, y left, z up; ``acc.z`` is +1 g at rest) -> FRD with
  :func:`flightlog.frames.frd_from_flu`. World frame of the state estimate: z up, taken as ENU
  (the Lighthouse / positioning frame is not geo-referenced, so "north" is its y axis) -> NED with
  :func:`flightlog.frames.ned_from_enu`.
* ``acc.x/y/z``: specific force in g (firmware ``sensors.acc``) -> m/s^2 with g = 9.80665.
  ``gyro.x/y/z``: deg/s -> rad/s.
* ``motor.m1..m4``: motor commands 0..65535 (the power distribution's output)
  -> ``esc.command = m / 65535``; ``pwm.m1_pwm..m4_pwm``: the PWM applied after the firmware's
  battery-voltage compensation (1.05-1.17 times ``motor.m*`` in CrazyPAD's flights at 3.5 V),
  also 0..65535 -> ``esc.pwm`` (0..1). Columns in the log's order m1..m4, recorded as
  ``metadata["motor_labels"] = ["m1", "m2", "m3", "m4"]`` with their places
  ``metadata["motor_layout"]`` = front-right, rear-right, rear-left, front-left (crazyflie-firmware
  ``power_distribution``'s X mixer: ``m1 = T - r + p + y``, ``m2 = T - r - p - y``, ``m3 = T + r -
  p + y``, ``m4 = T + r + p - y``; Bitcraze's motor diagram: M1 front-right CCW). The simulator's
  rotor order differs (PX4 quad-x); :func:`eval.gap.rotors.rotor_map` maps one to the other.
* ``pm.vbatMV``: battery voltage in millivolts -> ``battery.voltage`` (V).
* The command law (``metadata["esc_command_law"]``): the firmware's battery compensation
  (crazyflie-firmware ``motors.c``, brushed motors) reads ``motor.m*`` as a thrust demand, linear
  in thrust (``T = 60 g * m / 65535``), and applies the voltage of its thrust-voltage curve
  ``V(T) = -0.0006239 T^2 + 0.088 T`` (T in g): ``pwm = V(T) / V_bat``. Where a file has the
  motor, PWM and battery columns and its PWM follows that curve (median relative error below
  :data:`LAW_TOLERANCE` over the unsaturated samples above 20 % command; CrazyPAD's files: 0.015
  %), the reader records ``{"law": "thrust_linear", "thrust_full_scale": 60.0,
  "voltage_of_thrust": [-0.0006239, 0.088, 0.0], "median_error": ...}`` (units: g and V); the
  gap diagnosis's rotor candidate takes the thrust's exponent in the command from it
  (:mod:`eval.gap.candidates.rotor_thrust_loss`). Files without the check get no entry.
* ``metadata["airframe"]``: CrazyPAD's file names start with the last byte of the radio address
  of the Crazyflie that flew (``E8_log01.csv``: ``radio://0/80/2M/E7E7E7E7E8``; the authors'
  ``src/log_to_flash/E8``, ``E9`` logging configurations and their "address 8/9" folders): two
  airframes, recorded as ``"E8"``, ``"E9"`` (None for other names).
* ``stateEstimate.x/y/z`` (m), ``vx/vy/vz`` (m/s): the onboard Kalman estimate (Lighthouse-aided in
  CrazyPAD), world z up -> NED. ``stateEstimate.ax/ay/az``: world-frame acceleration in g with
  gravity removed (firmware ``kalmanCoreExternalizeState``: ``acc.z - 1``) -> m/s^2 NED.
  ``stateEstimate.roll`` and ``yaw`` are degrees in the z-up convention; there is no pitch column
  in these logs, so no attitude quaternion can be formed: roll (about body x, the same in FLU and
  FRD) and the NED heading ``yaw_ned = 90 deg - yaw`` are stored in rad as ``mocap.roll`` and
  ``mocap.yaw``.
* ``controller.*`` (the CrazyPAD ``E9`` files of ``cut_propeller_M3_2mm``, PID controller log
  group):

  - ``cmd_thrust`` (0..65535) -> ``controller.thrust_command`` (0..1);
  - ``cmd_roll``, ``cmd_pitch``, ``cmd_yaw`` (the rate controllers' int16-scaled outputs) ->
    ``controller.moment_command`` (raw, unit "1");
  - ``r_roll``, ``r_pitch``, ``r_yaw``: the gyro in rad/s with the firmware's legacy pitch sign
    (``r_pitch = -gyro.y``, crazyflie-firmware ``controller_pid.c``), so FRD gyro =
    ``(r_roll, r_pitch, -r_yaw)`` -> ``imu.gyro``; these files log no attitude, so this sign is
    taken from the firmware and not checked on the data;
  - ``accelz`` (body z specific force in g, +1 at rest) -> ``controller.accel_z`` (m/s^2, FRD z,
    -9.81 at rest); ``actuatorThrust`` -> ``controller.actuator_thrust`` (0..1 of 65535);
  - ``roll/pitch/yaw`` (attitude set point, deg) and ``rollRate/pitchRate/yawRate`` (rate set
    point, deg/s), in the firmware's convention, in rad and rad/s as
    ``controller.attitude_setpoint`` and ``controller.rate_setpoint``.
  - a file with these commands and no ``motor.m*`` columns gets ``esc.command`` reconstructed
    from them by the firmware's mixer (:func:`mixer_commands`; the logged commands are what the
    mixer reads, so this is the ``motor.m*`` the file would have logged, up to the one control
    tick by which ``cmd_thrust`` trails ``actuatorThrust``), with
    ``metadata["esc_command_source"] = "controller mixer"``. Its command law cannot be checked
    without the PWM and battery columns; it is recorded as the firmware's default build, the
    battery-compensated thrust-linear law of the files that carry those columns, with
    ``"checked": false`` and ``"median_error": null``.

Streams (each only when its columns are in the file)
----------------------------------------------------
==============  ===================================================================================
``imu``         ``accel`` (m/s^2 FRD), ``gyro`` (rad/s FRD); gyro only from the controller columns
``esc``         ``command`` (0..1; logged, or from the controller's commands), ``pwm`` (0..1)
``battery``     ``voltage`` (V)
``mocap``       ``position``, ``velocity``, ``acceleration`` (NED), ``roll``, ``yaw`` (rad): the onboard
                state estimate; provenance in ``metadata["mocap_provenance"]``
``controller``  see above
==============  ===================================================================================

CrazyPAD's folder names say which propeller was damaged: ``cut_propeller_M3_2mm/`` gives
``metadata["propeller_damage"] = {"motor": 3, "tip_cut_mm": 2.0}``, ``normal_flight/`` gives None.

Errors: a missing or truncated file, no ``timestamp`` column or no column this reader knows,
a cell that is not a number, non-finite values, time that does not strictly increase -> one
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
from .frames import frd_from_flu, ned_from_enu
from .stream import FieldSpec, Stream

#: Standard gravity (m/s^2), the firmware's unit "g" (crazyflie-firmware ``GRAVITY_MAGNITUDE``).
G0 = 9.80665
#: Full scale of the firmware's 16-bit motor and thrust commands.
FULL_SCALE = 65535.0
#: Column groups by which a Crazyflie log is recognised.
KNOWN_GROUPS = ("acc.", "gyro.", "motor.", "pwm.", "pm.", "stateEstimate.", "controller.")

_ACC = ("acc.x", "acc.y", "acc.z")
_GYRO = ("gyro.x", "gyro.y", "gyro.z")
_MOTOR = tuple(f"motor.m{i}" for i in range(1, 5))
#: The log's motor labels (esc columns in this order) and where each rotor sits (module docstring).
MOTOR_LABELS = ("m1", "m2", "m3", "m4")
MOTOR_LAYOUT = ("front-right", "rear-right", "rear-left", "front-left")
_PWM = tuple(f"pwm.m{i}_pwm" for i in range(1, 5))
_POS = tuple(f"stateEstimate.{k}" for k in "xyz")
_VEL = tuple(f"stateEstimate.v{k}" for k in "xyz")
_SACC = tuple(f"stateEstimate.a{k}" for k in "xyz")
_RATE = ("controller.r_roll", "controller.r_pitch", "controller.r_yaw")
_MOMENT = ("controller.cmd_roll", "controller.cmd_pitch", "controller.cmd_yaw")
_ATT_SP = ("controller.roll", "controller.pitch", "controller.yaw")
_RATE_SP = ("controller.rollRate", "controller.pitchRate", "controller.yawRate")

_CMD = FieldSpec("1", "rotor", "hold")
#: The firmware's thrust-voltage curve of the battery compensation (module docstring): full-scale
#: thrust (g) of a 65535 command and ``V(T) = a2 T^2 + a1 T + a0`` (V, T in g).
THRUST_FULL_SCALE_G = 60.0
VOLTAGE_OF_THRUST = (-0.0006239, 0.088, 0.0)
#: Largest median relative error of the logged PWM against the curve for the law to be recorded.
LAW_TOLERANCE = 0.01


def command_law(command: np.ndarray, pwm: np.ndarray, vbat: np.ndarray) -> dict[str, Any] | None:
    """The ``esc_command_law`` entry (module docstring) when the logged ``pwm`` (n, 4; 0..1) is the
    firmware's compensation of ``command`` (n, 4; 0..1) at the battery voltage ``vbat`` (n,; V),
    else None."""
    a2, a1, a0 = VOLTAGE_OF_THRUST
    thr = THRUST_FULL_SCALE_G * command
    with np.errstate(divide="ignore", invalid="ignore"):
        pred = (a2 * thr**2 + a1 * thr + a0) / vbat[:, None]
        m = (command > 0.2) & (pred < 0.999) & np.isfinite(pred) & (vbat[:, None] > 0)
        if np.count_nonzero(m) < 20:
            return None
        err = float(np.median(np.abs(pwm[m] / pred[m] - 1.0)))
    if not err < LAW_TOLERANCE:
        return None
    return {
        "law": "thrust_linear",
        "thrust_full_scale": THRUST_FULL_SCALE_G,
        "voltage_of_thrust": list(VOLTAGE_OF_THRUST),
        "units": "thrust g, voltage V",
        "median_error": err,
        "source": "crazyflie-firmware motors.c battery compensation, checked on this file's pwm",
    }


def mixer_commands(thrust: np.ndarray, moments: np.ndarray) -> np.ndarray:
    """The motor commands ``m1..m4`` (n, 4; 0..65535) the firmware's X mixer makes of the
    controller's thrust (n,) and roll, pitch, yaw commands (n, 3) (crazyflie-firmware
    ``power_distribution``, legacy mode: ``r = roll / 2``, ``p = pitch / 2`` truncated to int16,
    ``m1 = T - r + p + y``, ``m2 = T - r - p - y``, ``m3 = T + r - p + y``, ``m4 = T + r + p - y``),
    capped as the firmware does: a command above full scale lowers all four by its excess, one
    below zero is held at zero. The controller's logged ``cmd_yaw`` is already the mixer's yaw (the
    firmware negates the rate loop's output before logging it)."""
    thr = np.asarray(thrust, float)
    mo = np.asarray(moments, float)
    r, p, y = np.trunc(mo[:, 0] / 2.0), np.trunc(mo[:, 1] / 2.0), mo[:, 2]
    m = np.stack([thr - r + p + y, thr - r - p - y, thr + r - p + y, thr + r + p - y], axis=1)
    m = m - np.maximum(m.max(axis=1) - FULL_SCALE, 0.0)[:, None]
    return np.where(thr[:, None] > 0, np.clip(m, 0.0, FULL_SCALE), 0.0)


def is_crazyflie_header(header: list[str]) -> bool:
    """True when a CSV header has ``timestamp`` and at least one firmware log group this reader maps."""
    return "timestamp" in header and any(c.startswith(KNOWN_GROUPS) for c in header)


def read_crazyflie(path: str | os.PathLike[str]) -> Flight:
    """Read one Crazyflie uSD CSV (see the module docstring for the mapping)."""
    src = str(path)
    tab = Table(path)
    tab.require(["timestamp"], "a Crazyflie log needs a timestamp column in ms")
    t = tab.column("timestamp") * 1e-3
    check_time(src, "timestamp", t)
    used: list[str] = ["timestamp"]
    streams: list[Stream] = []
    notes: list[str] = []

    def partial(cols: tuple[str, ...], what: str) -> bool:
        have = [c for c in cols if c in tab]
        if have and len(have) != len(cols):
            raise FormatError(
                f"{src}: has {', '.join(have)} but not {', '.join(c for c in cols if c not in tab)} ({what})"
            )
        if have:
            used.extend(cols)
        return bool(have)

    imu_f: dict[str, np.ndarray] = {}
    imu_s: dict[str, FieldSpec] = {}
    if partial(_ACC, "accelerometer"):
        imu_f["accel"] = frd_from_flu(tab.columns(_ACC) * G0)
        imu_s["accel"] = FieldSpec("m/s^2", "frd")
    if partial(_GYRO, "gyro"):
        imu_f["gyro"] = frd_from_flu(np.deg2rad(tab.columns(_GYRO)))
        imu_s["gyro"] = FieldSpec("rad/s", "frd")
    elif partial(_RATE, "controller rates"):
        r = tab.columns(_RATE)
        imu_f["gyro"] = np.stack([r[:, 0], r[:, 1], -r[:, 2]], axis=1)
        imu_s["gyro"] = FieldSpec("rad/s", "frd")
        notes.append("imu.gyro from controller.r_roll, r_pitch, r_yaw: FRD = (r_roll, r_pitch, -r_yaw)")
    if imu_f:
        streams.append(Stream("imu", t, imu_f, imu_s))

    esc_f: dict[str, np.ndarray] = {}
    reconstructed = False
    if partial(_MOTOR, "motor commands"):
        esc_f["command"] = tab.columns(_MOTOR) / FULL_SCALE
    if partial(_PWM, "motor PWM"):
        esc_f["pwm"] = tab.columns(_PWM) / FULL_SCALE
    if not esc_f and all(c in tab for c in ("controller.cmd_thrust", *_MOMENT)):
        esc_f["command"] = (
            mixer_commands(tab.column("controller.cmd_thrust"), tab.columns(_MOMENT)) / FULL_SCALE
        )
        notes.append(
            "esc.command reconstructed from controller.cmd_thrust and cmd_roll/pitch/yaw through the "
            "firmware's X mixer (power_distribution legacy, capped); the file logs no motor columns"
        )
        reconstructed = True
    if esc_f:
        for k, v in esc_f.items():
            if np.any((v < 0) | (v > 1)):
                raise FormatError(f"{src}: {k} columns outside 0..65535; not Crazyflie motor commands")
        streams.append(Stream("esc", t, esc_f, dict.fromkeys(esc_f, _CMD)))

    if partial(("pm.vbatMV",), "battery"):
        streams.append(
            Stream("battery", t, {"voltage": tab.column("pm.vbatMV") * 1e-3}, {"voltage": FieldSpec("V")})
        )

    mo_f: dict[str, np.ndarray] = {}
    mo_s: dict[str, FieldSpec] = {}
    if partial(_POS, "state estimate position"):
        mo_f["position"], mo_s["position"] = ned_from_enu(tab.columns(_POS)), FieldSpec("m", "ned")
    if partial(_VEL, "state estimate velocity"):
        mo_f["velocity"], mo_s["velocity"] = ned_from_enu(tab.columns(_VEL)), FieldSpec("m/s", "ned")
    if partial(_SACC, "state estimate acceleration"):
        mo_f["acceleration"] = ned_from_enu(tab.columns(_SACC) * G0)
        mo_s["acceleration"] = FieldSpec("m/s^2", "ned")
    if partial(("stateEstimate.roll",), "roll"):
        mo_f["roll"], mo_s["roll"] = np.deg2rad(tab.column("stateEstimate.roll")), FieldSpec("rad")
    if partial(("stateEstimate.yaw",), "yaw"):
        yaw = np.deg2rad(90.0 - tab.column("stateEstimate.yaw"))
        mo_f["yaw"], mo_s["yaw"] = np.angle(np.exp(1j * yaw)), FieldSpec("rad")
    if partial(("stateEstimate.pitch",), "pitch"):
        notes.append("stateEstimate.pitch present but not used (legacy sign; roll and yaw only)")
    if mo_f:
        if "position" not in mo_f:
            raise FormatError(f"{src}: stateEstimate columns without x, y, z")
        streams.append(Stream("mocap", t, mo_f, mo_s))

    co_f: dict[str, np.ndarray] = {}
    co_s: dict[str, FieldSpec] = {}
    if partial(("controller.cmd_thrust",), "thrust command"):
        co_f["thrust_command"] = tab.column("controller.cmd_thrust") / FULL_SCALE
        co_s["thrust_command"] = FieldSpec("1", "", "hold")
    if partial(_MOMENT, "moment commands"):
        co_f["moment_command"], co_s["moment_command"] = tab.columns(_MOMENT), FieldSpec("1", "", "hold")
    if partial(("controller.accelz",), "accelz"):
        co_f["accel_z"] = -tab.column("controller.accelz") * G0
        co_s["accel_z"] = FieldSpec("m/s^2", "frd")
    if partial(("controller.actuatorThrust",), "actuator thrust"):
        co_f["actuator_thrust"] = tab.column("controller.actuatorThrust") / FULL_SCALE
        co_s["actuator_thrust"] = FieldSpec("1", "", "hold")
    if partial(_ATT_SP, "attitude set point"):
        co_f["attitude_setpoint"] = np.deg2rad(tab.columns(_ATT_SP))
        co_s["attitude_setpoint"] = FieldSpec("rad", "", "hold")
    if partial(_RATE_SP, "rate set point"):
        co_f["rate_setpoint"] = np.deg2rad(tab.columns(_RATE_SP))
        co_s["rate_setpoint"] = FieldSpec("rad/s", "", "hold")
    if co_f:
        streams.append(Stream("controller", t, co_f, co_s))

    if not streams:
        raise FormatError(f"{src}: no Crazyflie column this reader knows (groups {', '.join(KNOWN_GROUPS)})")
    unused = [c for c in tab.header if c and c not in used]
    meta: dict[str, Any] = {
        "source": src,
        "format": "crazyflie-csv",
        "reader": "flightlog.crazyflie.read_crazyflie",
        "motor_labels": list(MOTOR_LABELS),
        "motor_layout": list(MOTOR_LAYOUT),
        "time_reference": "seconds since the Crazyflie booted (timestamp / 1000)",
        "log_start_s": float(t[0]),
        "t_start_s": float(t[0]),
        "t_end_s": float(t[-1]),
        "duration_s": float(t[-1] - t[0]),
        "rate_hz": float((t.size - 1) / (t[-1] - t[0])) if t.size > 1 else 0.0,
        "source_frames": {
            "body": "FLU; converted to FRD by (x, y, z) -> (x, -y, -z)",
            "world": "state estimate z up, taken as ENU; converted to NED by (x, y, z) -> (y, x, -z)",
            "units": "acc in g (9.80665), gyro deg/s, motors 0..65535, vbat mV",
        },
        "columns_used": used,
        "unused_columns": unused,
        "notes": notes,
        "vehicle": {"name": "Crazyflie 2.1"},
    }
    if "command" in esc_f and "pwm" in esc_f and "pm.vbatMV" in used:
        law = command_law(esc_f["command"], esc_f["pwm"], tab.column("pm.vbatMV") * 1e-3)
        if law is not None:
            meta["esc_command_law"] = law
    if reconstructed:
        meta["esc_command_source"] = "controller mixer"
        # the law cannot be checked without the PWM and battery columns: the firmware's default
        # build (battery compensation on for brushed motors), as on the files that carry them
        meta["esc_command_law"] = {
            "law": "thrust_linear",
            "thrust_full_scale": THRUST_FULL_SCALE_G,
            "voltage_of_thrust": list(VOLTAGE_OF_THRUST),
            "median_error": None,
            "checked": False,
        }
    unit = re.match(r"(E[0-9A-F])_log\d+", Path(src).name)
    meta["airframe"] = unit[1] if unit else None
    cut = re.fullmatch(r"cut_propeller_M(\d)_(\d+(?:\.\d+)?)mm", Path(src).parent.name)
    if cut:  # CrazyPAD's folder names (README of the data set)
        meta["propeller_damage"] = {"motor": int(cut[1]), "tip_cut_mm": float(cut[2])}
    elif Path(src).parent.name == "normal_flight":
        meta["propeller_damage"] = None
    if "mocap" in {s.name for s in streams}:
        meta["mocap_provenance"] = (
            "the Crazyflie's onboard state estimate (stateEstimate.*: Kalman filter, "
            "Lighthouse-aided in CrazyPAD), not an external motion-capture measurement and not "
            "simulator truth; its acceleration is the rotated accelerometer minus gravity"
        )
    return Flight(streams, meta)
