"""A real log and a simulated flight side by side in one rerun recording (issue 16, "must show"):
the real log's ``mocap`` reference in place of the truth, missing streams tolerated, the same
quantities in the same views, and the two flights aligned at their take-off.

The simulated flight is the synthetic circle of ``tests/test_view.py`` (truth, every sensor,
take-off at 1 s); the real one a CrazyPAD log and a DIDO sequence (``real_data`` fixture)."""

from __future__ import annotations

import numpy as np
import pytest
from test_view import T_TAKEOFF, Rrd, circle_flight

from eval.cli import main
from eval.view import ViewOptions, status_track, write_recording
from flightlog import ValidationError
from flightlog.readers import read_flight
from flightlog.status_labels import status_labels


def _views(rrd: Rrd) -> dict[str, str]:
    return {v.get("display_name"): " ".join(v.get("query", [])) for v in rrd.views}


def test_crazypad_beside_a_simulated_flight_aligned_at_takeoff(real_data, tmp_path):
    real = read_flight(real_data / "crazypad" / "normal_flight" / "E8_log00.csv")
    sim = circle_flight("sim")
    out = write_recording(
        [real, sim], tmp_path / "cf.rrd", names=["real", "sim"], options=ViewOptions(align="takeoff")
    )
    rrd = Rrd(out)
    # the real log: its mocap draws the trajectory and the pose; it has no IMU and no truth
    assert "/flights/real/world/trajectory/mocap" in rrd.entities
    assert "/flights/real/world/body" in rrd.entities
    assert not any(
        e.startswith("/flights/real/truth") or "/sensors/imu" in e for e in rrd.entities if "/real/" in e
    )
    # the same quantity of both flights in one view: the mocap position with the truth position,
    # the motors of both in the esc views
    views = _views(rrd)
    q = views["position [m, ned]"]
    assert "/flights/sim/truth/position" in q and "/flights/real/sensors/mocap/position" in q
    q = views["esc.command [1, rotor]"]
    assert "/flights/sim/sensors/esc/command" in q and "/flights/real/sensors/esc/command" in q
    # aligned at take-off: each flight's first take-off is at time 0 of the recording
    lab = status_labels(real)
    t_up = lab.transitions()[0][0]
    for name, t0 in (("real", t_up), ("sim", T_TAKEOFF)):
        ent = f"/flights/{name}/status/on_ground"
        times = np.sort(rrd.times(ent))
        vals = rrd.values(ent, "Scalars:scalars")[np.argsort(rrd.times(ent)), 0]
        first_air = times[np.flatnonzero(vals == 0)[0]]
        assert first_air == pytest.approx(0.0, abs=0.02), name
        assert times[0] == pytest.approx(real.t_start - t_up if name == "real" else -t0, abs=0.02)
    # the real log's status comes from its labels (motors and height), and says so
    assert "labels from motors and height" in status_track(real)[2]
    texts = rrd.texts("/flights/real/events", "TextLog:text")
    assert any("take-off" in x and "labels from motors and height" in x for x in texts)
    # the 3D world of each flight is shifted so that its position at take-off is at the origin
    # horizontally (Transform3D translations in ENU)
    tr = rrd.values("/flights/real/world/body", "Transform3D:translation", 3)
    tt = rrd.times("/flights/real/world/body")
    i = int(np.argmin(np.abs(tt)))
    assert np.linalg.norm(tr[i, :2]) < 0.02


def test_dido_beside_a_simulated_flight_from_the_cli(real_data, tmp_path, capsys):
    """``aio view REAL SIM --align takeoff`` on a DIDO sequence (in flight throughout: no take-off,
    aligned at its start) and a simulated flight file."""
    from flightlog import save_flight

    seq = sorted((real_data / "dido").glob("circle*/data.hdf5"))[0]
    sim_path = tmp_path / "sim.h5"
    save_flight(circle_flight("sim"), sim_path)
    out = tmp_path / "dido.rrd"
    assert main(["view", str(seq), str(sim_path), "--align", "takeoff", "--out", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    rrd = Rrd(out)
    names = sorted({e.split("/")[2] for e in rrd.entities if e.startswith("/flights/")})
    assert len(names) == 2
    real = next(n for n in names if n != "sim")
    # DIDO's mocap carries attitude and position: pose from it; its IMU shares the sim's IMU views
    assert f"/flights/{real}/world/trajectory/mocap" in rrd.entities
    q = _views(rrd)["imu.accel [m/s^2, frd]"]
    assert f"/flights/{real}/sensors/imu/accel" in q and "/flights/sim/sensors/imu/accel" in q
    q = _views(rrd)["q [1, body->ned]"]
    assert "/flights/sim/truth/q" in q and f"/flights/{real}/sensors/mocap/q" in q
    # no take-off in the log (never on the ground): its clock starts at 0
    t = rrd.times(f"/flights/{real}/sensors/imu/accel/x")
    assert t.min() == pytest.approx(0.0, abs=1e-6)


def test_bad_alignment_is_refused():
    with pytest.raises(ValidationError, match="align"):
        ViewOptions(align="landing")
