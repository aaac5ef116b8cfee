"""The ``ground_flow`` candidate of the gap diagnosis (issue 17) and the ``network_velocity_*``
replay channels.

Flights: one short manual flight of the ``aio generate`` path (:func:`sim.dataset.fly_one`) flown
with the candidate's ``sim_config(theta)`` (the ground flow at a strength away from the default)
and the same flight with the effect switched off (``--effects -ground_flow``), same seed. The
ground flow changes no force (it is flow at the anemometer sites and pressure at the barometer),
so both flights have the same truth and the same sensor unit; the nominal model is the paper's
vehicle with its ground flow withheld (:func:`withheld_vehicle_toml`), as the diagnosis of a
withheld effect sees it. The residual of the flight with the effect minus that of the flight
without (sample by sample: the sensor noise and the unmodelled rest cancel) is fitted with the
candidate's ``delta``, evaluated from the log's own mocap state and rotor speeds.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from flightlog import Flight, Stream
from flightlog.frames import rotate_to_body
from sim.dataset import GenerateConfig, fly_one

DURATION = 12.0
SEED = 5
STRENGTH = 2.5


def _fly(fragment: dict) -> Flight:
    cfg = GenerateConfig(
        flights=1,
        duration=DURATION,
        seed=SEED,
        plan="manual",
        effects=fragment["effects"],
        vehicle=json.loads(json.dumps(fragment.get("vehicle", {}))),
    )
    return fly_one(cfg, 0, overlap_sensors=False)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    from eval.gap.candidates import CANDIDATES
    from eval.gap.candidates.ground_flow import withheld_vehicle_toml
    from eval.gap.replay import NominalModel

    cand = CANDIDATES["ground_flow"]
    with_effect = _fly(cand.sim_config({"strength": STRENGTH}, None))
    without = _fly({"effects": "-ground_flow"})
    toml = withheld_vehicle_toml(tmp_path_factory.mktemp("gf") / "paper_withheld.toml")
    model = NominalModel(input="esc.rpm", thrust_coefficient=1.0, vehicle=str(toml))
    return cand, with_effect, without, model


def test_sim_config_round_trips(setup):
    cand, with_effect, without, _ = setup
    from eval.gap.candidates.ground_flow import reference_params

    flow = with_effect.metadata["vehicle"]["induced_flow"]
    ref = reference_params()
    assert flow["outwash_coefficient"] == pytest.approx(STRENGTH * ref.outwash_coefficient)
    assert flow["fountain_coefficient"] == pytest.approx(STRENGTH * ref.fountain_coefficient)
    assert flow["baro_stagnation_coefficient"] == pytest.approx(STRENGTH * ref.baro_stagnation_coefficient)
    assert with_effect.metadata["effects"]["ground_flow"]["on"] is True
    assert without.metadata["effects"]["ground_flow"]["on"] is False
    # the effect changes no force: the two flights share their truth
    np.testing.assert_allclose(with_effect["truth"]["position"], without["truth"]["position"], atol=1e-9)


def test_strength_recovered(setup):
    """theta back within 15 % from the anemometer and barometer channels."""
    cand, with_effect, without, model = setup
    from eval.gap.replay import replay

    r_on = replay(with_effect, model, channels=list(cand.channels))
    r_off = replay(without, model, channels=list(cand.channels))
    assert set(cand.channels) <= set(r_on.channels), r_on.skipped
    a_rows, b_rows = [], []
    for c in cand.channels:
        ch_on, ch_off = r_on.channels[c], r_off.channels[c]
        ok = ch_on.valid & ch_off.valid
        y = (ch_on.residual - ch_off.residual)[ok]
        d0 = cand.delta(with_effect, model, ch_on.t, {"strength": 0.0}, None)[c][ok]
        d1 = cand.delta(with_effect, model, ch_on.t, {"strength": 1.0}, None)[c][ok]
        w = 1.0 / max(float(np.std(ch_off.residual[ok])), 1e-6)
        a_rows.append(w * (d1 - d0))
        b_rows.append(w * (y - d0))
    a, b = np.concatenate(a_rows), np.concatenate(b_rows)
    s = float(a @ b / (a @ a))
    print(f"ground_flow strength: fitted {s:.3f}, flown {STRENGTH}")
    assert abs(s - STRENGTH) / STRENGTH < 0.15, s
    # and the fit explains most of the difference the effect made
    res = b - s * a
    assert float(res @ res) < 0.2 * float(b @ b)


def test_delta_sits_near_the_floor(setup):
    """The delta lives where the slipstreams reach the floor: 1 m above it only the tail of the
    fountain's exponential decay is left (exp(-zeta / (H_f R)), some 1e-3 of the near-floor value)."""
    cand, with_effect, _, model = setup
    a = with_effect["anemometer"]
    d = cand.delta(with_effect, model, a.t, {"strength": STRENGTH}, None)
    m = with_effect["mocap"]
    height = -np.interp(a.t, m.t, np.asarray(m.fields["position"], float)[:, 2])
    low, high = height < 0.3, height > 1.0
    assert low.sum() > 100 and high.sum() > 100
    mag = np.sqrt(sum(d[f"anemometer_flow_{j}"] ** 2 for j in range(4)))
    near = float(np.sqrt(np.mean(mag[low] ** 2)))
    assert near > 0.05
    assert float(np.max(mag[high])) < 0.01 * near


def test_delta_zero_at_the_default_nominal(setup):
    """Against the simulator's default nominal (ground flow at strength 1) the delta at s = 1 is
    0: the candidate evaluates the same flow model as the channel's prediction."""
    cand, with_effect, _, _ = setup
    from eval.gap.replay import NominalModel

    model = NominalModel(input="esc.rpm", thrust_coefficient=1.0, vehicle="paper")
    a = with_effect["anemometer"]
    d = cand.delta(with_effect, model, a.t, {"strength": 1.0}, None)
    for j in range(4):
        assert float(np.max(np.abs(d[f"anemometer_flow_{j}"]))) < 1e-9
    b = with_effect["baro"]
    db = cand.delta(with_effect, model, b.t, {"strength": 1.0}, None)["baro_height"]
    assert float(np.max(np.abs(db))) < 1e-6


def test_network_velocity_channel(setup):
    """A network stream equal to the body velocity plus a known error: the channel's residual is
    that error (the mocap's own velocity from its position, 0.1 s Savitzky-Golay)."""
    _, flight, _, _ = setup
    from eval.gap.replay import replay

    tr = flight["truth"]
    tn = np.arange(tr.t[0] + 0.5, tr.t[-1] - 0.5, 0.01)
    v = np.stack([np.interp(tn, tr.t, tr["velocity"][:, i]) for i in range(3)], 1)
    q = np.stack([np.interp(tn, tr.t, tr["q"][:, i]) for i in range(4)], 1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    err = np.array([0.3, -0.2, 0.1])
    vb = rotate_to_body(q, v) + err
    net = Stream("network", tn, {"velocity_body": vb}, {"velocity_body": {"unit": "m/s", "frame": "frd"}})
    f = flight.with_stream(net)
    r = replay(f, None, channels=["network_velocity_x", "network_velocity_y", "network_velocity_z"])
    for i, ax in enumerate("xyz"):
        ch = r.channels[f"network_velocity_{ax}"]
        assert ch.valid.sum() > 0.9 * len(tn)
        assert float(np.median(ch.residual[ch.valid])) == pytest.approx(err[i], abs=0.02)
    # no network stream: skipped with its reason
    r0 = replay(flight, None, channels=["network_velocity_x"])
    assert "network_velocity_x" in r0.skipped
