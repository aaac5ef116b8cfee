"""The motor chain of the ``rotor_thrust_loss`` candidate (issue 17): the per-input losses of a
cut propeller and the thrust's exponent in the input, against the simulator's DC-motor steady
state; the Crazyflie preset's loss recovered from the norm and trims of a simulated
CrazyPAD-like log (where the quadratic-law signature came back 1.7-1.9 times too large); the
Crazyflie reader's command law (the firmware's battery compensation, checked on the PWM) and
airframe; and on the real CrazyPAD logs (skipped without them) both recorded on every motor file."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import crazypad_like, fly_crazyflie

from eval.gap.candidates import CANDIDATES
from eval.gap.candidates import rotor_thrust_loss as rtl
from eval.gap.replay import fit_nominal, replay
from flightlog import Flight
from sim.effects.motor import commanded_speed
from sim.effects.rotor import static_coefficients
from sim.vehicle import load_vehicle

LAW = {"law": "thrust_linear", "thrust_full_scale": 60.0, "voltage_of_thrust": [-0.0006239, 0.088, 0.0]}


class _Model:
    """The two fields of a nominal model that the motor chain reads."""

    def __init__(self, vehicle: str, input: str = "esc.command"):
        self.vehicle, self.input = vehicle, input


def _rotor_constants(name: str):
    v = load_vehicle(name)
    ct, cq = static_coefficients(v.rotor)
    d = 2.0 * v.rotor.radius
    return v, ct * v.rho * d**4 / (2 * np.pi) ** 2, cq * v.rho * d**5 / (2 * np.pi) ** 2


@pytest.mark.parametrize("name, command, volts", [("crazyflie", 0.62, 3.7), ("paper", 0.45, 15.0)])
def test_per_input_losses_and_exponent_follow_the_motor_steady_state(name, command, volts):
    """At a fixed command the damaged rotor (thrust x (1 - f), torque x (1 - 4/3 f) at a speed)
    settles where the DC motor's steady state puts it: exact_losses gives that thrust and torque
    per command, and motor_chain's p the thrust's d ln T / d ln c of the same motor."""
    v, kt, kq = _rotor_constants(name)
    w0 = float(commanded_speed(command, volts, v.motor, kq))
    t0 = kt * w0**2
    flight = Flight([], {})
    sig, p = rtl.motor_chain(flight, _Model(name), np.array([t0]), np.array([command]))
    w1 = float(commanded_speed(command * 1.0001, volts, v.motor, kq))
    assert p[0] == pytest.approx(2.0 * np.log(w1 / w0) / np.log(1.0001), rel=1e-3)
    for f in (0.06, 0.2):
        fq = 4.0 / 3.0 * f
        w = float(commanded_speed(command, volts, v.motor, kq * (1.0 - fq)))
        pt, pq = rtl.exact_losses(sig, f)
        assert pt[0] == pytest.approx(1.0 - (1.0 - f) * (w / w0) ** 2, abs=1e-6)
        assert pq[0] == pytest.approx(1.0 - (1.0 - fq) * (w / w0) ** 2, abs=1e-6)
    # the cut rotor always loses more torque than thrust per command, by f_Q - f times the speed-up
    assert pq[0] - pt[0] > 0.0
    if name == "crazyflie":  # the preset's coreless motor speeds up enough to keep the thrust
        assert sig[0] > 0.3 and p[0] < 1.4 and pt[0] < 0.0
    else:
        assert sig[0] < 0.1 and p[0] == pytest.approx(2.0, abs=0.1)


def test_motor_chain_of_rotor_speed_and_declared_law():
    """The input esc.rpm: no speed-up, p = 2. A declared thrust-linear command (the Crazyflie
    firmware's battery compensation): p = 1 for esc.command, p = d ln T / d ln V of the curve for
    esc.pwm, and sigma the DC motor's for that exponent."""
    thr, u = np.array([0.07, 0.08]), np.array([0.55, 0.65])
    sig, p = rtl.motor_chain(Flight([], {}), _Model("crazyflie", "esc.rpm"), thr, u)
    assert np.all(sig == 0.0) and np.all(p == 2.0)
    law_flight = Flight([], {"esc_command_law": LAW})
    sig, p = rtl.motor_chain(law_flight, _Model("crazyflie"), thr, u)
    assert np.all(p == 1.0)
    a2, a1, _ = LAW["voltage_of_thrust"]
    t_g = 60.0 * u
    volts = a2 * t_g**2 + a1 * t_g
    q = volts / (t_g * (2 * a2 * t_g + a1))
    t2 = 60.0 * u * 1.0001
    q_num = np.log(1.0001) / np.log((a2 * t2**2 + a1 * t2) / volts)
    assert q == pytest.approx(q_num, rel=1e-3)
    sig_pwm, p_pwm = rtl.motor_chain(law_flight, _Model("crazyflie", "esc.pwm"), thr, u)
    assert p_pwm == pytest.approx(q) and sig_pwm == pytest.approx(sig)
    m = load_vehicle("crazyflie").motor
    # the DC motor's q = 2 (1 - sigma) V / (V - R I0) gives the curve's exponent back
    assert 2.0 * (1.0 - sig) * volts / (volts - m.winding_resistance * m.no_load_current) == pytest.approx(q)
    assert np.all((sig > 0.15) & (sig < 0.35))


def _fit(res, model, sigma, rotor):
    """Weighted least-squares loss of the (linear) candidate on the norm and trims, and its
    gain (the drop of the weighted residual energy)."""
    cand = CANDIDATES["rotor_thrust_loss"]
    num = den = ssr = 0.0
    for c in rtl.NORM_CHANNELS:
        ch = res.channels[c]
        d = cand.delta(res.flight, model, ch.t, {"thrust_loss": 1.0}, rotor)[c][ch.valid] / sigma[c]
        y = ch.residual[ch.valid] / sigma[c]
        num, den, ssr = num + d @ y, den + d @ d, ssr + y @ y
    f = float(np.clip(num / den, 0.0, 0.6))
    return f, 2 * f * num - f * f * den


def test_crazyflie_preset_loss_recovered_from_norm_and_trims():
    """A simulated Crazyflie (the preset's coreless motor, esc_mapping on) with a cut rotor, seen
    as CrazyPAD sees it: the loss fitted on specific_force_norm and the trims comes back
    within 15 % and on the right rotor (the quadratic-law signature without the motor chain gave
    1.85 times the loss)."""
    f_true, rotor = 0.12, 1
    nominal = crazypad_like(fly_crazyflie())
    model = fit_nominal([nominal], vehicle="crazyflie")
    assert model.input == "esc.command"
    chans = list(rtl.NORM_CHANNELS)
    ref = replay(nominal, model, chans)
    sigma = {c: float(ch.residual[ch.valid].std()) for c, ch in ref.channels.items()}
    cut = crazypad_like(
        fly_crazyflie(CANDIDATES["rotor_thrust_loss"].sim_config({"thrust_loss": f_true}, rotor))
    )
    assert rtl.signature(cut) == "norm"
    res = replay(cut, model, chans)
    fits = [_fit(res, model, sigma, k) for k in range(4)]
    best = int(np.argmax([g for _, g in fits]))
    assert best == rotor, fits
    assert fits[rotor][0] == pytest.approx(f_true, rel=0.15), fits


def _write_log(path, command, pwm, vbat):
    n = len(vbat)
    t = np.arange(n) * 10.0
    cols = ["timestamp"] + [f"motor.m{i}" for i in range(1, 5)] + [f"pwm.m{i}_pwm" for i in range(1, 5)]
    cols += ["pm.vbatMV"]
    rows = np.column_stack([t, np.round(command * 65535), np.round(pwm * 65535), vbat * 1000.0])
    path.write_text(",".join(cols) + "\n" + "\n".join(",".join(f"{x:g}" for x in r) for r in rows) + "\n")


def test_crazyflie_reader_records_the_command_law_and_the_airframe(tmp_path):
    """A log whose PWM is the firmware's compensation of its commands gets the thrust-linear law;
    one whose PWM is not (raw duty = command) gets none; CrazyPAD's E8/E9 file prefix is the
    airframe, other names none."""
    from flightlog.crazyflie import read_crazyflie

    rng = np.random.default_rng(0)
    n = 200
    command = np.clip(0.62 + 0.05 * rng.standard_normal((n, 4)), 0.0, 1.0)
    vbat = np.linspace(3.9, 3.5, n)
    a2, a1, a0 = LAW["voltage_of_thrust"]
    t_g = 60.0 * command
    pwm = np.clip((a2 * t_g**2 + a1 * t_g + a0) / vbat[:, None], 0.0, 1.0)
    good = tmp_path / "E9_log03.csv"
    _write_log(good, command, pwm, vbat)
    md = read_crazyflie(good).metadata
    assert md["esc_command_law"]["law"] == "thrust_linear"
    assert md["esc_command_law"]["median_error"] < 1e-3
    assert md["airframe"] == "E9"
    raw = tmp_path / "log15.csv"
    _write_log(raw, command, command, vbat)
    md = read_crazyflie(raw).metadata
    assert "esc_command_law" not in md and md["airframe"] is None


def test_crazypad_motor_files_carry_the_law_and_two_airframes(real_data):
    """Every CrazyPAD file with motor, PWM and battery columns follows the firmware's compensation
    curve (the law is recorded), and the files come from the two airframes E8 and E9."""
    from flightlog.readers import read_flight

    root = real_data / "crazypad"
    files = sorted(root.glob("*/*.csv"))
    if not files:
        pytest.skip(f"CrazyPAD logs not found under {root}")
    units = set()
    n_law = 0
    for f in files:
        md = read_flight(f).metadata
        units.add(md["airframe"])
        if "motor.m1" in md["columns_used"] and "pwm.m1_pwm" in md["columns_used"]:
            assert md["esc_command_law"]["median_error"] < 1e-3, f
            n_law += 1
    assert units == {"E8", "E9"} and n_law >= 21
