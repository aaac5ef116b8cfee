"""The trims of the gap diagnosis (issue 17) where a log has no full attitude: the three trim
channels against the motor shares they are made of, each airframe's own nominal shares, and the
diagnosis comparing only the channels its reference flights carry."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import crazypad_like, fly_crazyflie

from eval.gap import channels_rot as cr
from eval.gap.diagnose import _reference_channels_only
from eval.gap.phases import motor_input
from eval.gap.replay import ReplayResult, fit_nominal, nominal_shares, replay
from flightlog import Flight
from flightlog.stream import Stream


@pytest.fixture(scope="module")
def bare():
    """A simulated Crazyflie flight as CrazyPAD logs it (no attitude, no IMU)."""
    from sim.dataset import GenerateConfig, fly_one

    g = GenerateConfig(
        flights=1, duration=5.0, seed=2, plan="manual", arena=(6.0, 6.0, 3.0), vehicle_preset="crazyflie"
    )
    f = crazypad_like(fly_one(g, 0))
    return Flight(list(f.streams.values()), {**f.metadata, "vehicle_preset": "crazyflie"})


def _with(flight: Flight, airframe: str, gain=(1.0, 1.0, 1.0, 1.0)) -> Flight:
    """``flight`` named as ``airframe``, its motor commands scaled per column by ``gain``."""
    esc = flight["esc"]
    fields = {**esc.fields, "command": np.asarray(esc.fields["command"]) * np.asarray(gain)}
    streams = [Stream("esc", esc.t, fields, esc.specs)] + [s for n, s in flight.streams.items() if n != "esc"]
    return Flight(streams, {**flight.metadata, "airframe": airframe})


def test_trim_channels_are_the_share_moment_patterns(bare):
    """trim_roll/pitch/yaw are the shares' left-right, front-rear and spin differences in the
    simulator's rotor order (an X quad: two shares less two), measured and nominal alike."""
    g = cr.rotor_geometry("crazyflie")
    c = cr.trim_patterns(g)
    assert np.allclose(np.abs(c), 1.0) and np.allclose(c.sum(axis=1), 0.0)
    # roll: the left rotors (FRD y < 0) count positive; pitch: the front ones; yaw: the spin
    assert np.array_equal(np.sign(c[0]), np.sign(-g.positions[:, 1]))
    assert np.array_equal(np.sign(c[1]), np.sign(g.positions[:, 0]))
    assert np.array_equal(c[2], g.spin)
    model = fit_nominal([bare], vehicle="crazyflie")
    res = replay(bare, model, list(cr.TRIM_CHANNELS))
    assert set(res.channels) == set(cr.TRIM_CHANNELS), res.skipped
    _, t, u = motor_input(bare)
    on = u.sum(axis=1) > 0
    s = u[on] / u[on].sum(axis=1, keepdims=True)
    cols = cr.rotor_columns(bare, g)
    for i, name in enumerate(cr.TRIM_CHANNELS):
        ch = res.channels[name]
        v = ch.valid
        assert v.sum() > 1000
        assert np.allclose(ch.measured[v], np.interp(ch.t[v], t[on], s[:, cols] @ c[i]))
        assert np.allclose(ch.predicted, np.asarray(model.motor_share)[cols] @ c[i])
    # a flight with the attitude and gyro replays the moments instead
    from sim.dataset import GenerateConfig, fly_one

    full = fly_one(
        GenerateConfig(flights=1, duration=3.0, seed=2, plan="manual", vehicle_preset="crazyflie"), 0
    )
    assert "trim_yaw" in replay(full, model, ["trim_yaw"]).skipped


def test_each_airframe_takes_its_own_nominal_shares(bare):
    """Two airframes whose sound trims differ (here: one motor column commanded 4 % higher): each
    gets its own mean shares, its flights' share residuals are then centred, and a flight of an
    airframe the fit did not see takes the pooled shares; one airframe alone keeps the pooled."""
    a, b = _with(bare, "E8"), _with(bare, "E9", (1.04, 1.0, 1.0, 1.0))
    model = fit_nominal([a, b], vehicle="crazyflie")
    assert set(model.motor_share_by_airframe) == {"E8", "E9"}
    sa, sb = model.motor_share_by_airframe["E8"], model.motor_share_by_airframe["E9"]
    assert sb[0] > sa[0] + 0.005 and np.allclose(np.add(sa, sb) / 2, model.motor_share)
    assert nominal_shares(b, model) == sb and nominal_shares(_with(bare, "EA"), model) == model.motor_share
    for f in (a, b):
        ch = replay(f, model, ["motor_share_m1"]).channels["motor_share_m1"]
        assert abs(np.mean(ch.residual[ch.valid])) < 1e-3
    pooled = fit_nominal([a, _with(bare, "E8", (1.04, 1.0, 1.0, 1.0))], vehicle="crazyflie")
    assert pooled.motor_share_by_airframe == {}


def test_channels_no_reference_flight_carries_are_not_compared():
    """With reference flights, a channel only the diagnosed flights replay (e.g. the moments of a
    log whose gyro the references lack) is dropped from them, with the reason in ``skipped``."""
    f = Flight([], {})
    ref = [ReplayResult("ref", f, {"trim_yaw": object()}, {})]
    fit = [ReplayResult("a", f, {"trim_yaw": object(), "moment_z": object()}, {})]
    ho = [ReplayResult("b", f, {"trim_yaw": object(), "moment_x": object()}, {"gyro_x": "no gyro"})]
    fit2, ho2, dropped = _reference_channels_only(fit, ho, ref)
    assert dropped == ["moment_x", "moment_z"]
    assert set(fit2[0].channels) == {"trim_yaw"} and set(ho2[0].channels) == {"trim_yaw"}
    assert "reference" in ho2[0].skipped["moment_x"] and ho2[0].skipped["gyro_x"] == "no gyro"
    same = _reference_channels_only(fit2, ho2, ref)
    assert same[2] == [] and same[0] is fit2


def _as_crazypad(f: Flight) -> Flight:
    return Flight(list(crazypad_like(f).streams.values()), {**f.metadata, "vehicle_preset": "crazyflie"})


@pytest.mark.parametrize("bare", [True, False], ids=["trims", "moments"])
def test_a_rotor_and_its_same_spin_partner_are_confounded_by_a_com_offset(bare):
    """A thrust loss on simulator rotor 1 is claimed on rotor 1; its diagonal partner of the same
    spin (rotor 0) with a CoM offset along their diagonal makes the same force, yaw and, in gentle
    flight, the same roll and pitch: fitted together with com_offset, rotor 0 explains as much,
    and the claim lists it as not told apart (on the trims and on the moments alike). The rotors
    of the other spin are not listed: their yaw differs."""
    from eval.gap.attribute import JOINT_TIE, attribute
    from eval.gap.candidates import CANDIDATES

    cut = CANDIDATES["rotor_thrust_loss"].sim_config({"thrust_loss": 0.15}, 1)
    noms = [fly_crazyflie(seed=s) for s in (11, 12, 13)]
    cuts = [fly_crazyflie(cut, seed=s) for s in (21, 22, 23, 24)]
    if bare:
        noms, cuts = ([_as_crazypad(f) for f in fl] for fl in (noms, cuts))
    model = fit_nominal(noms, vehicle="crazyflie")
    res = [[replay(f, model) for f in fl] for fl in (noms, cuts[:2], cuts[2:])]
    at = attribute(
        res[1], res[2], model, reference=res[0], candidates=["rotor_thrust_loss", "com_offset"], n_boot=0
    )
    c = at.claims[0]
    assert c.effect == "rotor_thrust_loss" and c.rotor_index == 1
    assert c.params["thrust_loss"] == pytest.approx(0.15, rel=0.15)
    assert set(c.rotor_decided_by) <= {"trim_roll", "trim_pitch", "moment_x", "moment_y"}
    conf = {x["rotor"]: x for x in c.rotor_confounded}
    assert set(conf) == {"m1"} and conf["m1"]["with"] == "com_offset" and conf["m1"]["ratio"] >= JOINT_TIE
    assert "rotor_confounded" in c.to_summary(extra=True) and "rotor_confounded" not in c.to_summary()


def test_thrust_norm_from_a_controller_log_accelerometer():
    """A log with only the mocap position and the controller's body-z accelerometer (CrazyPAD's
    controller files) measures |f| from that accelerometer, not from the position's second
    derivative; with a mocap velocity the velocity's derivative is taken, as before."""
    from eval.gap.replay import measured_specific_force_norm

    t = np.arange(0.0, 2.0, 0.01)
    pos = np.stack([np.sin(t), 0 * t, -1.0 + 0 * t], axis=1)
    acc_z = -9.81 - 0.5 * np.cos(3 * t)
    mocap = Stream("mocap", t, {"position": pos}, {"position": "m"})
    ctrl = Stream("controller", t, {"accel_z": acc_z}, {"accel_z": "m/s^2"})
    tt, f = measured_specific_force_norm(Flight([mocap, ctrl], {}))
    assert np.allclose(tt, t) and np.allclose(f, np.abs(acc_z))
    vel = Stream(
        "mocap",
        t,
        {"position": pos, "velocity": np.gradient(pos, t, axis=0)},
        {"position": "m", "velocity": "m/s"},
    )
    _, f2 = measured_specific_force_norm(Flight([vel, ctrl], {}))
    assert not np.allclose(f2, np.abs(acc_z)) and abs(np.median(f2) - 9.81) < 0.2
