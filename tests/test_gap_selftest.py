"""The gap selftest (issue 17 item 7): cases, pseudo-real flights, figures, ``aio gap selftest``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from eval.gap import selftest as st
from eval.gap.candidates import CANDIDATES
from flightlog import load_flight

#: the small end-to-end selftest: two candidates of the library (one per rotor)
SMALL = ("added_mass", "rotor_thrust_loss")


def _small_cfg(**kw) -> st.SelftestConfig:
    base = dict(
        seed=3,
        flights=1,
        reference=2,
        duration=20.0,
        candidates=SMALL,
        library=SMALL,
        controls=1,
        outside=("dryden_turbulence",),
        workers=1,
        n_boot=5,
    )
    return st.SelftestConfig(**{**base, **kw})


def test_cases_draw_within_the_selftest_ranges_and_are_reproducible():
    cfg = st.SelftestConfig(seed=7, controls=2)
    cases = st.make_cases(cfg, CANDIDATES, n_rotors=4)
    withheld = [c for c in cases if c.kind == "withheld"]
    assert sorted(c.effect for c in withheld) == sorted(CANDIDATES)
    assert sum(c.kind == "control" for c in cases) == 2
    assert [c.effect for c in cases if c.kind == "outside"] == ["dryden_turbulence"]
    for c in withheld:
        cand = CANDIDATES[c.effect]
        assert c.drawn, c.effect
        for p in cand.params:
            if p.name in c.drawn:
                assert p.selftest[0] <= c.theta[p.name] <= p.selftest[1], (c.effect, p.name)
            else:
                assert c.theta[p.name] == p.initial
        assert (c.rotor is not None) == cand.per_rotor
        if cand.per_rotor:
            assert 0 <= c.rotor < 4
        # the configuration switches the effect on in the simulator
        gen = st.generate_config(cfg, c.config, c.seed, 2)
        assert gen.effects, c.effect
    # ids and seeds: neutral names (the flights' metadata must not tell the effect), distinct seeds
    assert all(c.id.startswith("case_") for c in cases)
    assert len({c.seed for c in cases}) == len(cases)
    # same seed, same cases; a candidate's draw does not depend on which others are withheld
    again = st.make_cases(cfg, CANDIDATES, n_rotors=4)
    assert [(c.effect, c.theta, c.rotor, c.seed) for c in again] == [
        (c.effect, c.theta, c.rotor, c.seed) for c in cases
    ]
    one = st.make_cases(st.SelftestConfig(seed=7, candidates=("wind",)), CANDIDATES, n_rotors=4)
    w = next(c for c in cases if c.effect == "wind")
    assert one[0].theta == w.theta and one[0].seed == w.seed
    other = st.make_cases(st.SelftestConfig(seed=8), CANDIDATES, n_rotors=4)
    assert next(c for c in other if c.effect == "wind").theta != w.theta


def test_summary_figures_follow_their_definitions():
    def entry(kind, withheld=None, named="none", claims=(), correct=False, perr=None, frac=0.0, unexpl=False):
        e = {
            "kind": kind,
            "withheld": withheld if kind == "withheld" else None,
            "outside": withheld if kind == "outside" else None,
            "named": named,
            "claims": list(claims),
            "correct": correct,
            "unexplained": unexpl,
            "shrink": {"fraction": frac},
        }
        if perr is not None:
            e["param_error"] = perr
        return e

    entries = [
        entry("withheld", "wind", "wind", ["wind"], True, 0.1, 0.8),
        entry("withheld", "added_mass", "wind", ["wind"], False, 1.0, 0.2),
        entry("withheld", "com_offset", "com_offset", ["com_offset"], True, 0.3, 0.9),
        entry("control", named="unexplained", unexpl=True),
        entry("control", named="wind", claims=["wind"]),
        entry("outside", "dryden_turbulence", "unexplained", unexpl=True),
    ]
    s = st.summarise(entries)
    assert s["top1_accuracy"] == pytest.approx(2 / 3)
    assert s["param_error_median"] == pytest.approx(0.3)
    assert s["shrink_median"] == pytest.approx(0.8)
    assert s["control_false_claims"] == pytest.approx(0.5)
    assert s["outside_reported_unexplained"] == pytest.approx(1.0)
    conf = s["confusion"]
    m = dict(zip(conf["rows"], conf["counts"], strict=True))
    col = {c: i for i, c in enumerate(conf["cols"])}
    assert m["added_mass"][col["wind"]] == 1 and m["wind"][col["wind"]] == 1
    assert m["none"][col["unexplained"]] == 1 and m["none"][col["wind"]] == 1
    assert m["outside:dryden_turbulence"][col["unexplained"]] == 1
    assert sum(map(sum, conf["counts"])) == len(entries)


def test_relative_parameter_error_over_the_drawn_parameters():
    cand = CANDIDATES["clock_offset"]
    true = {p.name: 0.0 for p in cand.params} | {"offset_imu": 0.05}
    fit = dict(true) | {"offset_imu": 0.045, "offset_baro": 0.01}
    err = st._rel_error(cand, true, fit, ["offset_imu"])
    assert list(err) == ["offset_imu"]
    assert err["offset_imu"] == pytest.approx(0.1)


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("selftest") / "st"
    summary = st.run_selftest(out, _small_cfg(), progress=False)
    return out, summary


def test_small_selftest_end_to_end(small_run):
    out, summary = small_run
    data = json.loads((out / "summary.json").read_text())
    for key in st.SUMMARY_KEYS:
        assert key in data
        assert data[key] is not None and 0.0 <= data[key] <= 1.0, key
    assert len(data["cases"]) == len(SMALL) + 1 + 1
    for e in data["cases"]:
        for key in ("withheld", "strength", "named", "fitted", "rotor", "shrink", "seed"):
            assert key in e
    # each withheld effect is named, with its parameters near the drawn ones
    withheld = [e for e in data["cases"] if e["kind"] == "withheld"]
    assert sorted(e["withheld"] for e in withheld) == sorted(SMALL)
    for e in withheld:
        assert e["named"] == e["withheld"], e
        assert set(e["fitted"]) == {p.name for p in CANDIDATES[e["withheld"]].params}
        assert e["shrink"]["fraction"] > 0.0
    assert data["top1_accuracy"] == 1.0
    # the control flights: nothing claimed
    assert data["control_false_claims"] == 0.0
    assert all(not e["claims"] for e in data["cases"] if e["kind"] == "control")
    png = (out / "confusion.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    text = st.format_report(summary)
    assert "confusion matrix" in text and "top-1 attribution" in text


def test_pseudo_real_flights_carry_no_truth(small_run):
    out, _ = small_run
    files = sorted((out / "flights").glob("*.h5"))
    # 2 reference flights and 2 per case
    assert len(files) == 2 + 2 * (len(SMALL) + 2)
    f = load_flight(files[0])
    assert "truth" not in f
    assert {"imu", "esc", "mocap"} <= set(f.streams)
    assert set(f.metadata) == {"source", "vehicle_preset", "storage_precision"}
    assert f.metadata["vehicle_preset"] == "paper"
    names = " ".join(load_flight(p).metadata["source"] for p in files)
    assert not any(name in names for name in CANDIDATES)


def test_rerun_resumes_from_the_cached_flights(small_run, monkeypatch):
    out, summary = small_run
    before = {p: p.stat().st_mtime_ns for p in (out / "flights").glob("*.h5")}

    def no_flying(job):
        raise AssertionError(f"flew {job[3]} again")

    monkeypatch.setattr(st, "_fly_job", no_flying)
    again = st.run_selftest(
        out, _small_cfg(candidates=("added_mass",), controls=0, outside=()), progress=False
    )
    assert {p: p.stat().st_mtime_ns for p in (out / "flights").glob("*.h5")} == before
    first = next(e for e in summary["cases"] if e["withheld"] == "added_mass")
    assert again["cases"][0]["strength"] == first["strength"]
    assert again["cases"][0]["named"] == first["named"]
    assert math.isclose(again["cases"][0]["fitted"]["mass"], first["fitted"]["mass"], rel_tol=1e-9)


@pytest.mark.parametrize(
    "argv",
    [
        ["--flights", "0"],
        ["--flights", "two"],
        ["--seed", "-1"],
        ["--candidates", "no_such_effect"],
        ["--outside", "no_such_phenomenon"],
        ["--vehicle", "no_such_vehicle"],
        [],  # --out missing
    ],
)
def test_bad_arguments_one_error_line_exit_2(argv, tmp_path, capsys):
    from eval.cli import main

    out = [] if argv == [] else ["--out", str(tmp_path / "out")]
    assert main(["gap", "selftest", *out, *argv, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("aio: error: "), err


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    from eval.cli import main

    f = tmp_path / "file"
    f.write_text("x")
    assert main(["gap", "selftest", "--out", str(f), "--candidates", "wind", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "must be a folder" in err[0]


def test_fitted_values_are_finite(small_run):
    _, summary = small_run
    for e in summary["cases"]:
        assert all(np.isfinite(v) for v in e["fitted"].values())
