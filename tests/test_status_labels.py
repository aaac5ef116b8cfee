"""Flight-status labels of real logs from motors and height (:mod:`flightlog.status_labels`): a
built flight whose contacts are known, and the shared logs (``real_data`` fixture)."""

from __future__ import annotations

import numpy as np
import pytest

from flightlog import FieldSpec, Flight, Stream
from flightlog.readers import read_flight
from flightlog.status_labels import HEIGHT_MARGIN_M, status_labels, transitions


def _built(with_motors: bool = True) -> tuple[Flight, dict[str, float]]:
    """100 Hz: on the floor (h = 0) with motors off to 2 s, spin-up on the floor 2-2.5 s, climb at
    0.5 m/s to 0.5 m, hover, motors cut at 0.2 m on the way down at 10 s, a fall onto a second
    floor at 0.1 m (rest from 10.3 s), motors on at 14 s and a climb from 14.5 s."""
    t = np.arange(0.0, 20.0, 0.01)
    h = np.zeros_like(t)
    climb = (t >= 2.5) & (t < 3.5)
    h[climb] = 0.5 * (t[climb] - 2.5)
    h[(t >= 3.5) & (t < 8.0)] = 0.5
    down = (t >= 8.0) & (t < 10.0)
    h[down] = 0.5 - 0.15 * (t[down] - 8.0)  # 0.2 m at 10 s
    fall = (t >= 10.0) & (t < 10.3)
    h[fall] = np.maximum(0.2 - 0.5 * 9.81 * (t[fall] - 10.0) ** 2 * 0.23, 0.1)
    h[(t >= 10.3) & (t < 14.5)] = 0.1
    up2 = t >= 14.5
    h[up2] = 0.1 + 0.5 * np.minimum(t[up2] - 14.5, 1.0)
    v = np.gradient(h, t)
    cmd = np.where(((t >= 2.0) & (t < 10.0)) | (t >= 14.0), 0.6, 0.0)
    streams = [
        Stream(
            "mocap",
            t,
            {"position": np.stack([0 * t, 0 * t, -h], 1), "velocity": np.stack([0 * t, 0 * t, -v], 1)},
            {"position": FieldSpec("m", "ned"), "velocity": FieldSpec("m/s", "ned")},
        )
    ]
    if with_motors:
        streams.append(
            Stream(
                "esc",
                t,
                {"command": np.tile(cmd[:, None], (1, 4))},
                {"command": FieldSpec("1", "rotor", "hold")},
            )
        )
    return Flight(streams, {"source": "built"}), {
        "takeoff": 2.5 + HEIGHT_MARGIN_M / 0.5,
        "second_takeoff": 14.5 + HEIGHT_MARGIN_M / 0.5,
    }


def test_built_flight_labels_follow_the_contacts():
    fl, when = _built()
    lab = status_labels(fl)
    assert lab.source == "motors and height"
    up, down = transitions(lab.t, lab.on_ground)
    # the spin-up on the floor is ground; lift-off when the height passes the margin
    assert len(up) == 2 and len(down) == 1
    assert up[0] == pytest.approx(when["takeoff"], abs=0.02)
    # the fall after the motors are cut is in the air; on the ground once at rest on the second
    # floor, from which the second take-off is measured (0.1 m + margin)
    assert 10.1 <= down[0] <= 10.45
    assert up[1] == pytest.approx(when["second_takeoff"], abs=0.02)
    assert [round(f[2], 3) for f in lab.floors] == [0.0, 0.1]
    # between 14 and 14.5 s the motors spin on the second floor: still on the ground
    sel = (lab.t > 14.05) & (lab.t < 14.5)
    assert lab.on_ground[sel].all()


def test_built_flight_without_motors_uses_the_height_alone():
    fl, when = _built(with_motors=False)
    lab = status_labels(fl)
    assert lab.source.startswith("height alone")
    up, _ = transitions(lab.t, lab.on_ground)
    assert up[0] == pytest.approx(when["takeoff"], abs=0.02)


def test_no_motors_and_no_position_is_an_error():
    t = np.arange(0.0, 1.0, 0.01)
    fl = Flight(
        [Stream("baro", t, {"pressure": 1e5 + 0 * t}, {"pressure": FieldSpec("Pa")})], {"source": "x"}
    )
    with pytest.raises(ValueError, match="neither mocap.position nor a motor stream"):
        status_labels(fl)


def test_real_logs(real_data):
    # CrazyPAD: spin-up from 2.95 s, the height passes 3 cm at ~3.53 s; motors cut at 0.19 m at
    # 11.55 s, at rest on a floor 0.099 m up from ~11.7 s, second take-off after 16.5 s
    lab = status_labels(read_flight(real_data / "crazypad" / "normal_flight" / "E8_log00.csv"))
    t0 = lab.t[0]
    up, down = (np.array(x) - t0 for x in lab.transitions())
    assert lab.source == "motors and height"
    assert 3.4 < up[0] < 3.7 and 11.55 < down[0] < 11.9 and 16.5 < up[1] < 17.5
    assert len(lab.floors) == 2 and abs(lab.floors[1][2] - lab.floors[0][2] - 0.099) < 0.01
    # NeuroMHE: no motors, on the floor at both ends
    lab = status_labels(read_flight(real_data / "neuromhe-px4" / "NeuroMHE"))
    assert lab.source.startswith("height alone")
    assert lab.on_ground[0] and lab.on_ground[-1] and len(lab.transitions()[0]) == 1
    # DIDO: recorded in flight (starts hovering still, motors running): never on the ground
    dido = sorted((real_data / "dido").glob("circle*/data.hdf5"))[0]
    assert not status_labels(read_flight(dido)).on_ground.any()
    # arpl: motors cut in the air at 18.75 s of log16, a free fall: in the air, not the ground
    fl = read_flight(real_data / "crazyflie-arpl" / "log16.csv")
    lab = status_labels(fl)
    assert lab.source == "motors and IMU rest (no position)"
    t_fall = lab.t[0] + 18.85
    i = np.searchsorted(lab.t, t_fall)
    assert lab.motor[i] < lab.motor_threshold and not lab.on_ground[i]
    assert lab.on_ground[0] and lab.on_ground[-1]


def _real_status_bench():
    """``bench/real_status.py`` as a module (the bench is a script, not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "real_status.py"
    spec = importlib.util.spec_from_file_location("real_status_bench", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_observer_status_has_the_observers_hysteresis_and_dwell():
    """Starting on the ground: a probability falling to 0.2 at 1 s (below p_air 0.3) turns the
    status "in the air" 0.05 s later (the dwell); a 0.02 s spike to 0.9 does not switch it back;
    0.5 (between the thresholds) keeps it; 0.8 held from 3 s turns it "on the ground" at 3.05 s."""
    bench = _real_status_bench()
    t = np.arange(0, 4.0, 0.01)
    p = np.where(t < 1.0, 1.0, 0.2)
    p[(t >= 1.5) & (t < 1.52)] = 0.9
    p[(t >= 2.0) & (t < 3.0)] = 0.5
    p[t >= 3.0] = 0.8
    on = bench.observer_status(t, p)
    up, down = transitions(t, on)
    assert up == pytest.approx([1.05]) and down == pytest.approx([3.05])


def test_status_network_inputs_follow_the_sets_and_the_labels_overlap_is_named(real_data):
    """NeuroMHE (no motors): the network reads the IMU alone, its labels the height alone, no
    overlap; CrazyPAD (no IMU): the network reads the mean motor command, which its labels use
    too (to find the floor levels), and the bench says so."""
    bench = _real_status_bench()
    from estimators.features import apply_substitutes, get_definition

    for name, subs, inputs, shared in (
        ("neuromhe-px4", "motors=none", ["imu.accel_norm", "imu.gyro_norm"], []),
        ("crazypad", "imu=none", ["esc.command_mean"], ["esc.command"]),
    ):
        if not (real_data / name).is_dir():
            continue
        flights = [
            (rel, fl, status_labels(fl, bench.clock(fl))) for rel, fl in bench.read_set(real_data, name)
        ]
        choice = bench.set_substitutes(flights)
        assert subs in choice and "anemometer=none" in choice
        defn = apply_substitutes(get_definition("status"), choice)
        assert [c["name"] for c in defn["inputs"]] == inputs
        ok = [f for f in flights if all(c["stream"] in f[1] for c in defn["inputs"])]
        assert bench.shared_inputs(defn, ok) == shared
