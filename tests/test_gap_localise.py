"""Gap replay and localisation (eval.gap): known injected residuals are found where they were put.

Synthetic flights: floor 0-3 s, takeoff 3-5 s (climb to 1 m), hover 5-15 s, cruise 15-25 s
(1.5 m/s north), hover 25-30 s, landing 30-32 s, floor 32-35 s, 200 Hz, level attitude. The
measured specific force is produced by the replay's own force model (thrust ``k_T sum c_i^2``
along -z, linear drag ``-d v``, the floor's reaction ``-g`` with the motors off) plus white noise,
so a correct replay leaves only that noise; an injected residual is added on top.
"""

from __future__ import annotations

import glob

import numpy as np
import pytest
from conftest import replay_test_flight

from eval.gap.localise import THRESHOLD, heatmap, localise
from eval.gap.phases import segment_phases
from eval.gap.replay import compare_distributions, fit_nominal, replay
from flightlog import Flight, Stream
from flightlog.readers import read_flight

G = 9.80665
K_T = 12.0  # m/s^2 per command^2: hover command sqrt(g / (4 k)) = 0.452
DRAG = 0.3  # 1/s
NOISE = 0.05  # m/s^2 per sample
FS = 200.0
HOVER1 = (5.0, 15.0)
FLOOR1 = (0.0, 3.0)


def synth_flight(
    seed: int, offset: float = 0.0, offset_span=HOVER1, tone: float = 0.0, tone_span=FLOOR1
) -> Flight:
    """One synthetic flight (module docstring); ``offset`` (m/s^2) added to the measured specific
    force x in ``offset_span``, a 30 Hz tone of amplitude ``tone`` to z in ``tone_span``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 35.0, 1.0 / FS)
    h = np.interp(t, [0, 3, 5, 30, 32, 35], [0, 0, 1, 1, 0, 0])
    vx = np.interp(t, [0, 15, 15.5, 24.5, 25, 35], [0, 0, 1.5, 1.5, 0, 0])
    x = np.cumsum(vx) / FS
    vz = -np.gradient(h, t)
    pos = np.stack([x, np.zeros_like(t), -h], 1)
    vel = np.stack([vx, np.zeros_like(t), vz], 1)
    air = (t > 3.0) & (t < 32.0)
    c0 = np.sqrt(G / (4 * K_T))
    wander = (
        1 + 0.03 * np.sin(0.7 * t[:, None] + rng.uniform(0, 6, 4)) + 0.01 * rng.standard_normal((len(t), 4))
    )
    cmd = np.where(air[:, None], c0 * wander, 0.0)
    f = np.zeros((len(t), 3))
    f[:, 2] = np.where(air, -K_T * np.sum(cmd**2, 1), -G)
    f[:, 0] = np.where(air, -DRAG * vx, 0.0)
    f += NOISE * rng.standard_normal(f.shape)
    f[:, 0] += np.where((t >= offset_span[0]) & (t < offset_span[1]), offset, 0.0)
    f[:, 2] += np.where((t >= tone_span[0]) & (t < tone_span[1]), tone * np.sin(2 * np.pi * 30.0 * t), 0.0)
    return replay_test_flight(t, f, cmd, pos, vel, rng, f"synthetic seed {seed}")


@pytest.fixture(scope="module")
def reference():
    flights = [synth_flight(s) for s in (1, 2, 3)]
    model = fit_nominal(flights)
    return model, [replay(f, model, name=f"ref{i}") for i, f in enumerate(flights)]


def test_phases_of_synthetic_flight():
    ph = segment_phases(synth_flight(0))
    lab = ph.labels
    t = ph.t
    assert (lab[(t > 0.5) & (t < 2.5)] == "floor").all()
    assert (lab[(t > 33) & (t < 34.5)] == "floor").all()
    assert np.mean(lab[(t > 3.5) & (t < 4.5)] == "takeoff") > 0.9
    assert np.mean(lab[(t > 6) & (t < 14.5)] == "hover") > 0.95
    assert np.mean(lab[(t > 16) & (t < 24)] == "cruise") > 0.95
    assert np.mean(lab[(t > 30.5) & (t < 31.5)] == "landing") > 0.9


def test_replay_same_model_near_zero(reference):
    model, refs = reference
    assert model.thrust_coefficient == pytest.approx(K_T, rel=0.01)
    assert model.linear_drag[0] == pytest.approx(DRAG, rel=0.1)
    r = replay(synth_flight(7), model)
    for ax in "xyz":
        c = r.channels[f"specific_force_{ax}"]
        res = c.residual[c.valid]
        assert abs(res.mean()) < 0.01, ax
        assert np.sqrt(np.mean(res**2)) < 1.3 * NOISE, ax
    # the motor stream is symmetric: every share is ~1/4
    assert all(abs(s - 0.25) < 0.01 for s in model.motor_share)


def test_wrong_thrust_coefficient_shows_in_z(reference):
    model, _ = reference
    from dataclasses import replace

    r = replay(synth_flight(8), replace(model, thrust_coefficient=0.9 * model.thrust_coefficient))
    c = r.channels["specific_force_z"]
    air = segment_phases(r.flight, c.t).labels == "hover"
    assert c.residual[air].mean() == pytest.approx(-0.1 * G, rel=0.05)


def test_offset_in_hover_localised(reference, tmp_path):
    model, refs = reference
    diag = [replay(synth_flight(20 + i, offset=0.3), model, name=f"d{i}") for i in range(2)]
    loc = localise(diag, refs)
    top = loc.cells[0]
    assert (top.channel, top.phase, top.band) == ("specific_force_x", "hover", "0-1")
    assert top.score > THRESHOLD
    assert set(loc.summary(1)[0]) == {"channel", "phase", "regime", "band", "score"}
    # every claimed cell is in a channel that carries the accelerometer's x (the offset's edges
    # also leak into the neighbouring phases and the 1-5 Hz band: a step has that content)
    assert {c.channel for c in loc.claimed()} <= {
        "specific_force_x",
        "imu_kinematic_x",
        "specific_force_norm",
    }
    spans = [s for s in loc.spans if s.channel == "specific_force_x" and s.band == "0-1" and s.flight == "d0"]
    assert spans, "no departure span found"
    best = max(spans, key=lambda s: s.peak)
    # tolerance: 1 s at each end (the 0-1 Hz filter's settling and the CUSUM's delay)
    assert abs(best.t_start - HOVER1[0]) < 1.0 and abs(best.t_end - HOVER1[1]) < 1.0
    png = heatmap(loc, tmp_path / "heat.png")
    assert png.stat().st_size > 1000


def test_tone_on_floor_localised(reference):
    model, refs = reference
    diag = [replay(synth_flight(30 + i, tone=0.3), model, name=f"d{i}") for i in range(2)]
    loc = localise(diag, refs)
    top = loc.cells[0]
    assert (top.channel, top.phase, top.band) == ("specific_force_z", "floor", "20+")
    spans = [s for s in loc.spans if s.channel == "specific_force_z" and s.band == "20+" and s.flight == "d0"]
    assert spans
    best = max(spans, key=lambda s: s.peak)
    assert best.t_start < FLOOR1[0] + 0.5 and abs(best.t_end - FLOOR1[1]) < 0.5


def test_control_no_false_claims(reference):
    """Nothing injected: no cell above the threshold, no departure span, on six seeds (about 800
    cells each)."""
    model, refs = reference
    # imu_kinematic_* is left out: the synthetic flights are level while their speed ramps at
    # 15 s and 25 s, which no thrust along -z can do, so that channel rightly flags those ramps
    channels = [c for c in refs[0].channels if not c.startswith("imu_kinematic")]
    claims = spans = 0
    n = 0
    for seed in (40, 41, 42, 43, 44, 45):
        loc = localise([replay(synth_flight(seed), model, name=str(seed))], refs, channels=channels)
        claims += len(loc.claimed())
        spans += len(loc.spans)
        n += len(loc.cells)
    assert n > 500  # the control really scored many cells
    assert claims == 0
    assert spans == 0


def test_distribution_comparison_sees_extra_noise():
    a = [synth_flight(s) for s in (1, 2)]
    b = [synth_flight(s, tone=0.5, tone_span=(5.0, 30.0)) for s in (3, 4)]
    rows = compare_distributions(a, b, channels=["gyro_x", "imu_kinematic_z"])
    hover = {r["channel"]: r for r in rows if r["phase"] == "hover"}
    assert hover["imu_kinematic_z"]["ks"] > 5 * hover["gyro_x"]["ks"]
    i30 = np.argmin(abs(hover["imu_kinematic_z"]["freq"] - 30))
    assert hover["imu_kinematic_z"]["psd_b"][i30] > 100 * hover["imu_kinematic_z"]["psd_a"][i30]


def test_crazypad_cut_residual_larger(real_data):
    """CrazyPAD: the thrust model fitted on six normal flights leaves a larger airborne thrust
    residual (rms of ``specific_force_norm``) on the 1 mm cut flights, on average, than on any of
    the six held-out normal flights.

    Only what the logs support is asserted: the 2 mm case has motor columns in its three E8 files
    only, and their thrust residual is *not* larger than the normal flights' (bench/gap_localise.py
    prints both)."""
    root = real_data / "crazypad"
    if not root.is_dir():
        pytest.skip(f"CrazyPAD logs not found under {root}")
    normal = [read_flight(p) for p in sorted(glob.glob(str(root / "normal_flight" / "*.csv")))]
    cut = [read_flight(p) for p in sorted(glob.glob(str(root / "cut_propeller_M3_1mm" / "*.csv")))]
    fit, held = normal[:4] + normal[7:9], normal[4:7] + normal[9:]
    model = fit_nominal(fit, vehicle="crazyflie")

    def thrust_rms(f):
        c = replay(f, model, channels=["specific_force_norm"]).channels["specific_force_norm"]
        air = np.isin(segment_phases(f, c.t).labels, ["hover", "cruise"])
        return float(np.sqrt(np.mean(c.residual[air] ** 2)))

    held_rms = [thrust_rms(f) for f in held]
    cut_rms = [thrust_rms(f) for f in cut]
    assert np.mean(cut_rms) > max(held_rms)


def test_replay_without_attitude_uses_magnitude(reference):
    """A log without a full attitude (as CrazyPAD's) gets the magnitude channel, not the axes."""
    model, _ = reference
    f = synth_flight(9)
    m = f["mocap"]
    no_q = Stream(
        "mocap",
        m.t,
        {"position": m["position"], "velocity": m["velocity"]},
        {"position": "m", "velocity": "m/s"},
    )
    f2 = Flight([f["imu"], f["esc"], no_q], {"source": "synthetic, no attitude"})
    r = replay(f2, model)
    assert "specific_force_x" in r.skipped and "attitude" in r.skipped["specific_force_x"]
    c = r.channels["specific_force_norm"]
    res = c.residual[c.valid]
    assert abs(res.mean()) < 0.01
    assert np.sqrt(np.mean(res**2)) < 1.5 * NOISE
    # a 10 % weaker thrust model shows as a +10 % of g residual in the air
    from dataclasses import replace

    c = replay(f2, replace(model, thrust_coefficient=0.9 * model.thrust_coefficient)).channels[
        "specific_force_norm"
    ]
    hover = segment_phases(f2, c.t).labels == "hover"
    assert c.residual[hover].mean() == pytest.approx(0.1 * G, rel=0.05)


def test_localise_needs_reference():
    with pytest.raises(ValueError, match="reference"):
        localise([], [])
