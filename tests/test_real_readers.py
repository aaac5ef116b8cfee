"""Frame checks of every reader on the shared real logs (skipped when the logs are absent).

Each check is physics that a reader with a wrong sign, axis order, quaternion order or unit fails:

* at rest (motors off, or the first second of a log that starts on the ground) the specific force
  is about (0, 0, -9.81) m/s^2 in FRD;
* IMU specific force rotated into NED by the log's attitude plus gravity matches the ground truth
  acceleration (given, or differentiated from the ground-truth velocity), both low-passed to the
  same band: per-axis correlation and gain near 1;
* the gyro, integrated over short spans, gives the attitude change of the log's attitude
  (per-axis correlation and gain of the body rotation vectors near 1);
* where there is no accelerometer (Neural-Fly), the ground truth's own specific force
  ``a - g`` seen in the body frame points along body -z (thrust), and a thrust-only model
  ``R(q) (0, 0, -|a - g|) + g`` follows the ground-truth acceleration axis by axis: these fail
  when the attitude's order or the world's up axis is wrong;
* quaternions are unit; velocity is the derivative of position.

``python tests/test_real_readers.py`` prints the figures of every file.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from eval.validate import (  # the checks live in eval.validate, which the validation report uses too
    SETS,
    G,
    accel_check,
    all_checks,
    gyro_check,
    rest_check,
    set_files,
    thrust_axis_check,
    thrust_model_check,
    unit_quaternions,
    velocity_check,
)
from eval.validate import axes_out_of_range as _axes_ok
from eval.validate import gain_corr as _gain_corr
from eval.validate import lowpass as _lowpass
from flightlog import Stream
from flightlog.frames import ned_from_enu, q_enu_flu_from_q_ned_frd, rotation_from_wxyz
from flightlog.readers import detect_format, read_flight


# ------------------------------------------------------------------------------ tests
@pytest.mark.parametrize("name", sorted(SETS))
def test_every_file_of_every_set_reads(real_data, name):
    files = set_files(real_data, name)
    assert files, f"no files in {real_data / name}"
    fmt = SETS[name][0]
    for f in files:
        assert detect_format(f) == fmt, f
        flight = read_flight(f)
        assert flight.streams and flight.duration > 1.0, f
        assert unit_quaternions(flight) < 1e-6, f
        if "mocap" in flight:
            assert "mocap_provenance" in flight.metadata, f
        assert "truth" not in flight, f"{f}: a real log must not carry simulator truth"


def _sample(files: list[Path], k: int) -> list[Path]:
    idx = np.linspace(0, len(files) - 1, min(k, len(files))).round().astype(int)
    return [files[i] for i in sorted(set(idx))]


def test_dido_frames(real_data):
    import h5py

    def seconds(f: Path) -> float:
        with h5py.File(f, "r") as h5:
            return float(h5["ts"][-1] - h5["ts"][0])

    long = [f for f in set_files(real_data, "dido") if seconds(f) > 10.0]
    for f in _sample(long, 4):
        fl = read_flight(f)
        acc, gyr = accel_check(fl), gyro_check(fl)
        assert not _axes_ok(acc, 0.9, 1.1, 0.95, min_std=0.3), (f, _axes_ok(acc, 0.9, 1.1, 0.95, 0.3))
        assert not _axes_ok(gyr, 0.9, 1.1, 0.95, min_std=0.005), (f, _axes_ok(gyr, 0.9, 1.1, 0.95, 0.005))
        vel = velocity_check(fl)
        assert np.all(vel["corr"] > 0.99) and np.all(np.abs(vel["gain"] - 1) < 0.05), (f, vel)
        # in flight only: mean specific force near (0, 0, -g) and thrust along body -z
        mean_f = fl["imu"]["accel"].mean(axis=0)
        assert abs(mean_f[2] + G) < 0.6 and np.hypot(*mean_f[:2]) < 0.6, (f, mean_f)
        assert thrust_axis_check(fl)["cos_to_minus_z"] > 0.99
        # angular acceleration is the derivative of the body angular velocity (not of the world one)
        m = fl["mocap"]
        alpha = _lowpass(m["angular_acceleration"], m.rate_hz, 10.0)
        d_body = _lowpass(np.gradient(m["angular_velocity"], m.t, axis=0), m.rate_hz, 10.0)
        w_ned = rotation_from_wxyz(m["q"]).apply(m["angular_velocity"])
        d_world = _lowpass(np.gradient(w_ned, m.t, axis=0), m.rate_hz, 10.0)
        rms_body = np.sqrt(np.mean((alpha - d_body) ** 2))
        rms_world = np.sqrt(np.mean((alpha - d_world) ** 2))
        assert rms_body < 0.01 and rms_body < 0.1 * rms_world, (f, rms_body, rms_world)
        # the IMU gyro and the ground-truth body rate agree axis by axis
        gain, corr = _gain_corr(m["angular_velocity"], fl["imu"]["gyro"])
        assert np.all(corr > 0.9), (f, corr)


def test_neuromhe_frames(real_data):
    for f in set_files(real_data, "neuromhe-px4"):
        fl = read_flight(f)
        rest = rest_check(fl)
        assert rest is not None and np.allclose(rest["mean"], [0, 0, -G], atol=0.3), (f, rest)
        # 50 Hz snapshots of the IMU alias vibration into the band: looser than DIDO's 400 Hz
        acc = accel_check(fl)
        assert not _axes_ok(acc, 0.7, 1.35, 0.6, min_std=0.3), (f, _axes_ok(acc, 0.7, 1.35, 0.6, 0.3))
        gyr = gyro_check(fl)
        assert not _axes_ok(gyr, 0.9, 1.15, 0.85, min_std=0.005), (f, _axes_ok(gyr, 0.9, 1.15, 0.85, 0.005))
        assert "EKF" in fl.metadata["mocap_provenance"]
        # the EKF's position is pulled to the motion capture, its velocity less so: correlation only
        vel = velocity_check(fl)
        assert np.all(vel["corr"] > 0.9), (f, vel)


def test_neuralfly_frames(real_data):
    files = set_files(real_data, "neural-fly")
    for f in _sample(files, 3) + [f for f in files if "nowind" in f.name][:1]:
        fl = read_flight(f)
        gyr = gyro_check(fl)
        # yaw hardly moves in these flights; it is checked where it does (no wind, std > 6 mrad)
        min_std = 0.006 if "nowind" in f.name else 0.02
        assert not _axes_ok(gyr, 0.9, 1.1, 0.95, min_std=min_std), (f, _axes_ok(gyr, 0.9, 1.1, 0.95, min_std))
        # in wind the drag tilts the specific force off the thrust axis by up to ~18 degrees
        th = thrust_axis_check(fl)
        assert th["cos_to_minus_z"] > 0.94 and abs(th["mean_specific_force_frd"][2] + G) < 1.5, (f, th)
        # the thrust tilts the way the vehicle accelerates (east is the figure-8's long axis)
        tm = thrust_model_check(fl)
        assert tm["corr"][1] > 0.85 and 0.8 < tm["gain"][1] < 1.2 and tm["corr"][0] > 0.5, (f, tm)
        assert tm["corr"][2] > 0.98 and abs(tm["gain"][2] - 1) < 0.05, (f, tm)
        vel = velocity_check(fl)
        # the figure-8 lies in the source's x-z plane, i.e. NED east-down
        assert np.all(vel["corr"][[1, 2]] > 0.99) and np.all(np.abs(vel["gain"][[1, 2]] - 1) < 0.03), (f, vel)
        span = np.ptp(fl["mocap"]["position"], axis=0)
        assert span[1] > 1.0 and span[2] > 1.0 and span[0] < 0.3, (f, span)
        # the motor command follows the collective thrust set point
        cmd = fl["esc"]["command"].mean(axis=1)
        assert np.corrcoef(cmd, fl["setpoint"]["thrust"])[0, 1] > 0.95
        assert 0.3 < cmd.mean() < 0.7


def test_crazyflie_arpl_frames(real_data):
    for f in set_files(real_data, "crazyflie-arpl"):
        fl = read_flight(f)
        rest = rest_check(fl)
        assert rest is not None and rest["n"] > 1000
        assert np.allclose(rest["mean"], [0, 0, -G], atol=0.4), (f, rest)
        assert np.all(np.abs(fl["imu"]["gyro"][: rest["n"] // 2].mean(axis=0)) < 0.05)
        cmd = fl["esc"]["command"]
        assert cmd.max() <= 1.0 and cmd.max() > 0.3  # 0..65535 scaled
        # with the motors on the thrust pushes along body -z: specific force z well below zero
        on = fl["esc"].resample(fl["imu"].t)["command"].mean(axis=1) > 0.3
        assert np.median(fl["imu"]["accel"][on, 2]) < -5.0


def test_crazypad_frames(real_data):
    files = set_files(real_data, "crazypad")
    kinds = {"motors": 0, "controller": 0}
    for f in files:
        fl = read_flight(f)
        m = fl["mocap"]
        if fl.metadata.get("esc_command_source") is None:
            kinds["motors"] += 1
            # starts on the ground: altitude near 0 and NED z rises (negative) in flight
            assert abs(m["position"][0, 2]) < 0.1 and m["position"][:, 2].min() < -0.2, f
            # the state estimate's acceleration (g, gravity removed) is the derivative of its velocity
            acc = _lowpass(m["acceleration"], m.rate_hz)
            dv = _lowpass(np.gradient(m["velocity"], m.t, axis=0), m.rate_hz)
            gain, corr = _gain_corr(dv, acc)
            assert corr[2] > 0.8 and 0.7 < gain[2] < 1.3, (f, gain, corr)
            assert 3.0 < fl["battery"]["voltage"].mean() < 4.3
            assert "yaw" not in m or np.all(np.abs(m["yaw"]) <= np.pi)
        else:
            kinds["controller"] += 1
            c = fl["controller"]
            # accelz: specific force along body z, -g at rest in FRD
            assert abs(np.median(c["accel_z"][:50]) + G) < 0.5, f
            assert "gyro" in fl["imu"] and "accel" not in fl["imu"]
            # the mixer's commands: hover at ~0.6 of full scale, and the airframe's yaw trim (its
            # rotors m1 and m3 above m2 and m4, as on every file of the same airframe that logs
            # the motors) comes out of the controller's yaw command with the logged sign
            u = fl["esc"]["command"]
            air = u.sum(axis=1) > 1.6
            s = u[air] / u[air].sum(axis=1, keepdims=True)
            assert air.sum() > 1000 and 0.5 < u[air].mean() < 0.75, f
            assert s[:, 0].mean() + s[:, 2].mean() > s[:, 1].mean() + s[:, 3].mean() + 0.03, f
            assert fl.metadata["esc_command_law"]["checked"] is False
        damage = fl.metadata["propeller_damage"]
        assert (damage is None) == (f.parent.name == "normal_flight"), f
        assert damage is None or damage["motor"] == 3
    assert kinds["motors"] > 0 and kinds["controller"] > 0


def test_px4_ulog_frames(real_data):
    fl = read_flight(real_data / "px4-ulog" / "sample.ulg")  # on the ground, disarmed, board tilted ~7 deg
    rest = rest_check(fl)
    assert rest is not None
    mean = rest["mean"]
    tilt = np.degrees(np.arccos(-mean[2] / np.linalg.norm(mean)))
    assert abs(np.linalg.norm(mean) - G) < 0.3 and tilt < 10.0, mean
    gyr = gyro_check(fl)  # the board is turned by hand: the gyro integrates to the EKF's attitude change
    assert np.all(gyr["corr"] > 0.99) and np.all(np.abs(gyr["gain"] - 1) < 0.05), gyr


def test_a_wrong_sign_or_order_fails_the_checks(real_data):
    """The checks are not blind: flipping an axis or the quaternion order breaks them."""
    f = set_files(real_data, "dido")[0]
    fl = read_flight(f)
    imu = fl["imu"]
    flipped = fl.with_stream(
        Stream(
            "imu", imu.t, {"accel": imu["accel"] * [1, -1, 1], "gyro": imu["gyro"] * [1, -1, 1]}, imu.specs
        )
    )
    assert _axes_ok(accel_check(flipped), 0.9, 1.1, 0.95)
    assert _axes_ok(gyro_check(flipped), 0.9, 1.1, 0.95, min_std=0.005)
    m = fl["mocap"]
    q = m["q"][:, [1, 2, 3, 0]]  # read as if scalar-last
    bad = fl.with_stream(Stream("mocap", m.t, {**m.fields, "q": q}, m.specs))
    assert _axes_ok(accel_check(bad), 0.9, 1.1, 0.95) and thrust_axis_check(bad)["cos_to_minus_z"] < 0.5
    # the body frame left in FLU (z up): specific force at +g on z, the thrust along +z
    flu = fl.with_stream(
        Stream("imu", imu.t, {"accel": imu["accel"] * [1, -1, -1], "gyro": imu["gyro"]}, imu.specs)
    )
    assert _axes_ok(accel_check(flu), 0.9, 1.1, 0.95)
    # the world left z up (ENU positions taken as NED without the swap and flip)
    up = Stream(
        "mocap", m.t, {**m.fields, "acceleration": m["acceleration"][:, [1, 0, 2]] * [1, 1, -1]}, m.specs
    )
    assert _axes_ok(accel_check(fl.with_stream(up)), 0.9, 1.1, 0.95)


def test_neuralfly_wrong_conventions_fail_the_checks(real_data):
    fl = read_flight(set_files(real_data, "neural-fly")[0])
    m = fl["mocap"]
    as_stored = Stream("mocap", m.t, {**m.fields, "q": m["q"][:, [1, 2, 3, 0]]}, m.specs)
    tm = thrust_model_check(fl.with_stream(as_stored))
    assert tm["corr"][1] < 0.5 and tm["corr"][2] < 0.5, tm
    # nothing converted: positions, velocities and attitude left in the source's ENU/FLU
    raw = {
        "position": ned_from_enu(m["position"]),
        "velocity": ned_from_enu(m["velocity"]),
        "q": q_enu_flu_from_q_ned_frd(m["q"]),
    }
    tm = thrust_model_check(fl.with_stream(Stream("mocap", m.t, raw, m.specs)))
    assert tm["corr"][0] < 0 and tm["corr"][1] < 0, tm
    imu = fl["imu"]
    flu = fl.with_stream(Stream("imu", imu.t, {"gyro": imu["gyro"] * [1, -1, -1]}, imu.specs))
    assert _axes_ok(gyro_check(flu), 0.9, 1.1, 0.95, min_std=0.02)


def test_capabilities_on_the_real_sets(real_data):
    from flightlog.capabilities import capabilities

    def rows(path):
        return {r["part"]: r for r in capabilities(read_flight(path))}

    dido = rows(set_files(real_data, "dido")[0])
    assert dido["attitude filter"]["supported"] and dido["attitude filter"]["reference"]
    assert dido["acceleration network"]["uses"]["motors"] == "esc.rpm"
    assert not dido["velocity network"]["supported"]
    mhe = rows(set_files(real_data, "neuromhe-px4")[0])
    assert mhe["attitude filter"]["supported"] and mhe["status network"]["supported"]
    assert "attitude.q" in mhe["attitude filter"]["reference"]["ground-truth attitude"]
    for name in ("crazyflie-arpl", "crazypad"):
        assert rows(set_files(real_data, name)[0])["status network"]["supported"], name
    nf = rows(set_files(real_data, "neural-fly")[0])
    assert nf["acceleration network"]["supported"] and not nf["attitude filter"]["supported"]


def test_cli_converts_one_file_of_every_set(real_data, tmp_path, capsys):
    from eval.cli import main
    from flightlog.storage import load_flight

    for name in sorted(SETS):
        src = set_files(real_data, name)[0]
        out = tmp_path / f"{name}.h5"
        assert main(["convert", str(src), str(out)]) == 0, name
        assert load_flight(out).equals(read_flight(src)), name
        assert main(["info", "--capabilities", str(src)]) == 0
    capsys.readouterr()


# ------------------------------------------------------------------------------ figures
def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:+.3f}" for x in v) + "]"


def main(root: Path) -> None:
    """Per file, then per set (min..max over its files, axes x y z), the figures of the checks."""
    for name in sorted(SETS):
        agg: dict[str, list[np.ndarray]] = {}
        for f in set_files(root, name):
            fl = read_flight(f)
            res = all_checks(fl)
            res["thrust_model"] = thrust_model_check(fl)
            parts = [f"{name}/{f.relative_to(root / name)}"]
            if res["rest"]:
                parts.append(f"rest({res['rest']['how']}) {_fmt(res['rest']['mean'])}")
                agg.setdefault("rest mean", []).append(res["rest"]["mean"])
            for key in ("accel", "gyro", "thrust_model", "velocity"):
                if res[key]:
                    parts.append(f"{key} gain {_fmt(res[key]['gain'])} corr {_fmt(res[key]['corr'])}")
                    agg.setdefault(f"{key} gain", []).append(res[key]["gain"])
                    agg.setdefault(f"{key} corr", []).append(res[key]["corr"])
            if res["thrust_axis"]:
                parts.append(f"thrust cos {res['thrust_axis']['cos_to_minus_z']:.4f}")
            print("  ".join(parts))
        print(f"== {name}: {len(set_files(root, name))} files")
        for key, vals in agg.items():
            v = np.array(vals)
            lo, hi = v.min(axis=0), v.max(axis=0)
            print(f"   {key:<18} " + "  ".join(f"{a:+.3f}..{b:+.3f}" for a, b in zip(lo, hi, strict=True)))


if __name__ == "__main__":
    from conftest import real_data_path  # noqa: E402

    main(Path(sys.argv[1]) if len(sys.argv) > 1 else real_data_path())
