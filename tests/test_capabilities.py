"""The capability map (flightlog.capabilities) and ``aio info --capabilities``."""

from __future__ import annotations

import json

import numpy as np

from eval.cli import main
from flightlog import FieldSpec, Stream
from flightlog.capabilities import capabilities, format_capabilities
from flightlog.storage import save_flight


def _rows(flight) -> dict[str, dict]:
    return {r["part"]: r for r in capabilities(flight)}


def _with_gyro(flight, gyro: np.ndarray):
    """``flight`` with its IMU's gyro replaced by ``gyro`` (rad/s, FRD)."""
    imu = flight["imu"]
    fields = {k: imu[k] for k in imu.fields}
    fields["gyro"] = gyro
    return flight.with_stream(Stream("imu", imu.t, fields, dict(imu.specs)))


def test_a_full_simulated_flight_supports_every_part(make_flight):
    f = make_flight(0.5)
    tr = f["truth"]  # the simulator's truth also has the acceleration the fixture leaves out
    f = f.with_stream(tr.with_fields({"acceleration": np.zeros((len(tr), 3))}, {"acceleration": "m/s^2"}))
    rows = _rows(f)
    assert all(r["supported"] for r in rows.values()), [p for p, r in rows.items() if not r["supported"]]
    assert not any(r["substitutes"] for r in rows.values())
    assert rows["observer"]["uses"]["velocity network"] == "velocity network"
    assert rows["attitude filter"]["reference"] == {"ground-truth attitude": "truth.q"}


def test_missing_inputs_are_named_and_propagate_to_the_observer(make_flight):
    rows = _rows(make_flight(0.5, ["imu", "baro", "esc", "battery", "attitude", "mocap"]))
    assert rows["attitude filter"]["supported"]
    assert any("mag.field" in s for s in rows["attitude filter"]["lacks_optional"])
    assert not rows["velocity network"]["supported"]
    assert rows["velocity network"]["lacks"] == ["anemometers (anemometer.flow)"]
    assert rows["acceleration network"]["supported"]
    obs = rows["observer"]
    assert not obs["supported"]
    assert "the velocity network" in obs["lacks"] and "magnetometer (mag.field)" in obs["lacks"]
    # the dead reckoning does not need the magnetometer (aio run lets the heading follow the gyro)
    # but a still start, and this log starts yawing at 0.5 rad/s and flying at 1.1 m/s
    dr = rows["dead reckoning"]
    assert not dr["supported"] and dr["lacks"] == [
        "starts still (on the floor or hovering in place): the log starts moving; "
        "the observer starts at zero velocity"
    ]
    assert any("heading follows the gyro" in s for s in dr["lacks_optional"])
    assert not rows["observer, truth-derived network"]["supported"]


def test_substitutes_are_reported(make_flight):
    f = make_flight(0.5, ["imu", "mocap"])
    t = f["imu"].t
    f = f.with_stream(
        Stream("esc", t, {"rpm": np.full((len(t), 4), 14500.0)}, {"rpm": FieldSpec("rpm", "rotor")})
    )
    acc = _rows(f)["acceleration network"]
    assert acc["supported"]
    assert acc["uses"]["motors"] == "esc.rpm" and acc["uses"]["attitude"] == "mocap.q"
    assert set(acc["substitutes"]) == {"motors", "attitude"}
    text = format_capabilities(capabilities(f), "x")
    assert "yes*" in text and "esc.rpm instead of esc.command" in text


def test_status_network_needs_motors_or_an_accelerometer(make_flight):
    rows = _rows(make_flight(0.5, ["battery", "mocap"]))
    assert not rows["status network"]["supported"]
    assert rows["status network"]["lacks"] == ["one of motors or accelerometer"]
    assert _rows(make_flight(0.5, ["imu"]))["status network"]["supported"]


def test_cli_info_capabilities(make_flight, tmp_path, capsys):
    f = make_flight(0.5, ["imu", "mag", "baro"])
    imu = f["imu"]  # the fixture's IMU yaws at 0.5 rad/s: held still, so that it starts still
    still = 0.01 * np.random.default_rng(2).normal(size=(len(imu), 3))
    f = _with_gyro(f, still)
    path = save_flight(f, tmp_path / "f.h5")
    assert main(["info", "--capabilities", str(path)]) == 0
    out = capsys.readouterr().out
    assert str(path) in out.splitlines()[0]
    assert "attitude filter" in out and "lacks anemometers (anemometer.flow)" in out
    assert main(["info", "--capabilities", "--json", str(path)]) == 0
    rows = json.loads(capsys.readouterr().out)
    by = {r["part"]: r for r in rows}
    assert by["attitude filter"]["supported"] and by["dead reckoning"]["supported"]
    assert not by["velocity network"]["supported"]


def test_dead_reckoning_needs_a_still_start(make_flight):
    """A real log (no ``truth``) that starts still supports the dead reckoning; one that starts
    with the IMU turning (0.5 rad/s about x, five times the 0.1 rad/s of a still start) supports
    the attitude filter (it has a reference attitude to start from) but not the dead reckoning,
    which starts at zero velocity, with the reason aio run prints; without any reference attitude
    the attitude filter has nothing to start from either."""
    from flightlog.capabilities import STILL_GYRO_TOL, starts_still

    f = make_flight(0.5, ["imu", "attitude"])
    imu = f["imu"]
    still = 0.01 * np.random.default_rng(1).normal(size=(len(imu), 3))
    f = _with_gyro(f, still)
    assert starts_still(f)
    assert _rows(f)["dead reckoning"]["supported"]
    turning = still + np.array([5 * STILL_GYRO_TOL, 0.0, 0.0])
    f = _with_gyro(f, turning)
    assert not starts_still(f)
    rows = _rows(f)
    assert rows["attitude filter"]["supported"]
    assert not rows["dead reckoning"]["supported"]
    assert rows["dead reckoning"]["lacks"] == [
        "starts still (on the floor or hovering in place): the log starts moving; "
        "the observer starts at zero velocity"
    ]
    assert not _rows(f.without("attitude"))["attitude filter"]["supported"]


def test_the_map_agrees_with_aio_run_on_every_shared_real_set(real_data):
    """Every file of every shared set: each part the map and ``aio run`` share (attitude filter,
    IMU-only dead reckoning, pressure altitude, the full observer) is supported by the map exactly
    when ``eval.odometry.run_supported`` runs it (with the shipped models), and a dead reckoning
    skipped for the log's start gives the map's reason. Also: the map's still-start rule is the one
    aio run applies (``eval.odometry.starts_at_rest``)."""
    from estimators import Estimator
    from eval.odometry import ATTITUDE_STREAM, PRESSURE_ALTITUDE_STREAM, run_supported, starts_at_rest
    from eval.validate import SETS, set_files
    from flightlog.capabilities import starts_still
    from flightlog.errors import FlightLogError
    from flightlog.readers import read_flight

    estimator = Estimator(None)
    checked: dict[str, int] = {}
    kinds = {"dead reckoning": set()}
    for name in SETS:
        for path in set_files(real_data, name) if (real_data / name).is_dir() else []:
            try:
                flight = read_flight(path)
            except FlightLogError:
                continue  # unreadable files are test_real_readers' business
            rows = _rows(flight)
            result, skipped = run_supported(flight, estimator)
            ran = {
                "attitude filter": ATTITUDE_STREAM in result or "estimate" in result,
                "dead reckoning": "estimate_imu" in result,
                "pressure altitude": PRESSURE_ALTITUDE_STREAM in result,
                "observer": "estimate" in result,
            }
            for part, did in ran.items():
                assert rows[part]["supported"] == did, (path, part, rows[part], skipped)
            if "imu" in flight and "accel" in flight["imu"]:
                assert starts_still(flight) == starts_at_rest(flight), path
            why = dict(skipped).get("baseline estimate_imu (IMU-only dead reckoning)")
            start = [x for x in rows["dead reckoning"]["lacks"] if x.startswith("starts still")]
            if start:  # skipped for how the log starts: the same reason in both
                assert why and why in start[0], (path, why, start)
            kinds["dead reckoning"].add(ran["dead reckoning"])
            checked[name] = checked.get(name, 0) + 1
    assert checked, "no real set read"
    # the shared sets have both outcomes: DIDO sequences starting still and moving
    assert kinds["dead reckoning"] == {True, False} or "dido" not in checked
