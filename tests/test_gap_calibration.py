"""Calibration of the nominal model (issue 17 item 2): the accelerometer bias is fitted with the
thrust coefficient and the linear drag, so that a bias is not read as drag (or later as wind or
added mass); and the replay's kinematic accelerometer channel on a mocap with position only.

Synthetic flights (the replay's own force model, as in ``tests/test_gap_localise.py``): floor, climb
to 1 m, hover, cruise north at +1.5 m/s then back at -1.5 m/s, hover, landing, floor; 200 Hz;
level attitude; ``f = (-d v_x + b_x, b_y, -k_T sum c^2 + b_z)`` in the air and ``R^T (0, 0, -g) + b``
on the floor, plus white noise. Then simulated flights of the paper's vehicle (``aio generate``'s
path) with and without the ``imu_scale_bias`` effect, same seed: the same truth, the same sensor
unit, the biased one off by the known bias.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import replay_test_flight

from eval.gap.replay import (
    accel_bias_of,
    at_rest_accel_bias,
    fit_nominal,
    replay,
)
from flightlog import Flight

G = 9.80665
K_T = 12.0  # m/s^2 per command^2
DRAG = 0.06  # 1/s (the size helpers found on simulated flights)
NOISE = 0.05  # m/s^2
FS = 200.0
BIAS = np.array([0.33, -0.21, 0.25])  # m/s^2 FRD


def synth_flight(seed: int, bias=BIAS, floor: bool = True, both_signs: bool = True) -> Flight:
    """One synthetic flight (module docstring); ``floor=False`` cuts the floor off (a log recorded
    in flight only), ``both_signs=False`` flies the cruise north only."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 45.0, 1.0 / FS)
    h = np.interp(t, [0, 3, 5, 40, 42, 45], [0, 0, 1, 1, 0, 0])
    back = -1.5 if both_signs else 1.5
    vx = np.interp(t, [0, 10, 11, 19, 20, 25, 26, 34, 35, 45], [0, 0, 1.5, 1.5, 0, 0, back, back, 0, 0])
    x = np.cumsum(vx) / FS
    vz = -np.gradient(h, t)
    pos = np.stack([x, np.zeros_like(t), -h], 1)
    vel = np.stack([vx, np.zeros_like(t), vz], 1)
    air = (t > 3.0) & (t < 42.0)
    c0 = np.sqrt(G / (4 * K_T))
    wander = (
        1 + 0.05 * np.sin(0.7 * t[:, None] + rng.uniform(0, 6, 4)) + 0.01 * rng.standard_normal((len(t), 4))
    )
    cmd = np.where(air[:, None], c0 * wander, 0.0)
    f = np.zeros((len(t), 3))
    f[:, 2] = np.where(air, -K_T * np.sum(cmd**2, 1), -G)
    f[:, 0] = np.where(air, -DRAG * vx, 0.0)
    f += np.asarray(bias)[None, :] + NOISE * rng.standard_normal(f.shape)
    fl = replay_test_flight(t, f, cmd, pos, vel, rng, f"synthetic seed {seed}")
    return fl if floor else fl.slice(6.0, 39.0)


def test_bias_at_rest_given_back_and_drag_right():
    flights = [synth_flight(s, bias=BIAS + 0.05 * s) for s in (1, 2, 3)]
    model = fit_nominal(flights)
    assert model.thrust_coefficient == pytest.approx(K_T, rel=0.005)
    assert model.linear_drag[0] == pytest.approx(DRAG, rel=0.05)
    # flown along x only: y takes x's drag by the airframe's symmetry, not 0, and says so
    assert model.drag_by_symmetry == "y" and model.linear_drag[1] == model.linear_drag[0]
    assert fit_nominal(flights, fit_linear_drag=False).drag_by_symmetry == ""
    for s, b, src in zip((1, 2, 3), model.per_flight_accel_bias, model.accel_bias_source, strict=True):
        assert np.allclose(b, BIAS + 0.05 * s, atol=0.01), (b, s)
        assert src.endswith("at rest")
    assert np.allclose(model.accel_bias, BIAS + 0.1, atol=0.01)
    # the flights disagree far beyond their at-rest error: each is calibrated on its own
    assert all(b > 0.03 for b in model.accel_bias_between)
    other = synth_flight(9, bias=BIAS - 0.2)
    assert np.allclose(accel_bias_of(other, model), BIAS - 0.2, atol=0.01)
    r = replay(other, model)
    for ax in "xyz":
        c = r.channels[f"specific_force_{ax}"]
        assert abs(np.mean(c.residual[c.valid])) < 0.01, ax
    d = model.to_dict()
    assert d["accel_bias"] == list(model.accel_bias) and len(d["per_flight_accel_bias"]) == 3
    # without the bias the same fit reads it as drag (x: the bias over the cruise's mean speed)
    # and into the thrust coefficient (z: b_z / g of it)
    plain = fit_nominal(flights, fit_accel_bias=False)
    assert abs(plain.linear_drag[0] - DRAG) > 0.2 * DRAG or abs(plain.thrust_coefficient / K_T - 1) > 0.01


def test_one_unit_shares_its_bias():
    """Flights that agree within their at-rest error (one unit, one calibration): the between-flight
    spread is ~0 and every flight gets the shared mean (not its own noisier value)."""
    flights = [synth_flight(s) for s in (1, 2, 3, 4)]
    model = fit_nominal(flights)
    assert all(b < 0.01 for b in model.accel_bias_between)
    assert np.allclose(model.accel_bias, BIAS, atol=0.005)
    assert np.allclose(accel_bias_of(synth_flight(8), model), model.accel_bias, atol=0.003)


def test_bias_in_flight_without_floor():
    """A log recorded in flight only: x from the hover and the cruise in both directions (drag odd
    in the speed, the bias even), y (no speed) its mean; z not identifiable from a thrust that
    varies by a few per cent (the intercept's variance inflation is far above 10): held at 0, and
    the thrust coefficient carries it (``b_z / g`` of it), as the calibration says."""
    flights = [synth_flight(s, floor=False) for s in (1, 2)]
    assert at_rest_accel_bias(flights[0]) is None
    model = fit_nominal(flights)
    assert model.linear_drag[0] == pytest.approx(DRAG, rel=0.1)
    for b, src in zip(model.per_flight_accel_bias, model.accel_bias_source, strict=True):
        assert "in flight" in src and "z not identifiable" in src, src
        assert np.allclose(b[:2], BIAS[:2], atol=0.02), b
        assert b[2] == 0.0
    assert model.thrust_coefficient == pytest.approx(K_T * (1 - BIAS[2] / G), rel=0.005)


def test_bias_not_identifiable_is_left_out():
    """Cruise at one constant speed only: the x bias cannot be told from the drag; it is held at 0
    and the calibration says so (the drag then carries it); y is still found."""
    cruise = synth_flight(1).slice(11.0, 19.0)
    model = fit_nominal([cruise])
    assert "x not identifiable" in model.accel_bias_source[0]
    assert model.per_flight_accel_bias[0][0] == 0.0
    assert model.linear_drag[0] == pytest.approx(DRAG - BIAS[0] / 1.5, rel=0.05)
    assert abs(model.per_flight_accel_bias[0][1] - BIAS[1]) < 0.02


# ------------------------------------------------------------------ simulated flights
@pytest.fixture(scope="module")
def sim_pair():
    from sim.dataset import GenerateConfig, fly_one

    def fly(effects: str, vehicle: dict):
        cfg = GenerateConfig(
            flights=1,
            duration=12.0,
            seed=21,
            plan="manual",
            effects=effects,
            vehicle=json.loads(json.dumps(vehicle)),
        )
        return fly_one(cfg, 0, overlap_sensors=False)

    theta = {
        "accel_scale": [0.0, 0.0, 0.0],
        "accel_bias": BIAS.tolist(),
        "gyro_scale": [0.0] * 3,
        "gyro_bias": [0.0] * 3,
    }
    return fly("", {}), fly("+imu_scale_bias", {"imu_scale_bias": theta})


def test_simulated_bias_given_back(sim_pair):
    nominal, biased = sim_pair
    m0 = fit_nominal([nominal], vehicle="paper")
    m1 = fit_nominal([biased], vehicle="paper")
    db = np.array(m1.per_flight_accel_bias[0]) - np.array(m0.per_flight_accel_bias[0])
    assert np.allclose(db, BIAS, atol=0.01), db
    # the unit's own turn-on bias (truth, mean over the flight) is found on the nominal flight
    # to within its scale and misalignment errors (0.5 % and ~1 mrad of g: a few cm/s^2)
    tb = np.asarray(nominal["truth"].fields["imu_accel_bias"], float).mean(axis=0)
    assert np.allclose(m0.per_flight_accel_bias[0], tb, atol=0.08), (m0.per_flight_accel_bias, tb)
    # the bias is not read as drag or thrust
    assert m1.thrust_coefficient == pytest.approx(m0.thrust_coefficient, rel=0.002)
    assert np.allclose(m1.linear_drag, m0.linear_drag, atol=0.005)
    # the kinematic channel replays the simulated mocap (position only); calibrated on each
    # flight's own rest (the default), the turn-on bias and the added bias do not show, there
    # or in the specific force
    import dataclasses

    from eval.gap.replay import at_rest_weight

    r0, r1 = replay(nominal, m0), replay(biased, m0)
    assert "imu_kinematic_z" in r0.channels, r0.skipped.get("imu_kinematic_z")
    w = at_rest_weight(biased, m0)
    assert np.all(w > 0.99), w  # the flights' biases differ by power-up (the 20 mg prior)
    for ax in "xyz":
        c0, c1 = r0.channels[f"imu_kinematic_{ax}"], r1.channels[f"imu_kinematic_{ax}"]
        ok = c0.valid & c1.valid
        assert abs(np.mean(c1.residual[ok] - c0.residual[ok])) < 0.01, ax
        assert abs(np.mean(c0.residual[ok])) < 0.08, ax
        s1 = r1.channels[f"specific_force_{ax}"]
        assert abs(np.mean(s1.residual[s1.valid])) < 0.05, ax
    # with the reference's bias applied to every flight (one unit, no recalibration at rest) the
    # kinematic channel shows the added bias, and the unit's own turn-on bias is the reference's
    m_unit = dataclasses.replace(m0, accel_bias_at_rest=False)
    r0, r1 = replay(nominal, m_unit), replay(biased, m_unit)
    for i, ax in enumerate("xyz"):
        c0, c1 = r0.channels[f"imu_kinematic_{ax}"], r1.channels[f"imu_kinematic_{ax}"]
        ok = c0.valid & c1.valid
        assert np.mean(c1.residual[ok] - c0.residual[ok]) == pytest.approx(BIAS[i], abs=0.01)
        assert np.mean(c0.residual[ok]) + m_unit.accel_bias[i] == pytest.approx(tb[i], abs=0.08)
    # ... and the sensor candidate's signature says the same
    from eval.gap.candidates import CANDIDATES

    th = {f"accel_bias_{a}": float(v) for a, v in zip("xyz", BIAS, strict=True)}
    d = CANDIDATES["imu_scale_bias"].delta(biased, m_unit, biased["imu"].t, th, None)
    assert np.allclose(d["imu_kinematic_x"], BIAS[0])
    d = CANDIDATES["imu_scale_bias"].delta(biased, m0, biased["imu"].t, th, None)
    assert np.all(np.abs(d["imu_kinematic_x"]) < 0.01) and np.all(np.abs(d["specific_force_z"]) < 0.01)
