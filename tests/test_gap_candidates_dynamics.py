"""The rigid-body candidates of the gap diagnosis (issue 17) and the moment channels they need.

One short simulated flight per effect, flown through the ``aio generate --config`` path
(``sim.dataset.fly_one`` with the candidate's ``sim_config``), replayed against a nominal model
calibrated on a nominal flight of the same vehicle (the same seed: the same IMU unit, as "the same
vehicle before the damage"); theta is fitted by least squares of the candidate's delta to the
residual (each channel weighted by its residual std on the nominal flight) and must come back
within 15 %, on the right rotor; a CoM offset and a weaker rotor are told apart by the moment and
force channels. Without the attitude and the IMU (a CrazyPAD-like log) ``rotor_thrust_loss``
falls back on the thrust norm and the trims and must still give the loss within 15 % and the
rotor; the first-order share signature is checked against the exact trim; the rotor order follows
the log's labels; and on the real CrazyPAD logs (skipped without them) the cut rotor m3 fits."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import crazypad_like
from scipy import optimize

from eval.gap import channels_rot as cr
from eval.gap.candidates import CANDIDATES
from eval.gap.replay import CHANNELS, fit_nominal, replay
from sim.dataset import GenerateConfig, fly_one

SEED = 1
TRUE = {
    "rotor_thrust_loss": ({"thrust_loss": 0.15}, 2),
    "com_offset": ({"offset_x": 0.010, "offset_y": -0.008}, None),
    "added_mass": ({"mass": 0.10}, None),
}


def _fly(cfg: dict | None = None, seed: int = SEED):
    cfg = cfg or {}
    g = GenerateConfig(
        flights=1,
        duration=4.0,
        seed=seed,
        plan="manual",
        effects=cfg.get("effects", ""),
        vehicle=cfg.get("vehicle", {}),
        arena=(6.0, 6.0, 3.0),
    )
    return fly_one(g, 0)


@pytest.fixture(scope="module")
def nominal():
    flight = _fly()
    model = fit_nominal([flight], vehicle="paper", input="esc.rpm")
    ref = replay(flight, model)
    sigma = {c: float(ch.residual[ch.valid].std()) for c, ch in ref.channels.items()}
    return flight, model, ref, sigma


@pytest.fixture(scope="module")
def effect_flights():
    out = {}
    for name, (theta, rotor) in TRUE.items():
        out[name] = _fly(CANDIDATES[name].sim_config(theta, rotor))
    return out


def _stack(cand, res, model, theta, rotor, sigma):
    """Weighted residual minus delta over the candidate's channels (valid samples) that its delta
    gives on this flight (a candidate with two signatures gives one of them per flight)."""
    parts = []
    for c in cand.channels:
        if c not in res.channels:
            continue
        ch = res.channels[c]
        d = cand.delta(res.flight, model, ch.t, theta, rotor).get(c)
        if d is None:
            continue
        parts.append(((ch.residual - d)[ch.valid]) / sigma[c])
    return np.concatenate(parts)


def fit(cand, res, model, sigma, rotor=None):
    """Least-squares theta of ``cand`` on one replayed flight and the cost reduction."""
    names = cand.param_names()
    zero = cand.theta([0.0] * len(names))
    y = _stack(cand, res, model, zero, rotor, sigma)
    if cand.linear:  # the residual minus delta is affine in theta: one solve
        cols = [y - _stack(cand, res, model, {**zero, n: 1.0}, rotor, sigma) for n in names]
        lo, hi = cand.bounds()
        x = optimize.lsq_linear(np.stack(cols, axis=1), y, bounds=(lo, hi)).x
    else:
        lo, hi = cand.bounds()
        x0 = np.clip([p.initial for p in cand.params], lo + 1e-9, hi - 1e-9)
        x = optimize.least_squares(
            lambda v: _stack(cand, res, model, cand.theta(v), rotor, sigma), x0, bounds=(lo, hi)
        ).x
    r = _stack(cand, res, model, cand.theta(x), rotor, sigma)
    return cand.theta(x), float(np.sum(y * y) - np.sum(r * r))


def test_moment_channels_against_the_simulator_truth(nominal, effect_flights):
    flight, model, ref, sigma = nominal
    g = cr.rotor_geometry("paper")
    # the torque/thrust ratio of the preset's rotor model is the truth's Q / T in flight
    tr = flight["truth"]
    air = ~np.asarray(tr["on_ground"]).astype(bool)
    q_over_t = np.asarray(tr["rotor_torque"])[air] / np.asarray(tr["rotor_thrust"])[air]
    assert np.median(q_over_t) == pytest.approx(g.torque_ratio, rel=0.01)
    for fl in (flight, effect_flights["com_offset"]):
        tm, mm = cr.measured_moment(fl, "paper")
        tr = fl["truth"]
        w, al = np.asarray(tr["angular_velocity"]), np.asarray(tr["angular_acceleration"])
        truth_m = cr.savgol(tr.t, g.inertia * al + np.cross(w, g.inertia * w))
        on_t = np.stack([np.interp(tm, tr.t, truth_m[:, j]) for j in range(3)], axis=1)
        valid = (
            ref.channels["moment_x"].valid
            if fl is flight
            else replay(fl, model, ["moment_x"]).channels["moment_x"].valid
        )
        err = np.sqrt(np.mean((mm - on_t)[valid] ** 2, axis=0))
        spread = np.sqrt(np.mean(on_t[valid] ** 2, axis=0))
        assert np.all(err < 0.8 * spread), (err, spread)  # the gyro derivative follows I dw/dt + w x Iw
        # the predicted moment follows the truth's rotor thrusts and torques (with J dOmega/dt)
        thr, tq, om = (np.asarray(tr[k]) for k in ("rotor_thrust", "rotor_torque", "rotor_speed"))
        dom = np.gradient(om, tr.t, axis=0)
        rot = np.stack(
            [
                -(thr * g.positions[:, 1]).sum(1),
                (thr * g.positions[:, 0]).sum(1),
                (g.spin * (tq + g.rotor_inertia * dom)).sum(1),
            ],
            axis=1,
        )
        rot = cr.savgol(tr.t, rot)
        rot_t = np.stack([np.interp(tm, tr.t, rot[:, j]) for j in range(3)], axis=1)
        pm = cr.predicted_moment(fl, model, tm)
        if fl is flight:
            # roll/pitch within 0.3 of the moment's own spread; yaw within 0.8 (the torque ratio
            # is the static one, the BEMT's Q / T moves with the inflow; rpm noise in J dOmega/dt)
            pe = np.sqrt(np.mean((pm - rot_t)[valid] ** 2, axis=0))
            assert np.all(pe < np.array([0.3, 0.3, 0.8]) * spread), (pe, spread)
    # nominal: residual mean small against its noise; with a 1 cm CoM offset: large on moment_y
    for c in ("moment_x", "moment_y", "moment_z"):
        r = ref.channels[c].residual[ref.channels[c].valid]
        assert abs(r.mean()) < 0.1 * r.std(), c
    com = replay(effect_flights["com_offset"], model, ["moment_x", "moment_y", "moment_z"])
    ry = com.channels["moment_y"].residual[com.channels["moment_y"].valid]
    total = cr.rotor_thrusts(flight, model, com.channels["moment_y"].t).sum(1)[com.channels["moment_y"].valid]
    # the residual is the offset's moment -d_x T (module docstring of com_offset)
    assert ry.mean() == pytest.approx(-0.010 * total.mean(), rel=0.1)
    assert abs(ry.mean()) > 20 * sigma["moment_y"]


def test_moment_channels_are_registered_and_skip_without_a_preset(nominal):
    flight, model, ref, _ = nominal
    assert {"moment_x", "moment_y", "moment_z"} <= set(CHANNELS)
    assert {"moment_x", "moment_y", "moment_z"} <= set(ref.channels)
    bare = type(flight)({k: flight[k] for k in ("imu", "esc")}, metadata={})
    assert "vehicle preset unknown" in replay(bare, model, ["moment_x"]).skipped["moment_x"]


@pytest.mark.parametrize("name", list(TRUE))
def test_candidate_fit_recovers_theta_and_rotor(name, nominal, effect_flights):
    _, model, _, sigma = nominal
    theta, rotor = TRUE[name]
    cand = CANDIDATES[name]
    res = replay(effect_flights[name], model, list(cand.channels))
    if cand.per_rotor:
        fits = [fit(cand, res, model, sigma, k) for k in range(4)]
        best = int(np.argmax([gain for _, gain in fits]))
        assert best == rotor, [f[0] for f in fits]
        got = fits[best][0]
    else:
        got = fit(cand, res, model, sigma)[0]
    for k, v in theta.items():
        assert got[k] == pytest.approx(v, rel=0.15), (name, got)
    print(name, "true", theta, "rotor", rotor, "fitted", got)


def test_com_offset_and_rotor_loss_told_apart_by_moment_z_and_force(nominal, effect_flights):
    _, model, _, sigma = nominal
    chans = ["specific_force_z", "moment_x", "moment_y", "moment_z"]
    loss, com = CANDIDATES["rotor_thrust_loss"], CANDIDATES["com_offset"]
    for flown, right, wrong in (("rotor_thrust_loss", loss, com), ("com_offset", com, loss)):
        res = replay(effect_flights[flown], model, chans)

        def sse_after(cand, rotor=None, res=res):
            th, _ = fit(cand, res, model, sigma, rotor)
            per = {}
            for c in chans:
                ch = res.channels[c]
                d = cand.delta(res.flight, model, ch.t, th, rotor).get(c, 0.0)
                per[c] = float(np.sum((((ch.residual - d)[ch.valid]) / sigma[c]) ** 2))
            return per

        r_right = sse_after(right, 2 if right is loss else None)
        r_wrong = min(
            (sse_after(wrong, k) for k in (range(4) if wrong.per_rotor else [None])),
            key=lambda p: sum(p.values()),
        )
        assert sum(r_right.values()) < 0.5 * sum(r_wrong.values())
        # the channels that decide: force z and yaw moment, where the CoM offset has no signature
        decide = max(("specific_force_z", "moment_z"), key=lambda c: r_wrong[c] - r_right[c])
        assert r_wrong[decide] > 2 * r_right[decide], (flown, r_right, r_wrong)


# ------------------------------------------------------------------ rotor imbalance
IMBALANCE = (7e-6, 1)  # kg m on rotor 1 (rear-left, counter-clockwise): its diagonal partner
# rotor 0 turns the same way at nearly the same speed, the hard case for telling the rotor


@pytest.fixture(scope="module")
def imbalance_flight():
    u, rotor = IMBALANCE
    return _fly(CANDIDATES["rotor_imbalance"].sim_config({"unbalance": u}, rotor))


def test_rotor_lines_follow_the_truth_and_stay_balanced_when_nominal(nominal, imbalance_flight):
    flight, _, ref, sigma = nominal
    lines = cr.LINE_CHANNELS + cr.CROSS_CHANNELS
    # nominal: the IMU model's own rotor lines are not circular, the statistics scatter about 0
    for c in lines:
        r = ref.channels[c].residual[ref.channels[c].valid]
        assert len(r) >= 10 and abs(r.mean()) < 3 * r.std(), c
    # the accelerometer's response to the rotating force, with the lever arm to the IMU site,
    # against the simulator's truth (acceleration and angular acceleration at the site)
    u, k = IMBALANCE
    tr = imbalance_flight["truth"]
    sel = ~np.asarray(tr["on_ground"]).astype(bool) & (tr.t > 5.0)
    om = np.asarray(tr["rotor_speed"])[:, k]
    psi = np.cumsum(om) * np.median(np.diff(tr.t))
    from flightlog.frames import rotate_to_body

    site = cr.imu_site(imbalance_flight, "paper")
    a = rotate_to_body(np.asarray(tr["q"]), np.asarray(tr["acceleration"]))
    a = a + np.cross(np.asarray(tr["angular_acceleration"]), site)
    c = (a[:, 0] + 1j * a[:, 1])[sel]
    rot = np.exp(1j * cr.rotor_geometry("paper").spin[k] * psi[sel])
    stat = abs(np.mean(c * rot)) ** 2 - abs(np.mean(np.conj(c) * rot)) ** 2
    a2, b2 = cr.line_response(imbalance_flight, "paper", k)
    assert stat / np.mean(u * om[sel] ** 2) ** 2 == pytest.approx(a2 - b2, rel=0.05)
    # the IMU chain keeps a small part of a 177 Hz line (30 Hz second-order low-pass)
    g = cr.imu_line_gain(imbalance_flight, np.array([177.0, 30.0]))
    assert 0.01 < g[0] < 0.03 and g[1] == pytest.approx(0.707 * np.sinc(30 / 400), rel=0.05)


def test_rotor_imbalance_fit_recovers_unbalance_and_rotor(nominal, imbalance_flight):
    _, model, _, sigma = nominal
    u, rotor = IMBALANCE
    cand = CANDIDATES["rotor_imbalance"]
    res = replay(imbalance_flight, model, list(cand.channels))
    fits = [fit(cand, res, model, sigma, k) for k in range(4)]
    best = int(np.argmax([gain for _, gain in fits]))
    assert best == rotor, [f[0] for f in fits]
    assert fits[best][0]["unbalance"] == pytest.approx(u, rel=0.15)
    print("rotor_imbalance true", u, "rotor", rotor, "fitted", fits[best][0], "others", [f[0] for f in fits])
    cfg = cand.sim_config({"unbalance": u}, rotor)
    assert cfg == {
        "effects": "+rotor_imbalance",
        "vehicle": {"rotor_imbalance": {"unbalance": [0.0, u, 0.0, 0.0], "phase": [0.0] * 4}},
    }


# ------------------------------------------------------------------ no full attitude (CrazyPAD-like)
def test_rotor_loss_norm_and_share_signature_without_attitude(nominal, effect_flights):
    """With the attitude and the IMU removed the candidate falls back on ``specific_force_norm``
    and the motor shares (the controller's trim, with the yaw balance of the cut rotor's larger
    torque loss, and the motor speeding up under the lighter load): the fit on those channels
    alone gives the loss back within 15 % and names the right rotor."""
    from eval.gap.candidates import rotor_thrust_loss as rtl

    flight, _, _, _ = nominal
    theta, rotor = TRUE["rotor_thrust_loss"]
    cand = CANDIDATES["rotor_thrust_loss"]
    bare_nom = crazypad_like(flight)
    bare = crazypad_like(effect_flights["rotor_thrust_loss"])
    assert cand.needs(bare) is None and rtl.signature(bare) == "norm"
    assert rtl.signature(flight) == "force"
    model = fit_nominal([bare_nom], vehicle="paper")  # input: esc.command, as CrazyPAD's
    assert model.input == "esc.command"
    chans = list(rtl.NORM_CHANNELS)
    every = replay(bare_nom, model)
    assert {"specific_force_z", "moment_x"} <= set(every.skipped)  # no attitude, no gyro
    assert set(chans) <= set(every.channels), every.skipped
    # with the attitude and the gyro the moments carry the trim: no trims there
    assert "trim_yaw" in replay(flight, model, ["trim_yaw"]).skipped
    ref = replay(bare_nom, model, chans)
    sigma = {c: float(ch.residual[ch.valid].std()) for c, ch in ref.channels.items()}
    res = replay(bare, model, chans)
    only = type(cand)(**{**cand.__dict__, "channels": tuple(chans)})
    fits = [fit(only, res, model, sigma, k) for k in range(4)]
    best = int(np.argmax([gain for _, gain in fits]))
    assert best == rotor, [f[0] for f in fits]
    assert fits[best][0]["thrust_loss"] == pytest.approx(theta["thrust_loss"], rel=0.15), fits
    # the shares alone (no force) name the rotor too: the cut rotor's share rises
    shares = type(cand)(**{**cand.__dict__, "channels": rtl.SHARE_CHANNELS})
    gains = [fit(shares, res, model, sigma, k)[1] for k in range(4)]
    assert int(np.argmax(gains)) == rotor, gains
    print("norm/share signature: true", theta, "rotor", rotor, "fitted", [f[0] for f in fits])


def test_com_offset_and_rotor_loss_on_the_trims_told_apart_by_the_yaw_trim(nominal, effect_flights):
    """Without the attitude and the IMU a CoM offset moves the roll and pitch trims only
    (signature B of com_offset): fitted on the trims it comes back within 20 %; on the cut-rotor
    flight it leaves the yaw trim unexplained, which the rotor loss explains, and on the offset
    flight the rotor loss (any rotor) explains less than the offset does."""
    flight, _, _, _ = nominal
    bare_nom = crazypad_like(flight)
    model = fit_nominal([bare_nom], vehicle="paper")
    chans = list(cr.TRIM_CHANNELS)
    ref = replay(bare_nom, model, chans)
    sigma = {c: float(ch.residual[ch.valid].std()) for c, ch in ref.channels.items()}
    com, loss = CANDIDATES["com_offset"], CANDIDATES["rotor_thrust_loss"]
    trims = {
        n: type(c)(**{**c.__dict__, "channels": tuple(chans)}) for n, c in (("com", com), ("loss", loss))
    }
    bare_com = crazypad_like(effect_flights["com_offset"])
    assert com.needs(bare_com) is None
    res = replay(bare_com, model, chans)
    got, gain_com = fit(trims["com"], res, model, sigma)
    theta, _ = TRUE["com_offset"]
    for k, v in theta.items():
        assert got[k] == pytest.approx(v, rel=0.2), got
    # the offset leaves the yaw trim alone to first order (in flight the shares are unequal: 9 %)
    d = com.delta(bare_com, model, res.channels["trim_yaw"].t, got, None)
    rms = {c: float(np.sqrt(np.mean(d[c] ** 2))) for c in chans}
    assert rms["trim_yaw"] < 0.15 * rms["trim_pitch"] and rms["trim_pitch"] > 1e-3, rms
    assert max(fit(trims["loss"], res, model, sigma, k)[1] for k in range(4)) < 0.5 * gain_com
    # the cut rotor: its yaw trim is what the offset cannot explain
    res = replay(crazypad_like(effect_flights["rotor_thrust_loss"]), model, chans)
    _, rotor = TRUE["rotor_thrust_loss"]
    th_l, gain_l = fit(trims["loss"], res, model, sigma, rotor)
    th_c, gain_c = fit(trims["com"], res, model, sigma)
    assert gain_c < 0.5 * gain_l, (gain_c, gain_l)
    yaw = res.channels["trim_yaw"]
    left = {
        n: float(
            np.sum(((yaw.residual - c.delta(res.flight, model, yaw.t, th, r)["trim_yaw"])[yaw.valid]) ** 2)
        )
        for n, c, th, r in (("loss", loss, th_l, rotor), ("com", com, th_c, None))
    }
    assert left["com"] > 2 * left["loss"], left


def test_share_signature_against_the_exact_trim():
    """The first-order share change of the docstring against the exact quasi-static trim (the
    4 x 4 load balance solved with and without the loss, inputs ``sqrt(T / c)``) on a symmetric
    X quad with unequal shares; and the channel names follow the log's columns."""
    from eval.gap.candidates import rotor_thrust_loss as rtl

    g = cr.rotor_geometry("crazyflie")
    p, s, kappa = g.positions, g.spin, g.torque_ratio
    a0 = np.stack([np.ones(4), -p[:, 1], p[:, 0], s * kappa])
    # symmetric X: the yaw pattern is s_i s_k / 4
    for k in range(4):
        assert rtl.share_coefficients(g, k) == pytest.approx(s * s[k] / 4.0, abs=1e-12)
    t0 = np.array([0.26, 0.24, 0.27, 0.23]) ** 2  # the sound vehicle's thrusts (c = 1)
    b = a0 @ t0
    k, phi_t, phi_q = 1, 0.05, 0.09
    a_f = a0.copy()
    a_f[3, k] *= (1 - phi_q) / (1 - phi_t)
    t_f = np.linalg.solve(a_f, b)  # the damaged vehicle's thrusts for the same load
    u_f = np.sqrt(t_f * np.where(np.arange(4) == k, 1.0 / (1 - phi_t), 1.0))
    exact = u_f / u_f.sum() - np.sqrt(t0) / np.sqrt(t0).sum()
    u = u_f[None, :]
    us = u / u.sum()
    fb = (phi_q - phi_t) * rtl.share_coefficients(g, k)[None, :] * (u[:, [k]] / u) ** 2
    fb[:, k] += phi_t
    approx = (0.5 * us * (fb - np.sum(us * fb, axis=1, keepdims=True)))[0]
    # first order in the losses: within 6 % of the largest change (the exact one is larger)
    assert np.max(np.abs(approx - exact)) < 0.06 * np.max(np.abs(exact)), (approx, exact)
    assert exact[k] > 0 and abs(exact.sum()) < 1e-12


def test_rotor_columns_follow_the_log_labels():
    """A Crazyflie log's columns m1..m4 sit front-right, rear-right, rear-left, front-left: the
    simulator's rotors 0..3 (front-right, rear-left, front-left, rear-right) are its columns
    m1, m3, m4, m2, and rotor_thrusts returns them in that order."""
    from eval.gap.replay import NominalModel
    from flightlog import Flight
    from flightlog.stream import Stream

    t = np.linspace(0.0, 1.0, 11)
    u = np.tile([0.1, 0.2, 0.3, 0.4], (len(t), 1))
    esc = Stream("esc", t, {"command": u}, {"command": "1"})
    meta = {
        "motor_labels": ["m1", "m2", "m3", "m4"],
        "motor_layout": ["front-right", "rear-right", "rear-left", "front-left"],
        "vehicle_preset": "crazyflie",
    }
    f = Flight([esc], meta)
    assert cr.rotor_columns(f) == [0, 2, 3, 1]
    model = NominalModel("esc.command", 1.0, vehicle="crazyflie", mass=1.0)
    thr = cr.rotor_thrusts(f, model, t)
    assert thr[0] == pytest.approx(np.array([0.1, 0.3, 0.4, 0.2]) ** 2)
    # a PX4-ordered log (the simulator's) is left as it is
    f2 = Flight([esc], {"vehicle_preset": "crazyflie"})
    assert cr.rotor_columns(f2) == [0, 1, 2, 3]


# ------------------------------------------------------------------ CrazyPAD (real logs)
def test_crazypad_cut_rotor_fits_on_norm_and_shares(real_data):
    """CrazyPAD (reference normal_flight, diagnosed the propeller-3 cut flights): the candidate is
    fitted on every rotor through the norm/share signature, the rotors named by the log's labels
    (simulator rotor 1, rear-left, is the log's m3); the cut rotor and its diagonal partner (same
    spin) fit a loss, the two of the other spin none (their shares drop); the 2 mm cut fits a
    loss at least as large as the 1 mm cut on m3; and on each airframe the cut flights' yaw trim
    departs from its normal flights' (the cut rotor's torque lost)."""
    from eval.gap.diagnose import diagnose, read_paths

    root = real_data / "crazypad"
    if not (root / "normal_flight").is_dir():
        pytest.skip(f"CrazyPAD logs not found under {root}")
    refs, _ = read_paths([root / "normal_flight"], "--reference")
    loss = {}
    for cut in ("1mm", "2mm"):
        diag, _ = read_paths([root / f"cut_propeller_M3_{cut}"])
        d = diagnose(
            [], [], "crazyflie", flights=(diag, refs), n_boot=2, attribution_boot=2,
            candidates=["rotor_thrust_loss"],
        )  # fmt: skip
        assert d.rotors.labels == ["m1", "m3", "m4", "m2"]
        at = d.attribution
        assert "rotor_thrust_loss" not in at.skipped, at.skipped
        assert {"specific_force_norm", "trim_yaw"} <= set(at.channels)
        rows = {t["rotor"]: t for t in at.tried if t["step"] == 1}
        assert set(rows) == {"m1", "m2", "m3", "m4"}
        assert rows["m3"]["rotor_index"] == 1
        fitted = {k: r["params"]["thrust_loss"] for k, r in rows.items()}
        assert fitted["m3"] > 0.02 and fitted["m1"] > 0.02, (cut, fitted)
        assert fitted["m2"] < 1e-6 and fitted["m4"] < 1e-6, (cut, fitted)
        loss[cut] = fitted["m3"]
        print("CrazyPAD", cut, "fitted", fitted, "claims", [(c.effect, c.rotor) for c in at.claims])
        # where the gap lies: each airframe's cut flights trim yaw toward the cut rotor's spin
        # (its torque lost), beyond the spread of the same airframe's normal flights
        yaw = {"ref": {}, "cut": {}}
        for key, lfs in (("ref", d.references), ("cut", list(d.fit) + list(d.heldout))):
            for lf in lfs:
                ch = replay(lf.flight, d.calibration.model, ["trim_yaw"]).channels["trim_yaw"]
                yaw[key].setdefault(lf.flight.metadata["airframe"], []).append(ch.residual[ch.valid].mean())
        assert set(yaw["cut"]) == {"E8", "E9"}, yaw  # the 2 mm set's E9 files: commands from the mixer
        for unit, ys in yaw["cut"].items():
            r = np.asarray(yaw["ref"][unit])
            assert np.mean(ys) - r.mean() > 1.5 * r.std(ddof=1), (cut, unit, ys, r)
    assert loss["2mm"] >= loss["1mm"], loss
