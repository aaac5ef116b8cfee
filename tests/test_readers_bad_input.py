"""The CSV/HDF5 readers on small synthetic files: known conversions, and bad or foreign input.

No real data needed. Each synthetic file is written in its source's convention with values whose
project-frame result is known analytically (ENU (1, 2, 3) m is NED (2, 1, -3); 1 g up on a z-up
body is -9.80665 m/s^2 on FRD z; 90 deg/s about FLU y is -pi/2 rad/s about FRD y; a yaw of 90 deg
about ENU up faces north, NED heading 0). Bad files (truncated, missing columns, NaN, time going
back, binary junk) must give one :class:`FlightLogError` line naming the file, and through the CLI
exit status 2 with one ``aio: error:`` line and no output file.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eval.cli import main
from flightlog.errors import FlightLogError, FormatError, ValidationError
from flightlog.frames import rotation_from_wxyz
from flightlog.readers import detect_format, read_flight
from flightlog.storage import load_flight

G0 = 9.80665


# ------------------------------------------------------------------------------ writers
def write_crazyflie(path: Path, n: int = 50, *, with_motors: bool = True, with_state: bool = False) -> Path:
    """1 kHz arpl-style log: level, at rest, 1 g up, rolling at 90 deg/s about y; motors half."""
    cols = ["timestamp", "acc.x", "acc.y", "acc.z", "gyro.x", "gyro.y", "gyro.z"]
    rows = [[1000.0 + k, 0.0, 0.0, 1.0, 0.0, 90.0, 0.0] for k in range(n)]
    if with_motors:
        cols += [f"motor.m{i}" for i in range(1, 5)]
        for r in rows:
            r += [32767.5, 0.0, 65535.0, 13107.0]
    if with_state:
        cols += [
            "pm.vbatMV",
            "stateEstimate.x",
            "stateEstimate.y",
            "stateEstimate.z",
            "stateEstimate.az",
            "stateEstimate.ax",
            "stateEstimate.ay",
            "stateEstimate.yaw",
        ]
        for r in rows:
            r += [3700.0, 1.0, 2.0, 3.0, 0.5, 0.0, 0.0, 30.0]
    text = ",".join(cols) + "\n" + "".join(",".join(repr(v) for v in r) + "\n" for r in rows)
    path.write_text(text)
    return path


def write_neuralfly(path: Path, n: int = 40) -> Path:
    """Neural-Fly rows: at ENU (1, 2, 3), moving east at 1 m/s, yawed 90 deg (facing north)."""
    q_xyzw = Rotation.from_euler("z", 90, degrees=True).as_quat()  # body FLU -> ENU
    R = Rotation.from_quat(q_xyzw).as_matrix().tolist()
    header = ",t,p,p_d,v,v_d,q,R,w,T_sp,q_sp,hover_throttle,fa,pwm"
    lines = [header]
    for k in range(n):
        t = 0.02 * k
        cells = [
            str(k),
            repr(t),
            json.dumps([1.0 + t, 2.0, 3.0]),
            json.dumps([1.0, 2.0, 3.0]),
            json.dumps([1.0, 0.0, 0.0]),
            json.dumps([0.0, 0.0, 0.0]),
            json.dumps(q_xyzw.tolist()),
            json.dumps(R),
            json.dumps([0.0, 0.5, 0.0]),
            "[0.5]",
            json.dumps(q_xyzw.tolist()),
            "[0.49]",
            json.dumps([0.0, 0.0, 1.0]),
            json.dumps([1000.0, 1000.0, 1000.0, 1000.0]),
        ]
        lines.append(",".join(f'"{c}"' if c.startswith("[") else c for c in cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_dido(path: Path, n: int = 400, *, stamp_column: bool = True) -> Path:
    """DIDO datasets: hovering level, z up; rotors at 1.45e4 rpm."""
    ts = 1.6e9 + np.arange(n) / 400.0
    with h5py.File(path, "w") as h5:
        h5["ts"] = ts
        h5["acc"] = np.tile([0.0, 0.0, 9.81], (n, 1))
        h5["gyr"] = np.tile([0.0, 0.1, 0.0], (n, 1))
        rpm = np.full((n, 4), 1.45)
        h5["meas_rpm"] = np.column_stack([100.0 * ts, rpm]) if stamp_column else rpm
        h5["gt_p"] = np.tile([1.0, 2.0, 3.0], (n, 1))
        h5["gt_v"] = np.zeros((n, 3))
        h5["gt_acc"] = np.zeros((n, 3))
        h5["gt_q"] = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        h5["gt_gyr"] = np.tile([0.0, 0.1, 0.0], (n, 1))
        h5["gt_alpha"] = np.zeros((n, 3))
        h5["dynamic_params"] = np.arange(9.0)
    return path


def write_px4csv(folder: Path, n: int = 30, log: str = "log_1_2023-1-1-0-0-0") -> Path:
    """A ulog2csv export of sensor_combined, vehicle_attitude and vehicle_local_position."""
    folder.mkdir(parents=True, exist_ok=True)
    ts = 1_000_000 + 20_000 * np.arange(n)
    sc = [
        "timestamp,gyro_rad[0],gyro_rad[1],gyro_rad[2],accelerometer_m_s2[0],accelerometer_m_s2[1],accelerometer_m_s2[2]"
    ]
    sc += [f"{t},0.0,0.0,0.1,0.0,0.0,-9.81" for t in ts]
    (folder / f"{log}_sensor_combined_0.csv").write_text("\n".join(sc) + "\n")
    att = ["timestamp,q[0],q[1],q[2],q[3]"] + [f"{t},1.0,0.0,0.0,0.0" for t in ts]
    (folder / f"{log}_vehicle_attitude_0.csv").write_text("\n".join(att) + "\n")
    lp = ["timestamp,x,y,z,vx,vy,vz,ax,ay,az"] + [f"{t},1.0,2.0,-3.0,0.0,0.0,0.0,0.0,0.0,0.0" for t in ts]
    (folder / f"{log}_vehicle_local_position_0.csv").write_text("\n".join(lp) + "\n")
    return folder


# ------------------------------------------------------------------------------ conversions
def test_crazyflie_units_and_frames(tmp_path):
    f = read_flight(write_crazyflie(tmp_path / "cf.csv", with_state=True))
    assert f.metadata["format"] == "crazyflie-csv"
    imu = f["imu"]
    assert np.allclose(imu.t[:2], [1.0, 1.001])  # ms -> s, not shifted
    assert np.allclose(imu["accel"], [0.0, 0.0, -G0])  # +1 g on FLU z is -g on FRD z
    assert np.allclose(imu["gyro"], [0.0, -np.pi / 2, 0.0])  # FLU y -> FRD -y, deg -> rad
    assert np.allclose(f["esc"]["command"], [0.5, 0.0, 1.0, 0.2])
    assert np.allclose(f["battery"]["voltage"], 3.7)
    m = f["mocap"]
    assert np.allclose(m["position"], [2.0, 1.0, -3.0])  # ENU -> NED
    assert np.allclose(m["acceleration"], [0.0, 0.0, -0.5 * G0])  # g, up -> m/s^2, down
    assert np.allclose(m["yaw"], np.radians(60.0))  # 30 deg from east, counter-clockwise = 60 deg from north
    assert "onboard" in f.metadata["mocap_provenance"]


def test_crazyflie_takes_the_columns_a_file_has(tmp_path):
    f = read_flight(write_crazyflie(tmp_path / "imu_only.csv", with_motors=False))
    assert set(f.streams) == {"imu"}
    p = tmp_path / "events.csv"
    p.write_text(
        "timestamp,stateEstimate.x,stateEstimate.y,stateEstimate.z,controller.cmd_thrust,"
        "controller.r_roll,controller.r_pitch,controller.r_yaw,controller.accelz\n"
        + "".join(f"{10 * k},0,0,0,{65535 * 0.25},0.1,0.2,0.3,1.0\n" for k in range(20))
    )
    g = read_flight(p)
    assert set(g.streams) == {"imu", "mocap", "controller"}
    assert np.allclose(g["imu"]["gyro"], [0.1, 0.2, -0.3])  # r_pitch already -gyro.y; r_yaw about up
    assert np.allclose(g["controller"]["thrust_command"], 0.25)
    assert np.allclose(g["controller"]["accel_z"], -G0)


def test_crazyflie_motor_commands_from_the_controller_stream(tmp_path):
    """Without motor columns, the controller's thrust and moment commands through the firmware's
    X mixer (m1 = T - r + p + y, ..., r and p half the roll and pitch commands), capped."""
    from flightlog.crazyflie import mixer_commands

    rows = [(0, 0, 0, 0), (40000, 3000, -1000, 5000), (40000, 3001, 0, 0), (64000, 0, 0, 4000)]
    p = tmp_path / "events.csv"
    p.write_text(
        "timestamp,stateEstimate.x,stateEstimate.y,stateEstimate.z,controller.cmd_thrust,"
        "controller.cmd_roll,controller.cmd_pitch,controller.cmd_yaw\n"
        + "".join(f"{10 * k},0,0,0,{t},{r},{q},{y}\n" for k, (t, r, q, y) in enumerate(rows))
    )
    f = read_flight(p)
    m = f["esc"]["command"] * 65535.0
    assert np.allclose(m[0], 0.0)
    assert np.allclose(m[1], [40000 - 1500 - 500 + 5000, 40000 - 1500 + 500 - 5000,
                              40000 + 1500 + 500 + 5000, 40000 + 1500 - 500 - 5000])  # fmt: skip
    assert np.allclose(m[2], [38500, 38500, 41500, 41500])  # int16 halving truncates 1500.5
    assert np.allclose(m[3], [65535, 65535 - 8000, 65535, 65535 - 8000])  # 68000 caps all by 2465
    assert np.allclose(mixer_commands(np.array([40000.0]), np.array([[3000.0, -1000, 5000]])), m[1])
    assert f.metadata["esc_command_source"] == "controller mixer"
    assert f.metadata["esc_command_law"]["checked"] is False
    assert any("mixer" in n for n in f.metadata["notes"])


def test_neuralfly_frames_and_quaternion_order(tmp_path):
    f = read_flight(write_neuralfly(tmp_path / "custom_figure8_baseline_35wind.csv"))
    assert f.metadata["format"] == "neural-fly-csv"
    assert f.metadata["wind_speed_m_s"] == 4.2 and f.metadata["controller"] == "baseline"
    m = f["mocap"]
    assert np.allclose(m["position"][0], [2.0, 1.0, -3.0])
    assert np.allclose(m["velocity"], [0.0, 1.0, 0.0])  # moving east
    r = rotation_from_wxyz(m["q"][0])
    assert np.allclose(r.apply([1.0, 0.0, 0.0]), [1.0, 0.0, 0.0], atol=1e-9)  # nose points north
    assert np.allclose(r.apply([0.0, 0.0, 1.0]), [0.0, 0.0, 1.0], atol=1e-9)  # body down is down
    assert np.allclose(f["imu"]["gyro"], [0.0, -0.5, 0.0])
    assert np.allclose(f["esc"]["command"], 0.5)
    assert np.allclose(f["setpoint"]["residual_force"], [0.0, 0.0, -1.0])


def test_dido_conversion(tmp_path):
    for stamp in (True, False):
        f = read_flight(write_dido(tmp_path / f"data_{stamp}.hdf5", stamp_column=stamp))
        assert f.metadata["format"] == "dido-hdf5"
        assert np.allclose(f["imu"]["accel"], [0.0, 0.0, -9.81])
        assert np.allclose(f["imu"]["gyro"], [0.0, -0.1, 0.0])
        assert np.allclose(f["esc"]["rpm"], 14500.0) and f["esc"]["rpm"].shape[1] == 4
        assert np.allclose(f["mocap"]["position"], [2.0, 1.0, -3.0])
        r = rotation_from_wxyz(f["mocap"]["q"][0])  # identity in ENU/FLU: nose east, level
        assert np.allclose(r.apply([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]) and np.allclose(
            r.apply([0, 0, 1.0]), [0, 0, 1.0]
        )
        assert f["imu"].t[0] == 0.0 and f.metadata["time_origin_unix_s"] == 1.6e9
        assert f.metadata["dynamic_params"] == list(np.arange(9.0))


def test_dido_is_told_from_a_project_flight_file(tmp_path, make_flight):
    from flightlog.storage import save_flight

    h5 = save_flight(make_flight(0.5, ["imu"]), tmp_path / "flight.hdf5")
    assert detect_format(h5) == "hdf5"
    assert detect_format(write_dido(tmp_path / "data.h5")) == "dido"


def test_px4csv_reads_like_the_log_with_local_position_as_mocap(tmp_path):
    folder = write_px4csv(tmp_path / "export")
    for src in (folder, next(folder.glob("*_sensor_combined_0.csv"))):
        f = read_flight(src)
        assert f.metadata["format"] == "px4-ulog2csv"
        assert set(f.streams) == {"imu", "attitude", "mocap"}
        assert f["imu"].t[0] == 1.0  # us since boot -> s, not shifted
        assert np.allclose(f["imu"]["accel"], [0, 0, -9.81])  # PX4 is FRD already
        assert np.allclose(f["mocap"]["position"], [1.0, 2.0, -3.0])  # NED already
        assert "EKF" in f.metadata["mocap_provenance"]
    g = read_flight(folder, local_position="reference")
    assert "reference" in g and "mocap" not in g and "mocap_provenance" not in g.metadata


def test_a_dido_sequence_folder_reads_as_its_file(tmp_path):
    folder = tmp_path / "seq(1)"
    folder.mkdir()
    write_dido(folder / "data.hdf5")
    assert detect_format(folder) == "dido"
    assert read_flight(folder).equals(read_flight(folder / "data.hdf5"))


def test_px4csv_skips_a_non_numeric_column_it_does_not_use(tmp_path):
    folder = write_px4csv(tmp_path / "export")
    att = next(folder.glob("*_vehicle_attitude_0.csv"))
    lines = att.read_text().splitlines()
    lines = [lines[0] + ",label"] + [ln + ",abc" for ln in lines[1:]]
    att.write_text("\n".join(lines) + "\n")
    f = read_flight(folder)
    assert len(f["attitude"]) == 30
    assert any("'label' is not numeric" in s for s in f.metadata["skipped"])


def test_px4csv_cleans_like_the_ulog_reader(tmp_path):
    folder = write_px4csv(tmp_path / "export")
    sc = next(folder.glob("*_sensor_combined_0.csv"))
    lines = sc.read_text().splitlines()
    lines[3] = lines[3].replace("-9.81", "nan")
    sc.write_text("\n".join(lines) + "\n")
    f = read_flight(folder)
    assert len(f["imu"]) == 29
    assert f.metadata["dropped_samples"]["imu"]["non_finite"] == 1


# ------------------------------------------------------------------------------ bad input
def _cut(path: Path) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 7])
    return path


def _replace_line(path: Path, k: int, old: str, new: str) -> Path:
    lines = path.read_text().splitlines()
    assert old in lines[k]
    lines[k] = lines[k].replace(old, new, 1)
    path.write_text("\n".join(lines) + "\n")
    return path


def _drop_column(path: Path, name: str) -> Path:
    lines = [ln.split(",") for ln in path.read_text().splitlines()]
    j = lines[0].index(name)
    path.write_text("".join(",".join(c for i, c in enumerate(ln) if i != j) + "\n" for ln in lines))
    return path


def _bad_cf_truncated(d):
    return _cut(write_crazyflie(d / "cut.csv")), "truncated"


def _bad_cf_missing_column(d):
    return _drop_column(write_crazyflie(d / "noaccy.csv"), "acc.y"), "acc.y"


def _bad_cf_nan(d):
    return _replace_line(write_crazyflie(d / "nan.csv"), 5, ",1.0,", ",nan,"), "non-finite"


def _bad_cf_time(d):
    return _replace_line(write_crazyflie(d / "back.csv"), 9, "1008.0", "1002.0"), "not strictly increasing"


def _bad_cf_text_cell(d):
    return _replace_line(write_crazyflie(d / "word.csv"), 4, ",90.0,", ",ninety,"), "not a number"


def _bad_nf_truncated(d):
    return _cut(write_neuralfly(d / "nf_cut.csv")), "line"


def _bad_nf_missing_column(d):
    p = write_neuralfly(d / "nf_nopwm.csv")
    lines = p.read_text().splitlines()
    lines[0] = lines[0].replace(",pwm", ",motor")
    p.write_text("\n".join(lines) + "\n")
    return p, "pwm"


def _bad_nf_time(d):
    p = write_neuralfly(d / "nf_back.csv")
    return _replace_line(p, 5, ",0.08,", ",0.01,"), "not strictly increasing"


def _bad_dido_nan(d):
    p = write_dido(d / "nan.hdf5")
    with h5py.File(p, "r+") as h5:
        h5["acc"][17, 2] = np.nan
    return p, "non-finite"


def _bad_dido_time(d):
    p = write_dido(d / "back.hdf5")
    with h5py.File(p, "r+") as h5:
        h5["ts"][30] = h5["ts"][10]
    return p, "not strictly increasing"


def _bad_dido_missing(d):
    p = write_dido(d / "nogyr.hdf5")
    with h5py.File(p, "r+") as h5:
        del h5["gyr"]
    return p, "gyr"


def _bad_dido_shape(d):
    p = write_dido(d / "short.hdf5")
    with h5py.File(p, "r+") as h5:
        a = h5["acc"][()]
        del h5["acc"]
        h5["acc"] = a[:-5]
    return p, "rows"


def _bad_px4_truncated(d):
    folder = write_px4csv(d / "export_cut")
    _cut(next(folder.glob("*_vehicle_attitude_0.csv")))
    return folder, "truncated"


def _bad_px4_missing_column(d):
    folder = write_px4csv(d / "export_nogyro")
    _drop_column(next(folder.glob("*_sensor_combined_0.csv")), "gyro_rad[1]")
    return folder, "gyro_rad[1]"


def _bad_px4_empty_folder(d):
    folder = d / "empty_export"
    folder.mkdir()
    (folder / "readme.txt").write_text("nothing here\n")
    return folder, "ulog2csv"


def _bad_binary(d):
    p = d / "random.csv"
    p.write_bytes(np.random.default_rng(3).bytes(3000))
    return p, "not a flight file"


def _bad_binary_hdf5_name(d):
    p = d / "random_data.hdf5"
    p.write_bytes(np.random.default_rng(4).bytes(3000))
    return p, "not a flight file"


def _bad_foreign_csv(d):
    p = d / "weather.csv"
    p.write_text("date,temperature\n2024-01-01,3.5\n")
    return p, "not a flight file"


BAD = {
    "crazyflie_truncated": _bad_cf_truncated,
    "crazyflie_missing_column": _bad_cf_missing_column,
    "crazyflie_nan": _bad_cf_nan,
    "crazyflie_time_back": _bad_cf_time,
    "crazyflie_text_cell": _bad_cf_text_cell,
    "neuralfly_truncated": _bad_nf_truncated,
    "neuralfly_missing_column": _bad_nf_missing_column,
    "neuralfly_time_back": _bad_nf_time,
    "dido_nan": _bad_dido_nan,
    "dido_time_back": _bad_dido_time,
    "dido_missing_dataset": _bad_dido_missing,
    "dido_shape": _bad_dido_shape,
    "px4csv_truncated": _bad_px4_truncated,
    "px4csv_missing_column": _bad_px4_missing_column,
    "px4csv_empty_folder": _bad_px4_empty_folder,
    "random_binary": _bad_binary,
    "random_binary_hdf5_name": _bad_binary_hdf5_name,
    "foreign_csv": _bad_foreign_csv,
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_raises_one_line_naming_the_file(case, tmp_path):
    path, words = BAD[case](tmp_path)
    with pytest.raises(FlightLogError) as info:
        read_flight(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(path)), msg
    assert words in msg, msg
    assert isinstance(info.value, (FormatError, ValidationError))


@pytest.mark.parametrize(
    "case",
    ["crazyflie_nan", "neuralfly_truncated", "dido_time_back", "px4csv_missing_column", "random_binary"],
)
@pytest.mark.parametrize("command", ["info", "convert"])
def test_cli_bad_input_exit_2_one_line(case, command, tmp_path, capsys):
    path, _ = BAD[case](tmp_path)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    argv = ["info", str(path)] if command == "info" else ["convert", str(path), str(out_dir / "x.h5")]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert len(err.splitlines()) == 1 and err.startswith("aio: error: ") and str(path) in err
    assert list(out_dir.iterdir()) == []


def test_cli_converts_every_format(tmp_path, capsys):
    sources = [
        write_crazyflie(tmp_path / "cf.csv", with_state=True),
        write_neuralfly(tmp_path / "nf.csv"),
        write_dido(tmp_path / "data.hdf5"),
        write_px4csv(tmp_path / "export"),
    ]
    for k, src in enumerate(sources):
        out = tmp_path / f"out{k}.h5"
        assert main(["convert", str(src), str(out)]) == 0
        assert load_flight(out).equals(read_flight(src))
        assert main(["info", str(src)]) == 0
    capsys.readouterr()
