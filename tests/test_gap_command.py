"""``aio gap --real PATH... [--reference PATH...] --vehicle NAME --out DIR`` (issue 17 item 8).

Simulated flights (the paper's vehicle, 20 s manual plan): two nominal reference flights and two
flights with rotor 2 (PX4 quad-x front-left, PX4's motor ``M3``) losing 15 % of its thrust through
the simulator's ``rotor_thrust_loss`` effect (``--config`` path: ``sim.dataset.GenerateConfig``),
saved without their truth stream as a real log would come. The command must write the contract's
files and keys; the localisation must find the damaged rotor's motor share (the controller raises
that rotor's command to hold the attitude: a physical consequence, independent of any candidate);
with the ``rotor_thrust_loss`` candidate in the library, the attribution must name it on ``M3``
with the loss within 20 % of the flown value and shrink the held-out residual. Bad input: one
``aio: error:`` line, exit status 2, no output folder. Real data: CrazyPAD's 2 mm cut against its
normal flights (skipped without the logs).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from eval.cli import main
from eval.gap.diagnose import SUMMARY_KEYS, LoadedFlight, split_flights
from eval.gap.rotors import rotor_map
from flightlog import Flight, Stream
from flightlog.storage import save_flight

LOSS = 0.15
ROTOR = 2  # simulator index: front-left, PX4 motor 3
CANDIDATES = "rotor_thrust_loss,com_offset,added_mass"


def _fly(folder: Path, n: int, seed: int, effects: str, vehicle: dict) -> None:
    from sim.dataset import GenerateConfig, fly_one

    folder.mkdir(parents=True, exist_ok=True)
    cfg = GenerateConfig(
        flights=n,
        duration=20.0,
        seed=seed,
        plan="manual",
        effects=effects,
        vehicle=vehicle,
        vehicle_preset="paper",
    )
    for i in range(n):
        f = fly_one(cfg, i, overlap_sensors=False)
        save_flight(
            Flight(f.without("truth").streams, {"source": f"simulated {folder.name} {i}"}),
            folder / f"f{i}.h5",
        )


@pytest.fixture(scope="module")
def sim_logs(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("gap_command")
    _fly(root / "reference", 2, 11, "", {})
    loss = [0.0] * 4
    loss[ROTOR] = LOSS
    _fly(root / "damaged", 2, 12, "+rotor_thrust_loss", {"rotor_thrust_loss": {"thrust_loss": loss}})
    (root / "damaged" / "README.txt").write_text("not a flight log: skipped and listed\n")
    return root / "damaged", root / "reference"


@pytest.fixture(scope="module")
def gap_run(sim_logs, tmp_path_factory):
    damaged, reference = sim_logs
    out = tmp_path_factory.mktemp("gap_out") / "report"
    argv = ["gap", "--real", str(damaged), "--reference", str(reference), "--vehicle", "paper"]
    argv += ["--out", str(out), "--boot", "10", "--no-progress", "--candidates", CANDIDATES]
    argv += ["--sim-config", "manual"]
    rc = main(argv)
    return rc, out


def test_command_writes_the_contract(gap_run):
    rc, out = gap_run
    assert rc == 0
    for name in ("report.html", "report.md", "summary.json", "heatmap.png"):
        assert (out / name).is_file(), name
    s = json.loads((out / "summary.json").read_text())
    assert tuple(s) == SUMMARY_KEYS
    assert s["localisation"] and all(
        set(c) == {"channel", "phase", "regime", "band", "score"} for c in s["localisation"]
    )
    for c in s["attribution"]:
        assert set(c) == {"effect", "params", "rotor", "heldout_explained", "confidence"}
    assert set(s["shrink"]) == {"metric", "before", "after", "ratio"}
    assert isinstance(s["unexplained"], bool)
    cal = s["calibration"]
    k = cal["params"]["thrust_coefficient"]
    # the bootstrap interval holds the pooled fit, and the per-flight fits agree to a few per cent
    assert k["ci"][0] <= k["value"] <= k["ci"][1]
    assert np.std(k["per_flight"]) < 0.05 * k["value"]
    assert "mass" in cal["not_fitted"]
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html  # self-contained
    md = (out / "report.md").read_text()
    assert "README.txt" in md  # the skipped non-log file is listed
    assert "| thrust_coefficient |" in md


def test_localisation_finds_the_damaged_rotor(gap_run):
    _, out = gap_run
    s = json.loads((out / "summary.json").read_text())
    shares = [c for c in s["localisation"] if c["channel"].startswith("motor_share_")]
    # the sim's esc columns are in simulator order: rotor 2 is column 3, motor_share_m3; its
    # command is raised above its nominal share to hold the attitude
    assert shares and shares[0]["channel"] == "motor_share_m3"
    assert shares[0]["score"] > 5.0
    assert max(abs(c["score"]) for c in s["localisation"]) == pytest.approx(
        abs(s["localisation"][0]["score"])
    )


def test_attribution_names_the_loss_on_its_rotor(gap_run):
    from eval.gap.candidates import CANDIDATES as LIB

    if "rotor_thrust_loss" not in LIB:
        pytest.skip("no rotor_thrust_loss candidate in eval.gap.candidates")
    _, out = gap_run
    s = json.loads((out / "summary.json").read_text())
    assert s["attribution"], "nothing claimed for a 15 % thrust loss"
    c = s["attribution"][0]
    assert c["effect"] == "rotor_thrust_loss"
    assert c["rotor"] == "M3"
    assert c["params"]["thrust_loss"] == pytest.approx(LOSS, rel=0.2)
    assert s["shrink"]["ratio"] < 0.6
    assert s["unexplained"] is False
    # the report's per-channel breakdown: the claim acts on the moments, which shrink; the motor
    # shares are the replay's inputs, which no replayed effect changes
    md = (out / "report.md").read_text()
    section = md[md.index("Per channel (the same metric") :].splitlines()
    rows = {
        line.split("|")[1].strip(): line.strip("|").split("|") for line in section if line.startswith("| ")
    }
    acts, before, after = rows["moment_y"][1].strip(), float(rows["moment_y"][2]), float(rows["moment_y"][3])
    assert acts == "yes" and before > 2.0 and after < 0.5 * before
    share = rows["motor_share_m3"]
    assert share[1].strip() == "no" and float(share[2]) == float(share[3]) > 2.0


def test_sim_config_flies_the_claim(gap_run, tmp_path):
    """``--sim-config``: the preset matched to the calibration (the reference flights are the
    preset's own, so the match stays where it starts) with the claimed loss switched on, on the
    damaged rotor; ``aio generate --config`` takes the file as it is."""
    from flightlog import Dataset
    from sim.vehicle import load_vehicle

    _, out = gap_run
    cfg = json.loads((out / "sim_config.json").read_text())
    info = json.loads((out / "sim_config_match.json").read_text())
    assert cfg["effects"] == "+rotor_thrust_loss"
    loss = cfg["vehicle"]["rotor_thrust_loss"]["thrust_loss"]
    assert loss[ROTOR] == pytest.approx(LOSS, rel=0.2) and sum(loss) == pytest.approx(loss[ROTOR])
    kv0 = load_vehicle("paper").motor.kv_rpm_per_volt
    assert cfg["vehicle"]["motor"]["kv_rpm_per_volt"] == pytest.approx(kv0, rel=0.03)
    r, t = info["reached"], info["target"]
    assert r["thrust_coefficient"] == pytest.approx(t["thrust_coefficient"], rel=0.02)
    assert [c["effect"] for c in info["claims"]] == ["rotor_thrust_loss"]
    ds = tmp_path / "generated"
    argv = ["generate", "--config", str(out / "sim_config.json"), "--vehicle", "paper", "--plan", "hover"]
    assert main([*argv, "--out", str(ds), "--flights", "1", "--duration", "5", "--no-progress"]) == 0
    meta = Dataset.open(ds).load("flight_0000").metadata
    flown = meta["effects"]["rotor_thrust_loss"]
    assert flown["on"] is True and flown["params"]["thrust_loss"] == loss


def test_sim_config_without_motors_is_one_error_line():
    from types import SimpleNamespace

    from eval.gap.transfer import simulator_config

    diag = SimpleNamespace(calibration=SimpleNamespace(model=None, params={}), vehicle="neuromhe")
    with pytest.raises(ValueError, match="no motor stream"):
        simulator_config(diag, "hover")


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("aio: error: ")
    return err[0]


def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, sim_logs):
    damaged, reference = sim_logs
    out = tmp_path / "out"
    foreign = tmp_path / "notes.txt"
    foreign.write_text("hello\n")
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "a.txt").write_text("x\n")
    cases = [
        (["--real", str(tmp_path / "missing.h5"), "--vehicle", "paper"], "missing.h5"),
        (["--real", str(foreign), "--vehicle", "paper"], "notes.txt"),
        (["--real", str(empty), "--vehicle", "paper"], "no flight log"),
        (["--real", str(damaged), "--vehicle", "no_such_vehicle"], "no_such_vehicle"),
        (["--real", str(damaged), "--reference", str(foreign), "--vehicle", "paper"], "notes.txt"),
        (["--real", str(damaged), "--vehicle", "paper", "--candidates", "nonsense"], "nonsense"),
    ]
    for args, word in cases:
        assert main(["gap", *args, "--out", str(out), "--no-progress"]) == 2, args
        assert word in _one_line_error(capsys)
        assert not out.exists()
    assert main(["gap", "--real", str(damaged), "--out", str(out), "--no-progress"]) == 2  # no --vehicle
    _one_line_error(capsys)
    assert not out.exists()
    assert main(["gap", "--real", str(damaged), "--vehicle", "paper", "--out", str(foreign)]) == 2
    _one_line_error(capsys)


def _flight(name: str, seconds: float = 20.0) -> LoadedFlight:
    t = np.arange(0.0, seconds, 0.01)
    on = (t > 2.0) & (t < seconds - 2.0)
    cmd = np.where(on[:, None], 0.5, 0.0) * np.ones((len(t), 4))
    pos = np.zeros((len(t), 3))
    pos[:, 2] = -np.interp(t, [0, 2, 4, seconds - 4, seconds - 2, seconds], [0, 0, 1, 1, 0, 0])
    f = Flight(
        [
            Stream("esc", t, {"command": cmd}, {"command": "1"}),
            Stream("mocap", t, {"position": pos}, {"position": "m"}),
        ],
        {"source": name},
    )
    return LoadedFlight(name, f)


def test_split_is_by_flight_and_deterministic():
    fl = [_flight(n) for n in ("c.h5", "a.h5", "d.h5", "b.h5", "e.h5")]
    sp = split_flights(fl)
    assert [x.name for x in sp.fit] == ["a.h5", "c.h5", "e.h5"]
    assert [x.name for x in sp.heldout] == ["b.h5", "d.h5"]
    assert split_flights(list(reversed(fl))).heldout[0].name == "b.h5"
    sp = split_flights(fl, heldout=["e.h5"])
    assert [x.name for x in sp.heldout] == ["e.h5"] and len(sp.fit) == 4


def test_one_flight_is_split_in_time():
    lf = _flight("only.h5", 20.0)
    sp = split_flights([lf])
    assert len(sp.fit) == len(sp.heldout) == 1
    assert "split in time" in sp.note
    # the cut is the middle of the airborne part (2 s .. 18 s)
    assert sp.fit[0].flight.t_end <= 10.01 and sp.heldout[0].flight.t_start >= 9.99


def test_crazyflie_rotor_labels():
    """Simulator rotor k (PX4 quad-x: front-right, rear-left, front-left, rear-right) against the
    Crazyflie's m1..m4 (front-right, rear-right, rear-left, front-left)."""
    f = _flight("cf.csv").flight
    f = Flight(
        f.streams,
        {
            "source": "cf.csv",
            "motor_labels": ["m1", "m2", "m3", "m4"],
            "motor_layout": ["front-right", "rear-right", "rear-left", "front-left"],
        },
    )
    rm = rotor_map(f, "crazyflie")
    assert rm.labels == ["m1", "m3", "m4", "m2"]
    assert rm.columns == [0, 2, 3, 1]
    # without reader metadata: PX4 order, labelled M1..M4
    assert rotor_map(_flight("sim.h5").flight).labels == ["M1", "M2", "M3", "M4"]


def test_crazypad_cut_propeller(real_data, tmp_path):
    from flightlog.readers import read_flight

    root = real_data / "crazypad"
    if not (root / "cut_propeller_M3_2mm").is_dir():
        pytest.skip(f"CrazyPAD logs not found under {root}")
    f = read_flight(next((root / "normal_flight").glob("*.csv")))
    assert rotor_map(f, "crazyflie").labels == ["m1", "m3", "m4", "m2"]
    out = tmp_path / "cp"
    argv = ["gap", "--real", str(root / "cut_propeller_M3_2mm"), "--reference", str(root / "normal_flight")]
    argv += ["--vehicle", "crazyflie", "--out", str(out), "--boot", "5", "--no-progress"]
    argv += ["--candidates", CANDIDATES]
    assert main(argv) == 0
    s = json.loads((out / "summary.json").read_text())
    assert tuple(s) == SUMMARY_KEYS
    k = s["calibration"]["params"]["thrust_coefficient"]
    assert len(k["per_flight"]) == 12  # the twelve normal flights
    # the E9 files of this folder log the controller, not the motors: their commands come from
    # the firmware's mixer, and the gyro channels the normal flights lack are not compared
    md = (out / "report.md").read_text()
    assert "no motor stream" not in md
    assert "not compared (replayed on diagnosed flights only" in md and "moment_z" in md
    # CrazyPAD's m3 is its rear-left rotor, the simulator's rotor 1
    assert "| 1 | rear-left | 2 | m3 |" in md
