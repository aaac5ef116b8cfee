"""Carrying a calibration into the simulator (:mod:`eval.gap.transfer`): a preset whose flights
calibrate to given figures.

Analytic case: the target figures are those of the paper's vehicle flown with a known motor KV and
a known linear drag; :func:`match_preset`, started from the preset as written, must find both
again from the flights alone (the figures are what the calibration of real logs would give).
"""

from __future__ import annotations

import pytest

from eval.gap.transfer import _fly, calibration_figures, match_preset
from sim.vehicle import load_vehicle

PLAN, DURATION, SEED = "figure8", 30.0, 11


@pytest.fixture(scope="module")
def known():
    kv = 1.12 * load_vehicle("paper").motor.kv_rpm_per_volt
    truth = {"motor": {"kv_rpm_per_volt": kv}, "drag": {"linear_x": 0.06, "linear_y": 0.06}}
    return truth, calibration_figures(_fly("paper", PLAN, truth, 2, DURATION, SEED), "paper")


def test_match_preset_finds_a_known_kv_and_linear_drag(known):
    truth, target = known
    plain = calibration_figures(_fly("paper", PLAN, {}, 2, DURATION, SEED), "paper")
    # the changes are visible to the calibration (so the test could fail)
    assert target["thrust_coefficient"] > 1.15 * plain["thrust_coefficient"]
    assert target["linear_drag"][0] > plain["linear_drag"][0] + 0.08
    m = match_preset(target, "paper", PLAN, flights=2, duration=DURATION, seed=SEED, iterations=2)
    assert m.history[0]["thrust_coefficient"] == pytest.approx(plain["thrust_coefficient"])
    assert m.reached["thrust_coefficient"] == pytest.approx(target["thrust_coefficient"], rel=0.02)
    for j in (0, 1):
        assert m.reached["linear_drag"][j] == pytest.approx(target["linear_drag"][j], abs=0.01)
    got = m.fragment["vehicle"]
    assert got["motor"]["kv_rpm_per_volt"] == pytest.approx(truth["motor"]["kv_rpm_per_volt"], rel=0.03)
    assert got["drag"]["linear_x"] == pytest.approx(0.06, abs=0.015)
    assert len(m.history) == 3
