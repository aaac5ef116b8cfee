"""``aio run`` / ``aio eval`` on real logs (issue 16, item 4): the parts a log supports run, one line
per part skipped, and the results are evaluated against the log's ``mocap`` reference.

Real logs come from the ``real_data`` fixture (skipped with its message when absent); the pressure
altitude, which no shared set with a reference carries, is checked on a small built flight.
"""

from __future__ import annotations

import numpy as np
import pytest

from eval.cli import main
from eval.odometry import ATTITUDE_STREAM, PRESSURE_ALTITUDE_STREAM, evaluate, run_supported
from flightlog import FieldSpec, Flight, Stream
from flightlog.pressure_altitude import P_SEA_LEVEL
from flightlog.readers import read_flight
from flightlog.storage import load_flight, save_flight

DIDO_STILL = "circle_a_1.5_v_2.5_r_1.5_2022-02-21-23-46-22"  # starts hovering at < 0.04 m/s
DIDO_MOVING = "v_1.7_a_3.0_s_1_yaw_0.05_n_5_short_2021-12-30-13-16-26(4)"  # starts at 0.34 m/s


def _run(capsys, args):
    code = main(["run", *args, "--no-progress"])
    out = capsys.readouterr()
    return code, out.out + out.err


def test_crazyflie_arpl_runs_the_imu_parts_and_says_what_it_skipped(real_data, tmp_path, capsys):
    log = real_data / "crazyflie-arpl" / "log15.csv"
    code, text = _run(capsys, [str(log), "--out", str(tmp_path)])
    assert code == 0
    # the shipped networks all read the anemometers: each is skipped, naming it
    for net in ("velocity", "acceleration", "status"):
        assert f"aio run: skipped {net} network on log15: no anemometer stream" in text
    assert "skipped AIO observer (estimate) on log15" in text and "no mag stream" in text
    assert "skipped pressure altitude on log15: no baro stream" in text
    res = load_flight(tmp_path / "log15.h5")
    assert "estimate" not in res and "estimate_imu" in res and ATTITUDE_STREAM in res
    assert res.metadata["odometry"]["skipped"]
    # how the dead reckoning started, said once: no magnetometer, no reference heading
    assert "aio run: log15: estimate_imu and estimate_attitude: roll, pitch and biases" in text
    assert "the heading follows the gyro alone" in res.metadata["odometry"]["notes"][0]
    # on the floor before takeoff (motors off for the first second) the attitude filter holds the
    # accelerometer's gravity direction: the estimated down axis in the body is -f/|f|
    imu, att = res["imu"], res[ATTITUDE_STREAM]
    sel = imu.t < imu.t[0] + 1.0
    f = np.asarray(imu["accel"], float)[sel].mean(axis=0)
    from flightlog.frames import rotate_to_body

    down = rotate_to_body(att["q"][sel], np.tile([0.0, 0.0, 1.0], (int(sel.sum()), 1))).mean(axis=0)
    assert np.degrees(np.arccos(np.dot(down, -f / np.linalg.norm(f)))) < 1.0
    assert np.allclose(np.linalg.norm(att["q"], axis=1), 1.0, atol=1e-6)
    # no reference trajectory: aio eval says so (one error line, exit 2)
    assert main(["eval", str(tmp_path / "log15.h5")]) == 2
    assert "no reference trajectory" in capsys.readouterr().err


def test_neuromhe_and_dido_results_are_evaluated_against_the_reference(real_data, tmp_path, capsys):
    neuro = real_data / "neuromhe-px4" / "NeuroMHE"
    still = real_data / "dido" / DIDO_STILL / "data.hdf5"
    moving = real_data / "dido" / DIDO_MOVING / "data.hdf5"
    code, text = _run(capsys, [str(neuro), str(still), str(moving), "--out", str(tmp_path)])
    assert code == 0
    # DIDO's sequences are all data.hdf5: the results take the sequence folder's name
    assert (tmp_path / f"{DIDO_STILL}.h5").exists() and (tmp_path / f"{DIDO_MOVING}.h5").exists()
    assert f"skipped baseline estimate_imu (IMU-only dead reckoning) on {DIDO_MOVING}: the log starts" in text
    moving_res = load_flight(tmp_path / f"{DIDO_MOVING}.h5")
    assert "estimate_imu" not in moving_res and ATTITUDE_STREAM in moving_res

    m_neuro = evaluate(load_flight(tmp_path / "NeuroMHE.h5"))
    m_still = evaluate(load_flight(tmp_path / f"{DIDO_STILL}.h5"))
    m_moving = evaluate(moving_res)
    # NeuroMHE's mocap stream has no attitude: the filter is compared with PX4's vehicle_attitude
    assert m_neuro[ATTITUDE_STREAM]["attitude_reference"] == "attitude.q"
    assert "attitude_reference" not in m_still[ATTITUDE_STREAM]  # DIDO: mocap.q itself
    for m in (m_neuro, m_still, m_moving):
        roll, pitch, _ = m[ATTITUDE_STREAM]["attitude_rmse_deg"]
        assert roll < 4.0 and pitch < 4.0
        assert "final_drift_m" not in m[ATTITUDE_STREAM]  # the filter alone has no position
    # IMU-only dead reckoning on a real IMU: the drift is what the position error integrates to,
    # starting at the reference's first position (final drift = |p - p_ref| at the end)
    for m in (m_neuro, m_still):
        d = m["estimate_imu"]
        assert d["final_drift_m"] == pytest.approx(np.linalg.norm(d["final_drift_ned_m"]))
        assert d["final_drift_m"] > 1.0 and d["max_drift_m"] >= d["final_drift_m"]
        assert d["distance_flown_m"] > 5.0
    # aio eval reads them all: one table, rows for the dead reckoning and the attitude filter
    assert main(["eval", *(str(p) for p in sorted(tmp_path.glob("*.h5")))]) == 0
    table = capsys.readouterr().out
    assert "IMU-only dead reckoning" in table and "attitude filter alone (real log)" in table
    assert "Attitude against attitude.q" in table


def test_a_log_nothing_runs_on_is_refused(real_data, tmp_path, capsys):
    """CrazyPAD logs carry motors, battery and the onboard state estimate, no IMU: no part of
    ``aio run`` runs there (the status network would, with a model trained on those inputs)."""
    log = real_data / "crazypad" / "normal_flight" / "E8_log00.csv"
    code, text = _run(capsys, [str(log), "--out", str(tmp_path / "o")])
    assert code == 2
    assert "skipped attitude filter on E8_log00: no imu stream" in text
    assert "no part of the pipeline runs" in text.splitlines()[-1]
    assert not (tmp_path / "o" / "E8_log00.h5").exists()


def test_pressure_altitude_on_a_log_with_a_barometer(make_flight):
    """A log with IMU, barometer and mocap (no truth): the pressure altitude follows the mocap
    height when the pressure is the standard atmosphere's at that height."""
    fl = make_flight(duration_s=20.0, streams=["imu", "mocap"])
    m = fl["mocap"]
    t = np.arange(m.t[0], m.t[-1], 1 / 50.0)
    h = 1.5 - 0.5 * np.cos(0.3 * (t - t[0]))  # m up, still at the start; mocap says the same
    mocap = Stream(
        "mocap",
        t,
        {"position": np.stack([0 * t, 0 * t, -h], axis=1)},
        {"position": FieldSpec("m", "ned")},
    )
    # standard atmosphere at sea level: p = p0 (1 - L h / T0)^(g M / (R L))
    p = P_SEA_LEVEL * (1 - 0.0065 * h / 288.15) ** 5.25588
    baro = Stream("baro", t, {"pressure": p}, {"pressure": FieldSpec("Pa")})
    fl = Flight([fl["imu"], mocap, baro], {"source": "built"})
    res, skipped = run_supported(fl)
    assert ("pressure altitude", "no baro stream") not in skipped
    alt = res[PRESSURE_ALTITUDE_STREAM]
    # the altitude above the first 0.5 s (the observer's reference), placed at the reference's
    # first down-position
    assert np.allclose(alt["height"], h - h[t < t[0] + 0.5].mean(), atol=2e-3)
    m = evaluate(res)[PRESSURE_ALTITUDE_STREAM]
    assert m["height_rmse_m"] < 2e-3 and m["height_final_error_m"] < 2e-3


def test_simulated_flights_keep_the_strict_path(make_flight, tmp_path, capsys):
    """A flight with simulator truth that lacks a stream is a broken flight: one error, nothing
    written (the real-log path is for logs without truth)."""
    fl = make_flight(duration_s=2.0, streams=["imu", "truth"])
    path = tmp_path / "sim.h5"
    save_flight(fl, path)
    code, text = _run(capsys, [str(path), "--truth-network", "--out", str(tmp_path / "o")])
    assert code == 2 and "aio: error" in text
    assert not (tmp_path / "o" / "sim.h5").exists()
    assert read_flight(path).streams.keys() == fl.streams.keys()
