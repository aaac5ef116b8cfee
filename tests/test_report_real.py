"""``aio report`` on results of ``aio run`` on real logs (issue 16): the parts that ran with their
errors against the log's reference, one line per part skipped with its reason, the capability
map, and the figures of what ran. Real logs from the ``real_data`` fixture (skipped without them).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eval.cli import main
from eval.odometry import ATTITUDE_STREAM
from flightlog.storage import load_flight, save_flight

DIDO_STILL = "circle_a_1.5_v_2.5_r_1.5_2022-02-21-23-46-22"  # starts hovering: dead reckoning runs


@pytest.fixture(scope="module")
def real_results(real_data, tmp_path_factory):
    """``aio run`` on a DIDO sequence (mocap reference) and a Crazyflie log (no reference)."""
    out = tmp_path_factory.mktemp("run")
    dido = real_data / "dido" / DIDO_STILL / "data.hdf5"
    arpl = real_data / "crazyflie-arpl" / "log15.csv"
    assert main(["run", str(dido), str(arpl), "--out", str(out), "--no-progress"]) == 0
    return out / "data.h5", out / "log15.h5"


def _section(md: str, name: str) -> str:
    parts = re.split(r"^## ", md, flags=re.M)
    return next(p for p in parts if p.startswith(name + "\n"))


def test_report_of_real_results(real_results, tmp_path, capsys):
    dido, arpl = real_results
    out = tmp_path / "report"
    assert main(["report", str(dido), str(arpl), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out / 'index.html'}" in printed and (out / "data.rrd").exists()
    md = (out / "report.md").read_text()
    page = (out / "index.html").read_text()

    # DIDO: reference and its provenance, the two parts that ran with their errors
    sec = _section(md, "data")
    assert "reference: mocap.position, mocap.q (DIDO's ground truth" in sec
    res = load_flight(dido)
    est, ref = res[ATTITUDE_STREAM], res["mocap"]
    t = est.t[(est.t >= ref.t[0]) & (est.t <= ref.t[-1])]
    # the attitude error computed here from the result's streams, independently of the report's code
    rel = Rotation.from_quat(ref.resample(t)["q"], scalar_first=True).inv() * Rotation.from_quat(
        est.resample(t)["q"], scalar_first=True
    )
    rmse = np.sqrt(np.mean(rel.as_euler("ZYX", degrees=True)[:, ::-1] ** 2, axis=0))
    line = next(
        x
        for x in sec.splitlines()
        if x.startswith(f"- attitude filter alone (real log) (`{ATTITUDE_STREAM}`)")
    )
    printed_rmse = [
        float(v) for v in re.search(r"roll/pitch/yaw ([\d.]+)/([\d.]+)/([\d.]+) deg", line).groups()
    ]
    assert np.allclose(printed_rmse, rmse, atol=0.006), (printed_rmse, rmse)
    assert "against mocap.q" in line
    # a real filter on a real IMU: roll and pitch within a few degrees of motion capture
    assert rmse[0] < 4.0 and rmse[1] < 4.0
    dr = next(x for x in sec.splitlines() if x.startswith("- IMU-only dead reckoning (`estimate_imu`)"))
    assert "final drift" in dr and "ATE" in dr
    # one line per part skipped, each with its reason, as aio run recorded them
    skipped = res.metadata["odometry"]["skipped"]
    assert f"Parts skipped ({len(skipped)})" in sec
    for s in skipped:
        assert f"- skipped {s}" in sec
    assert "- skipped pressure altitude: no baro stream" in sec
    # the capability map of the input streams, the one aio info --capabilities prints
    cap = sec[sec.index("### Capability map") :]
    assert re.search(r"dead reckoning\s+yes", cap) and re.search(r"velocity network\s+no", cap)
    assert "estimate_attitude" not in cap  # outputs are not inputs
    # the figures of what ran
    for png in ("data_attitude.png", "data_dead_reckoning.png"):
        assert (out / png).stat().st_size > 10_000 and f"]({png})" in sec
    # Crazyflie: no reference, said so; the attitude filter ran and is drawn alone
    sec = _section(md, "log15")
    assert "no reference (no ground truth in this log)" in sec
    assert "(`estimate_imu`): no reference to compare with" in sec
    assert (out / "log15_attitude.png").exists() and not (out / "log15_dead_reckoning.png").exists()
    # the drift table covers the flight with a reference
    assert "attitude filter alone (real log)" in md.split("## ")[0]
    assert page.count("data:image/png;base64,") == 3 and "Capability map" in page


def test_report_refuses_a_flight_without_run_outputs(real_results, tmp_path, capsys):
    """A flight no ``aio run`` has touched: one error line naming the file, exit 2."""
    flight = load_flight(real_results[1])
    raw = save_flight(flight.without("estimate_imu", ATTITUDE_STREAM), tmp_path / "raw.h5")
    assert main(["report", str(raw), "--out", str(tmp_path / "r"), "--no-rerun"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"aio: error: {raw}: no stream 'estimate'") and "run 'aio run' first" in err
