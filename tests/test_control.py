"""PX4-style flight control: mixer, attitude/rate loops, position loop, land detector, state machine.

Closed-loop checks run on a small independent model in this file (:class:`RigidQuad`: a rigid body
with four rotors, thrust = k Omega^2, first-order motors, a flat floor), integrated here with
explicit Euler at 1 kHz; they do not need the MuJoCo simulator. Inner-loop checks on the real
simulator (sim/simulator.py, default configuration) are at the end; the whole-flight check on it is
in tests/test_pilots.py.
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightlog.errors import FlightLogError, ValidationError
from sim.control import (
    AttitudeControlParams,
    ControllerParams,
    FlightMode,
    HoverThrustEstimator,
    HoverThrustParams,
    LandDetector,
    LandDetectorParams,
    LoopRates,
    MixerParams,
    PositionController,
    PositionControlParams,
    PX4Controller,
    RateController,
    RateControlParams,
    RotorGeometry,
    Setpoint,
    allocation_matrix,
    attitude_control,
    command_from_thrust,
    effectiveness_matrix,
    euler_from_q,
    fit_thrust_model_factor,
    mix,
    q_from_euler,
    thrust_from_command,
    thrust_to_attitude,
    yaw_from_q,
)
from sim.control.attitude import Biquad, q_mul, rotmat_from_q

G = 9.80665
GEOM = RotorGeometry()
A_MIX = allocation_matrix(GEOM)


# ------------------------------------------------------------------------------------------ test model
class RigidQuad:
    """Rigid-body quadrotor in NED/FRD written for these tests (independent of the controller).

    Thrust T_i = k Omega_i^2 along body -z at the hub r_i; yaw reaction s_i k_Q T_i about +z FRD
    (s = +1 CCW seen from above); Omega_c = Omega_max c for c >= 0.08 (else 0) with a first-order
    lag tau; linear drag; the floor holds the landing gear (centre of mass 0.08 m above it) and
    levels the vehicle. Defaults: the paper's 0.50 kg platform (inertia of assets/quadrotor.xml,
    T_max = 5 N per rotor at full command, tau = 30 ms).
    """

    def __init__(self, t_max: float = 5.0, tau: float = 0.03, mass: float = 0.5, k_q: float = 0.016):
        self.m = mass
        self.inertia = np.diag([1.47e-3, 1.54e-3, 2.04e-3])
        self.inertia_inv = np.linalg.inv(self.inertia)
        self.w_max = 2650.0
        self.k_t = t_max / self.w_max**2
        self.tau = tau
        self.k_q = k_q
        self.r = np.array(GEOM.positions_frd, dtype=float)
        self.s = np.array(GEOM.spin, dtype=float)
        self.gear = 0.08
        self.dt = 1e-3
        self.p = np.array([0.0, 0.0, -self.gear])
        self.v = np.zeros(3)
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.w = np.zeros(3)
        self.omega = np.zeros(4)

    @property
    def hover_thrust(self) -> float:
        """Per-rotor thrust fraction that balances gravity (normalised collective)."""
        return self.m * G / (4 * self.k_t * self.w_max**2)

    def spin_up(self, thrust_fraction: float) -> None:
        self.omega[:] = math.sqrt(thrust_fraction) * self.w_max

    def step(self, command: np.ndarray) -> None:
        dt = self.dt
        c = np.clip(command, 0.0, 1.0)
        wc = np.where(c >= 0.08, c * self.w_max, 0.0)
        self.omega = wc + (self.omega - wc) * math.exp(-dt / self.tau)
        thrust = self.k_t * self.omega**2
        forces = np.zeros((4, 3))
        forces[:, 2] = -thrust
        torque = np.cross(self.r, forces).sum(axis=0) + np.array(
            [0.0, 0.0, np.sum(self.s * self.k_q * thrust)]
        )
        rot = rotmat_from_q(self.q)
        acc = np.array([0.0, 0.0, G]) + rot @ forces.sum(axis=0) / self.m - 0.05 * self.v
        wdot = self.inertia_inv @ (torque - np.cross(self.w, self.inertia @ self.w))
        v_new = self.v + acc * dt
        if self.p[2] + v_new[2] * dt >= -self.gear and v_new[2] >= 0.0:
            self.p[2] = -self.gear
            self.v[:] = 0.0
            self.w[:] = 0.0
            yaw = yaw_from_q(self.q)
            self.q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        else:
            self.v = v_new
            self.w = self.w + wdot * dt
            self.p = self.p + self.v * dt
            self.q = self.q + 0.5 * q_mul(self.q, np.concatenate([[0.0], self.w])) * dt
            self.q /= np.linalg.norm(self.q)


def _physical_wrench(u: np.ndarray, geometry: RotorGeometry = GEOM) -> np.ndarray:
    """Roll, pitch, yaw torque (FRD, per unit thrust) and total thrust of per-motor thrusts u, from r x F."""
    r = np.array(geometry.positions_frd)
    f = np.zeros((len(u), 3))
    f[:, 2] = -u
    tau = np.cross(r, f).sum(axis=0)
    tau[2] += float(np.sum(np.array(geometry.spin) * geometry.torque_to_thrust * u))
    return np.array([tau[0], tau[1], tau[2], u.sum()])


# ------------------------------------------------------------------------------------------ mixer
def test_allocation_is_px4_quad_x_table():
    """PX4's normalisation of the symmetric quad-x gives +-1/sqrt(2) roll/pitch, +-1 yaw, 1 thrust."""
    s = 1 / math.sqrt(2)
    expected = np.array(
        [
            [-s, s, 1, 1],  # 0 front-right CCW
            [s, -s, 1, 1],  # 1 rear-left CCW
            [s, s, -1, 1],  # 2 front-left CW
            [-s, -s, -1, 1],  # 3 rear-right CW
        ]
    )
    np.testing.assert_allclose(A_MIX, expected, atol=1e-12)


def test_allocation_decouples_the_axes():
    """B A is diagonal: each normalised demand produces only its own physical torque/thrust."""
    ba = effectiveness_matrix(GEOM) @ A_MIX
    off = ba - np.diag(np.diag(ba))
    assert np.max(np.abs(off)) < 1e-12
    assert np.all(np.diag(ba) > 0)


@pytest.mark.parametrize(
    "axis, raised",
    [
        (0, {1, 2}),  # +roll (right side down): left rotors (y < 0) push harder
        (1, {0, 2}),  # +pitch (nose up): front rotors
        (2, {0, 1}),  # +yaw (nose right, +z FRD): the CCW rotors, whose drag pushes the body clockwise
    ],
)
def test_pure_torque_demand_moves_the_right_motors(axis, raised):
    torque = np.zeros(3)
    torque[axis] = 0.2
    u, sat_pos, sat_neg = mix(torque, 0.5, A_MIX)
    up = {i for i in range(4) if u[i] > 0.5 + 1e-9}
    assert up == raised
    wrench = _physical_wrench(u)
    assert wrench[axis] > 0
    others = [k for k in range(3) if k != axis]
    np.testing.assert_allclose(wrench[others], 0.0, atol=1e-12)
    assert wrench[3] == pytest.approx(2.0)  # collective unchanged: 4 x 0.5
    assert not sat_pos.any() and not sat_neg.any()


def test_pure_thrust_is_equal_on_all_motors():
    u, _, _ = mix(np.zeros(3), 0.37, A_MIX)
    np.testing.assert_allclose(u, 0.37)
    np.testing.assert_allclose(_physical_wrench(u)[:3], 0.0, atol=1e-15)


def test_airmode_keeps_roll_authority_at_zero_thrust():
    u, _, sat_neg = mix(np.array([0.3, 0.0, 0.0]), 0.0, A_MIX, airmode=True)
    assert np.all(u >= 0) and np.all(u <= 1)
    wrench = _physical_wrench(u)
    # the full roll demand is produced (thrust raised to make room): 0.3 * 4 * 0.075 m / sqrt(2)
    assert wrench[0] == pytest.approx(0.3 * 4 * 0.075 / math.sqrt(2), rel=1e-9)
    assert sat_neg[3]  # the collective could not go lower


def test_without_airmode_zero_thrust_gives_no_torque():
    u, sat_pos, _ = mix(np.array([0.3, 0.0, 0.0]), 0.0, A_MIX, airmode=False)
    np.testing.assert_allclose(u, 0.0, atol=1e-12)
    assert sat_pos[0]


def test_yaw_has_the_lowest_priority():
    """At full thrust with a roll demand, yaw is cut first; roll keeps its full value."""
    u, sat_pos, _ = mix(np.array([0.2, 0.0, 0.5]), 0.9, A_MIX)
    w = _physical_wrench(u)
    assert w[0] == pytest.approx(0.2 * 4 * 0.075 / math.sqrt(2), rel=1e-9)
    assert 0 <= w[2] < 0.5 * 4 * GEOM.torque_to_thrust
    assert sat_pos[2]


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(0, 1),
    st.booleans(),
)
def test_mixer_output_in_range_and_keeps_direction(tr, tp, ty, thrust, airmode):
    torque = np.array([tr, tp, ty])
    u, _, _ = mix(torque, thrust, A_MIX, airmode=airmode)
    assert np.all(u >= 0.0) and np.all(u <= 1.0)
    w = _physical_wrench(u)
    # roll/pitch are only ever scaled together: the produced roll/pitch torque is parallel to the demand
    demand = np.array([tr, tp]) * 4 * 0.075 / math.sqrt(2)
    got = w[:2]
    assert abs(demand[0] * got[1] - demand[1] * got[0]) < 1e-9 * (1 + np.abs(demand).sum())
    assert demand @ got >= -1e-12
    assert np.all(np.abs(got) <= np.abs(demand) + 1e-12)
    # if the plain linear allocation is feasible, with and without yaw, it is returned unchanged
    linear = A_MIX @ np.array([tr, tp, ty, thrust])
    without_yaw = A_MIX @ np.array([tr, tp, 0.0, thrust])
    if np.all((linear >= 0) & (linear <= 1) & (without_yaw >= 0) & (without_yaw <= 1)):
        np.testing.assert_allclose(u, linear, atol=1e-12)


@pytest.mark.parametrize("airmode", [True, False])
@pytest.mark.parametrize(
    "tr,tp,thrust", [(0.1, 0.1, 0.9), (-0.2, 0.15, 0.85), (0.3, 0.0, 0.1), (0.05, -0.3, 0.5)]
)
def test_mixer_output_is_continuous_in_the_demand(tr, tp, thrust, airmode):
    """A sweep of the yaw demand through the point where yaw brings a motor that roll and pitch
    saturate back into range (and through every other boundary of the priorities): the motor
    thrusts move at most by the yaw step times the largest yaw gain (1) between samples."""
    step = 1e-4
    sweep = np.arange(-0.8, 0.8, step)
    u = np.array([mix(np.array([tr, tp, ty]), thrust, A_MIX, airmode=airmode)[0] for ty in sweep])
    jump = np.abs(np.diff(u, axis=0)).max()
    assert jump <= 1.0 * step * (1 + 1e-6)


@pytest.mark.parametrize("f", [0.0, 0.3, 0.7, 1.0])
def test_thrust_curve_round_trip(f):
    u = np.linspace(0, 1, 101)
    np.testing.assert_allclose(thrust_from_command(command_from_thrust(u, f), f), u, atol=1e-12)


def test_thrust_curve_linearises_a_quadratic_rotor():
    """THR_MDL_FAC = 1 inverts thrust ~ command^2 exactly; the fit recovers it from samples."""
    u = np.linspace(0, 1, 11)
    c = command_from_thrust(u, 1.0)
    np.testing.assert_allclose(c, np.sqrt(u), atol=1e-12)
    cmd = np.linspace(0.1, 1.0, 30)
    assert fit_thrust_model_factor(cmd, 3.2 * cmd**2) == pytest.approx(1.0, abs=1e-12)
    assert fit_thrust_model_factor(cmd, 0.6 * cmd + 0.4 * cmd**2) == pytest.approx(0.4, abs=1e-12)


def test_mixer_params_reject_bad_values():
    with pytest.raises(ValidationError, match="thr_mdl_fac"):
        MixerParams(thr_mdl_fac=1.5)
    with pytest.raises(ValidationError, match="positions_frd"):
        RotorGeometry(positions_frd=((0.1, 0.1, 0.0),))
    with pytest.raises(FlightLogError, match="fit_thrust_model_factor"):
        fit_thrust_model_factor(np.array([0.1, 0.2]), np.array([1.0, 2.0]))


# ------------------------------------------------------------------------------------------ attitude
def test_thrust_to_attitude_hover_gives_the_yaw_quaternion():
    q, coll = thrust_to_attitude(np.array([0.0, 0.0, -0.4]), 0.7)
    assert coll == pytest.approx(0.4)
    np.testing.assert_allclose(q, [math.cos(0.35), 0, 0, math.sin(0.35)], atol=1e-12)


def test_thrust_to_attitude_aligns_body_z_with_the_thrust():
    t = np.array([0.1, -0.2, -0.35])
    q, coll = thrust_to_attitude(t, -1.2)
    r = rotmat_from_q(q)
    np.testing.assert_allclose(r[:, 2], -t / np.linalg.norm(t), atol=1e-12)
    # the body x axis lies in the vertical plane of the yaw direction
    y_c = np.array([-math.sin(-1.2), math.cos(-1.2), 0.0])
    assert abs(r[:, 0] @ y_c) < 1e-12
    assert coll == pytest.approx(np.linalg.norm(t))


def test_attitude_control_small_errors_are_proportional():
    p = AttitudeControlParams()
    d = 0.01
    rate = attitude_control(np.array([1.0, 0, 0, 0]), q_from_euler(d, 0, 0), 0.0, p)
    np.testing.assert_allclose(rate, [p.roll_p * d, 0, 0], rtol=1e-3, atol=1e-6)
    rate = attitude_control(np.array([1.0, 0, 0, 0]), q_from_euler(0, -d, 0), 0.0, p)
    np.testing.assert_allclose(rate, [0, -p.pitch_p * d, 0], rtol=1e-3, atol=1e-6)
    # yaw: the yaw weight scales the error and MC_YAW_P / weight compensates: yaw_p * error
    rate = attitude_control(np.array([1.0, 0, 0, 0]), q_from_euler(0, 0, d), 0.0, p)
    np.testing.assert_allclose(rate, [0, 0, p.yaw_p * d], rtol=2e-3, atol=1e-6)
    # no error: no rate
    q = q_from_euler(0.2, -0.1, 2.0)
    np.testing.assert_allclose(attitude_control(q, q, 0.0, p), 0.0, atol=1e-12)


def test_attitude_control_limits_and_feed_forward():
    p = AttitudeControlParams()
    rate = attitude_control(np.array([1.0, 0, 0, 0]), q_from_euler(0, 0, 3.0), 0.0, p)
    assert abs(rate[2]) <= p.yaw_rate_max + 1e-12
    # a world yaw rate at level attitude appears on body z
    rate = attitude_control(np.array([1.0, 0, 0, 0]), np.array([1.0, 0, 0, 0]), 0.5, p)
    np.testing.assert_allclose(rate, [0, 0, 0.5], atol=1e-12)
    # rolled by 90 degrees, world down is body -y... (R^T e3 = (0, sin(roll), cos(roll)))
    q = q_from_euler(math.pi / 2, 0, 0)
    rate = attitude_control(q, q, 0.5, p)
    np.testing.assert_allclose(rate, [0, 0.5, 0], atol=1e-12)


def test_euler_round_trip():
    for angles in [(0.1, -0.2, 0.3), (-1.0, 0.5, -2.5)]:
        np.testing.assert_allclose(euler_from_q(q_from_euler(*angles)), angles, atol=1e-12)


def test_biquad_is_a_butterworth_low_pass():
    """Steady-state gain of the pre-warped bilinear Butterworth.

    |H| = 1 / sqrt(1 + (tan(pi f / fs) / tan(pi fc / fs))^4).
    """
    fs, fc = 1000.0, 40.0
    t = np.arange(4000) / fs
    for f in (0.0, 10.0, fc, 4 * fc):
        filt = Biquad(fc, fs, n=1)
        x = np.cos(2 * math.pi * f * t)
        y = np.array([filt(np.array([xi]))[0] for xi in x])[2000:]
        # amplitude by least squares on cos/sin at f (steady state)
        basis = np.stack([np.cos(2 * math.pi * f * t[2000:]), np.sin(2 * math.pi * f * t[2000:])], axis=1)
        coef = np.linalg.lstsq(basis, y, rcond=None)[0]
        amp = float(np.hypot(*coef)) if f > 0 else float(np.mean(y))
        gain = 1.0 / math.sqrt(1.0 + (math.tan(math.pi * f / fs) / math.tan(math.pi * fc / fs)) ** 4)
        assert amp == pytest.approx(gain, rel=1e-3)
    assert Biquad(600.0, fs).enabled is False  # above Nyquist: pass-through


def _rate_loop_step(params: RateControlParams, seconds: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    model = RigidQuad()
    model.p = np.array([0.0, 0.0, -5.0])
    h = model.hover_thrust
    model.spin_up(h)
    rc = RateController(params, 500.0)
    sat_p = np.zeros(4, dtype=bool)
    sat_n = np.zeros(4, dtype=bool)
    cmd = command_from_thrust(np.full(4, h), 1.0)
    t, rates = [], []
    for k in range(int(seconds * 1000)):
        if k % 2 == 0:
            torque = rc.update(np.array([1.0, 0.0, 0.0]), model.w, False, sat_p, sat_n)
            u, sat_p, sat_n = mix(torque, h, A_MIX)
            cmd = command_from_thrust(u, 1.0)
        model.step(cmd)
        t.append(k * 1e-3)
        rates.append(model.w.copy())
    return np.array(t), np.array(rates)


def test_rate_loop_tracks_a_roll_rate_step_and_is_stable():
    t, w = _rate_loop_step(RateControlParams())
    p = w[:, 0]
    assert p.max() < 1.15  # overshoot below 15 %
    tail = p[t > 0.4]
    assert np.all(np.abs(tail - 1.0) < 0.05)  # settled within 5 %
    assert np.std(tail) < 0.01  # no sustained oscillation
    assert np.max(np.abs(w[:, 1:])) < 0.1  # pitch and yaw barely disturbed
    assert t[np.argmax(p > 0.63)] < 0.06  # fast: 63 % within 60 ms


def _attitude_step(roll: float, seconds: float = 2.0) -> np.ndarray:
    model = RigidQuad()
    model.p = np.array([0.0, 0.0, -5.0])
    h = model.hover_thrust
    model.spin_up(h)
    rc = RateController(RateControlParams(), 500.0)
    att = AttitudeControlParams()
    q_sp = q_from_euler(roll, 0.0, 0.0)
    sat_p = np.zeros(4, dtype=bool)
    sat_n = np.zeros(4, dtype=bool)
    rate_sp = np.zeros(3)
    cmd = command_from_thrust(np.full(4, h), 1.0)
    out = []
    for k in range(int(seconds * 1000)):
        if k % 4 == 0:
            rate_sp = attitude_control(model.q, q_sp, 0.0, att)
        if k % 2 == 0:
            torque = rc.update(rate_sp, model.w, False, sat_p, sat_n)
            u, sat_p, sat_n = mix(torque, h / math.cos(roll), A_MIX)
            cmd = command_from_thrust(u, 1.0)
        model.step(cmd)
        out.append(euler_from_q(model.q))
    return np.array(out)


def test_attitude_loop_tracks_a_roll_step():
    roll = 0.3
    e = _attitude_step(roll)
    t = np.arange(len(e)) * 1e-3
    assert e[:, 0].max() < roll * 1.05  # overshoot below 5 %
    settled = e[t > 1.0, 0]
    assert np.all(np.abs(settled - roll) < 0.02 * roll)  # within 2 % after settling
    assert np.max(np.abs(e[:, 1])) < 0.02 and np.max(np.abs(e[:, 2])) < 0.02


def test_rate_controller_resets_while_landed_and_respects_saturation():
    rc = RateController(RateControlParams(), 500.0)
    for _ in range(50):
        rc.update(np.array([1.0, 0.0, 0.0]), np.zeros(3), landed=False)
    assert rc.integral[0] > 0
    rc.update(np.array([1.0, 0.0, 0.0]), np.zeros(3), landed=True)
    assert np.all(rc.integral == 0)
    sat = np.array([True, False, False, False])
    for _ in range(50):
        rc.update(np.array([1.0, 0.0, 0.0]), np.zeros(3), False, sat_pos=sat, sat_neg=np.zeros(4, bool))
    assert rc.integral[0] == 0.0  # no windup into a saturated direction
    for _ in range(2000):
        rc.update(np.array([0.0, 5.0, 0.0]), np.zeros(3), landed=False)
    assert rc.integral[1] == pytest.approx(RateControlParams().int_lim[1])


# ------------------------------------------------------------------------------------------ position
def test_position_controller_hover_and_tilt_limit():
    pc = PositionController(PositionControlParams(hover_thrust=0.3))
    z3 = np.zeros(3)
    thr = pc.update(z3, z3, z3, np.array([0.0, 0.0, 0.0]), np.full(3, np.nan), np.full(3, np.nan), 0.02)
    np.testing.assert_allclose(thr, [0, 0, -0.3], atol=1e-12)
    # a huge horizontal error: tilt limited to MPC_TILTMAX_AIR
    thr = pc.update(z3, z3, z3, np.array([100.0, 0.0, 0.0]), np.full(3, np.nan), np.full(3, np.nan), 0.02)
    tilt = math.atan2(math.hypot(thr[0], thr[1]), -thr[2])
    assert tilt <= PositionControlParams().tilt_max_air + 1e-9
    assert np.linalg.norm(thr) <= 1.0 + 1e-12
    assert pc.vel_sp[0] == pytest.approx(PositionControlParams().xy_vel_max)


def test_position_controller_acceleration_feed_forward():
    """With zero error, an acceleration feed-forward a gives thrust h (g - a_z, -a_xy) / g."""
    h = 0.25
    pc = PositionController(PositionControlParams(hover_thrust=h))
    z3 = np.zeros(3)
    a = np.array([1.0, -0.5, -0.8])
    thr = pc.update(z3, z3, z3, z3, z3, a, 0.02)
    body_z = np.array([-a[0], -a[1], G]) / np.linalg.norm([-a[0], -a[1], G])
    expected = body_z * (a[2] * h / G - h) / body_z[2]
    np.testing.assert_allclose(thr, expected, atol=1e-12)
    # the vertical component is what balances g - a_z: -T_z = h (g - a_z) / g
    assert -thr[2] == pytest.approx(h * (G - a[2]) / G)


def test_hover_thrust_estimator_converges():
    h_true = 0.32
    hte = HoverThrustEstimator(HoverThrustParams(), 0.25)
    rng = np.random.default_rng(1)
    for k in range(1500):  # 30 s at 50 Hz
        thrust = h_true + 0.05 * math.sin(0.7 * k * 0.02)
        acc = G * thrust / h_true - G + 0.3 * rng.normal()
        hte.update(acc, thrust, 0.02)
    assert hte.hover_thrust == pytest.approx(h_true, abs=0.01)


def test_hover_thrust_change_keeps_the_thrust_continuous():
    pc = PositionController(PositionControlParams(hover_thrust=0.3))
    z3 = np.zeros(3)
    sp = np.array([0.0, 0.0, -0.5])
    thr0 = pc.update(z3, z3, z3, sp, np.full(3, np.nan), np.full(3, np.nan), 0.02, freeze_integral=True)
    pc.update_hover_thrust(0.35)
    thr1 = pc.update(z3, z3, z3, sp, np.full(3, np.nan), np.full(3, np.nan), 0.02, freeze_integral=True)
    np.testing.assert_allclose(thr1, thr0, atol=1e-12)


# ------------------------------------------------------------------------------------------ land detector
def test_land_detector_stages_and_hysteresis():
    p = LandDetectorParams()
    ld = LandDetector(p)
    z3 = np.zeros(3)
    dt = 0.02
    n_stage = int(round(p.trigger_time / 3 / dt))
    states = [ld.update(dt, z3, z3, 0.0, 0.7, 0.3, 0.12) for _ in range(3 * n_stage + 2)]
    gc = [s[0] for s in states]
    ml = [s[1] for s in states]
    ld_ = [s[2] for s in states]
    # each stage needs its condition for trigger_time / 3; stage k+1 starts counting when stage k is true
    assert gc.index(True) == n_stage - 1
    assert ml.index(True) == gc.index(True) + n_stage - 1
    assert ld_.index(True) == ml.index(True) + n_stage - 1
    # any motion drops it at once
    assert ld.update(dt, np.array([0.0, 0.0, 1.0]), z3, 0.0, 0.7, 0.3, 0.12) == (False, False, False)


def test_land_detector_needs_a_commanded_descent_and_low_thrust():
    ld = LandDetector(LandDetectorParams())
    z3 = np.zeros(3)
    for _ in range(200):
        s_hover = ld.update(0.02, z3, z3, 0.0, 0.0, 0.3, 0.12)
    assert s_hover == (False, False, False)  # no descent commanded (e.g. hovering still)
    ld.reset()
    for _ in range(200):
        s_thrust = ld.update(0.02, z3, z3, 0.3, 0.7, 0.3, 0.12)
    assert s_thrust == (False, False, False)  # thrust at hover: still flying


# ------------------------------------------------------------------------------------------ controller
def test_loop_dividers_run_at_their_rates():
    from sim.control.px4 import _Divider

    for loop_hz, n_expected in [(500, 500), (250, 250), (50, 50), (400, 400), (1000, 1000)]:
        div = _Divider(loop_hz, 1000.0)
        runs = [div.tick() for _ in range(1000)]
        assert sum(runs) == n_expected
        assert runs[0]
    with pytest.raises(ValidationError, match="exceeds"):
        _Divider(2000.0, 1000.0)


def test_controller_rejects_bad_input():
    with pytest.raises(ValidationError, match="hover_thrust"):
        PX4Controller(hover_thrust=1.5)
    with pytest.raises(ValidationError, match="LoopRates.rate_hz"):
        LoopRates(rate_hz=0.0)
    with pytest.raises(ValidationError, match="height"):
        PX4Controller().takeoff(height=-1.0)


def _fly(model: RigidQuad, ctl: PX4Controller, seconds: float, events=(), setpoint_fn=None):
    """Run the model with the controller fed by the model's true state (a perfect estimator)."""
    events = sorted(events)
    k_event = 0
    log = {"t": [], "p": [], "v": [], "mode": [], "cmd": []}
    n = int(round(seconds * 1000))
    t0 = model.t if hasattr(model, "t") else 0.0
    for k in range(n):
        t = t0 + k * 1e-3
        while k_event < len(events) and t >= events[k_event][0] - 1e-9:
            name, kwargs = events[k_event][1], events[k_event][2] if len(events[k_event]) > 2 else {}
            getattr(ctl, name)(**kwargs)
            k_event += 1
        sp = setpoint_fn(t) if setpoint_fn is not None else None
        cmd = ctl.step(model.p, model.v, model.q, model.w, sp)
        model.step(cmd)
        log["t"].append(t)
        log["p"].append(model.p.copy())
        log["v"].append(model.v.copy())
        log["mode"].append(int(ctl.mode))
        log["cmd"].append(cmd)
    model.t = t0 + n * 1e-3
    return {k: np.array(v) for k, v in log.items()}


@pytest.fixture(scope="module")
def hover_then_step():
    model = RigidQuad()
    ctl = PX4Controller(hover_thrust=model.hover_thrust * 0.9)  # a 10 % wrong initial hover thrust
    target = np.array([0.0, 0.0, -1.0])

    def sp(t):
        pos = target + (np.array([1.0, 0.0, 0.0]) if t >= 16.0 else 0.0)
        return Setpoint(position=pos, yaw=0.0)

    log = _fly(model, ctl, 24.0, events=[(0.5, "arm"), (2.0, "takeoff", {"target_z": -1.0})], setpoint_fn=sp)
    return log, ctl, model


def test_takeoff_sequence_and_hover_holds_position(hover_then_step):
    log, ctl, model = hover_then_step
    t, p, mode = log["t"], log["p"], log["mode"]
    assert np.all(log["cmd"][t < 0.5] == 0.0)  # disarmed: motors off
    idle = (t > 0.6) & (t < 2.0)
    np.testing.assert_allclose(log["cmd"][idle], ctl.params.mixer.idle_command)  # armed: idle spin
    assert np.all(p[t < 2.0, 2] == pytest.approx(-0.08))  # still on the floor
    order = [m for i, m in enumerate(mode) if i == 0 or mode[i - 1] != m]
    assert order == [FlightMode.DISARMED, FlightMode.IDLE, FlightMode.TAKEOFF, FlightMode.FLIGHT]
    climb = p[mode == FlightMode.TAKEOFF, 2]
    assert np.all(np.diff(climb) <= 1e-4)  # climbs without sinking back
    hover = (t > 11.0) & (t < 16.0)
    assert np.max(np.linalg.norm(p[hover] - [0.0, 0.0, -1.0], axis=1)) < 0.03
    assert np.max(np.linalg.norm(log["v"][hover], axis=1)) < 0.05
    # the hover-thrust estimator found the model's hover thrust
    assert ctl.hover_thrust == pytest.approx(model.hover_thrust, rel=0.03)


def test_one_metre_step_settles_without_large_overshoot(hover_then_step):
    log, _, _ = hover_then_step
    t, p = log["t"], log["p"]
    after = t >= 16.0
    x = p[after, 0]
    assert x.max() < 1.2  # overshoot below 20 % with PX4's default position/velocity gains
    settled = p[t > 22.0]
    assert np.max(np.abs(settled[:, 0] - 1.0)) < 0.05
    assert np.max(np.abs(settled[:, 1])) < 0.02 and np.max(np.abs(settled[:, 2] + 1.0)) < 0.05


def test_landing_detects_touchdown_and_disarms():
    model = RigidQuad()
    ctl = PX4Controller(hover_thrust=model.hover_thrust)
    events = [(0.2, "arm"), (1.5, "takeoff", {"height": 0.8}), (9.0, "land")]
    log = _fly(
        model, ctl, 18.0, events=events, setpoint_fn=lambda t: Setpoint(position=np.array([0.0, 0.0, -0.88]))
    )
    t, p, mode = log["t"], log["p"], log["mode"]
    order = [m for i, m in enumerate(mode) if i == 0 or mode[i - 1] != m]
    assert order == [
        FlightMode.DISARMED,
        FlightMode.IDLE,
        FlightMode.TAKEOFF,
        FlightMode.FLIGHT,
        FlightMode.LANDING,
        FlightMode.LANDED,
        FlightMode.DISARMED,
    ]
    touchdown = t[np.flatnonzero((p[:, 2] >= -0.0800001) & (t > 9.0))[0]]
    landed_at = t[np.flatnonzero(mode == FlightMode.LANDED)[0]]
    disarmed_at = t[np.flatnonzero((mode == FlightMode.DISARMED) & (t > 9.0))[0]]
    assert 0.3 < landed_at - touchdown < 4.0  # three hysteresis stages plus the thrust wind-down
    assert disarmed_at - landed_at == pytest.approx(ctl.params.takeoff_land.disarm_delay, abs=0.021)
    assert np.all(log["cmd"][t > disarmed_at + 0.01] == 0.0)
    descent = log["v"][(mode == FlightMode.LANDING) & (p[:, 2] < -0.3), 2]
    assert np.median(descent) == pytest.approx(ctl.params.takeoff_land.land_speed, rel=0.1)


def test_controller_params_are_frozen():
    p = ControllerParams()
    with pytest.raises(AttributeError):
        p.loops = LoopRates()  # type: ignore[misc]


# ------------------------------------------------------------------------------------------ real simulator
_HAVE_SIM = importlib.util.find_spec("sim.simulator") is not None
needs_sim = pytest.mark.skipif(not _HAVE_SIM, reason="sim/simulator.py not available")


def _sim_inner_loops(rate_sp_fn, q_sp=None, seconds: float = 1.5):
    """Rate (500 Hz) and optionally attitude (250 Hz) loops + mixer on sim/simulator.py, high in the air."""
    from sim.control import controller_params_for_vehicle
    from sim.simulator import Simulator
    from sim.vehicle import SimConfig

    cfg = SimConfig()
    params, hover = controller_params_for_vehicle(cfg.vehicle)
    alloc = allocation_matrix(params.mixer.geometry)
    sim = Simulator(cfg)
    sim.reset(0, position_ned=(0.0, 0.0, -30.0))
    rc = RateController(params.rate, 500.0)
    sat_p = np.zeros(4, dtype=bool)
    sat_n = np.zeros(4, dtype=bool)
    f = params.mixer.thr_mdl_fac
    cmd = command_from_thrust(np.full(4, hover), f)
    rate_sp = np.zeros(3)
    out = []
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        if q_sp is not None and k % 4 == 0:
            rate_sp = attitude_control(sim.q_ned_frd, q_sp, 0.0, params.attitude)
        elif q_sp is None:
            rate_sp = rate_sp_fn(t)
        if k % 2 == 0:
            torque = rc.update(rate_sp, sim.angular_velocity_frd, False, sat_p, sat_n)
            u, sat_p, sat_n = mix(torque, hover, alloc)
            cmd = np.maximum(command_from_thrust(u, f), params.mixer.idle_command)
        sim.step(cmd)
        out.append((t, *sim.angular_velocity_frd, *euler_from_q(sim.q_ned_frd)))
    return np.array(out)


@needs_sim
@pytest.mark.parametrize(
    "axis, max_overshoot", [(0, 0.15), (1, 0.15), (2, 0.10)], ids=["roll", "pitch", "yaw"]
)
def test_rate_loop_on_the_simulator(axis, max_overshoot):
    def step(t):
        r = np.zeros(3)
        r[axis] = 1.0 if t >= 0.3 else 0.0
        return r

    log = _sim_inner_loops(step)
    t, w = log[:, 0], log[:, 1 + axis]
    after = t >= 0.3
    assert w[after].max() < 1.0 + max_overshoot
    tail = w[t > 1.0]
    assert np.all(np.abs(tail - 1.0) < 0.05) and np.std(tail) < 0.01
    assert t[after][np.argmax(w[after] > 0.63)] - 0.3 < 0.05


@needs_sim
def test_attitude_loop_on_the_simulator_tracks_a_roll_step():
    log = _sim_inner_loops(None, q_sp=q_from_euler(0.3, 0.0, 0.0), seconds=2.0)
    t, roll = log[:, 0], log[:, 4]
    assert roll.max() < 0.3 * 1.05
    assert np.all(np.abs(roll[t > 1.0] - 0.3) < 0.02 * 0.3)


# ------------------------------------------------------------------------------------------ compiled cores
def _compiled_model():
    """A small rigid-body quadrotor as an @njit step (state: p, v, q, w), shared by both drivers."""
    from numba import njit

    @njit
    def model_step(x, cmd, dt):  # pragma: no cover - compiled
        t_max, mass, k_q = 5.0, 0.5, 0.016
        rx = (0.075, -0.075, 0.075, -0.075)
        ry = (0.075, -0.075, -0.075, 0.075)
        spin = (1.0, 1.0, -1.0, -1.0)
        inertia = (1.47e-3, 1.54e-3, 2.04e-3)
        f = 0.0
        tau = np.zeros(3)
        for i in range(4):
            c = min(max(cmd[i], 0.0), 1.0)
            thrust = t_max * c * c if c >= 0.08 else 0.0
            f += thrust
            tau[0] += -ry[i] * thrust
            tau[1] += rx[i] * thrust
            tau[2] += spin[i] * k_q * thrust
        qw, qx, qy, qz = x[6], x[7], x[8], x[9]
        ez = (2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))
        acc = np.empty(3)
        for j in range(3):
            acc[j] = (G if j == 2 else 0.0) - f / mass * ez[j] - 0.05 * x[3 + j]
        vz_new = x[5] + acc[2] * dt
        if x[2] + vz_new * dt >= -0.08 and vz_new >= 0.0:
            x[2] = -0.08
            x[3:6] = 0.0
            x[10:13] = 0.0
            yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
            x[6], x[7], x[8], x[9] = math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)
            return
        for j in range(3):
            x[3 + j] += acc[j] * dt
            x[j] += x[3 + j] * dt
        wx, wy, wz = x[10], x[11], x[12]
        x[10] += (tau[0] - (inertia[2] - inertia[1]) * wy * wz) / inertia[0] * dt
        x[11] += (tau[1] - (inertia[0] - inertia[2]) * wz * wx) / inertia[1] * dt
        x[12] += (tau[2] - (inertia[1] - inertia[0]) * wx * wy) / inertia[2] * dt
        dw = 0.5 * (-qx * wx - qy * wy - qz * wz) * dt
        dx = 0.5 * (qw * wx + qy * wz - qz * wy) * dt
        dy = 0.5 * (qw * wy - qx * wz + qz * wx) * dt
        dz = 0.5 * (qw * wz + qx * wy - qy * wx) * dt
        qw, qx, qy, qz = qw + dw, qx + dx, qy + dy, qz + dz
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        x[6], x[7], x[8], x[9] = qw / n, qx / n, qy / n, qz / n

    return model_step


@pytest.fixture(scope="module")
def compiled_flight():
    """The cores driven from an @njit loop over vehicles and steps (as the compiled simulation does)."""
    from numba import njit

    from sim.control import core

    model_step = _compiled_model()

    @njit
    def fly(blob, cs, x, sps, ev_step, ev_kind, ev_val, n_steps, cmds, modes, ps):  # pragma: no cover
        cmd = np.zeros(4)
        for k in range(n_steps):
            for i in range(cs.shape[0]):
                for j in range(ev_step.shape[1]):
                    if ev_step[i, j] == k:
                        core.request(blob, cs[i], ev_kind[i, j], ev_val[i, j])
                xi = x[i]
                modes[i, k] = core.controller_step(
                    blob, cs[i], xi[0:3], xi[3:6], xi[6:10], xi[10:13], sps[i], cmd
                )
                model_step(xi, cmd, 1e-3)
                cmds[i, k] = cmd
                ps[i, k] = xi[0:3]

    params = ControllerParams()
    hover = 0.5 * 9.80665 / 20.0
    blob = core.pack_controller(params, 1000.0, hover)
    nan = math.nan
    sps = np.array(
        [
            [0.0, 0.0, -1.0, nan, nan, nan, nan, nan, nan, 0.0, nan],
            [0.5, -0.3, -1.5, nan, nan, nan, nan, nan, nan, 0.6, nan],
        ]
    )
    ev_step = np.array([[200, 1500, 9000], [300, 1800, 9500]])
    ev_kind = np.array([[core.REQ_ARM, core.REQ_TAKEOFF, core.REQ_LAND]] * 2)
    ev_val = np.array([[nan, -1.0, nan], [nan, nan, nan]])  # vehicle 1: default takeoff height
    n_steps = 16000

    def run(rows):
        cs = np.zeros((len(rows), core.N_STATE))
        for i in range(len(rows)):
            core.init_state(blob, cs[i])
        x = np.zeros((len(rows), 13))
        x[:, 2] = -0.08
        x[:, 6] = 1.0
        cmds = np.zeros((len(rows), n_steps, 4))
        modes = np.zeros((len(rows), n_steps), dtype=np.int64)
        ps = np.zeros((len(rows), n_steps, 3))
        fly(blob, cs, x, sps[rows], ev_step[rows], ev_kind[rows], ev_val[rows], n_steps, cmds, modes, ps)
        return cs, x, cmds, modes, ps

    return {
        "params": params,
        "hover": hover,
        "sps": sps,
        "events": (ev_step, ev_kind, ev_val),
        "n_steps": n_steps,
        "model_step": model_step,
        "both": run([0, 1]),
        "solo": [run([0]), run([1])],
    }


def test_compiled_loop_reproduces_the_wrapper_bit_for_bit(compiled_flight):
    """controller_step called from an @njit loop = PX4Controller.step, command for command."""
    from sim.control import core

    f = compiled_flight
    cs_n, x_n, cmds_n, modes_n, ps_n = f["solo"][0]
    ctl = PX4Controller(f["params"], 1000.0, f["hover"])
    sp_row = f["sps"][0]
    sp = Setpoint(position=sp_row[0:3], velocity=sp_row[3:6], acceleration=sp_row[6:9], yaw=sp_row[9])
    events = {200: ctl.arm, 1500: lambda: ctl.takeoff(target_z=-1.0), 9000: ctl.land}
    x = np.zeros(13)
    x[2], x[6] = -0.08, 1.0
    cmds = np.zeros((f["n_steps"], 4))
    modes = np.zeros(f["n_steps"], dtype=int)
    for k in range(f["n_steps"]):
        if k in events:
            events[k]()
        cmds[k] = ctl.step(x[0:3], x[3:6], x[6:10], x[10:13], sp)
        modes[k] = int(ctl.mode)
        f["model_step"](x, cmds[k], 1e-3)
    # the flight is a real one: the whole lifetime, hovering at the setpoint before landing
    order = [int(m) for i, m in enumerate(modes) if i == 0 or modes[i - 1] != m]
    assert order == [0, 1, 2, 3, 4, 5, 0]
    assert np.all(cmds[-100:] == 0.0)
    np.testing.assert_allclose(ps_n[0, 8000:9000], np.tile([0.0, 0.0, -1.0], (1000, 1)), atol=0.05)
    assert np.array_equal(cmds, cmds_n[0])  # bit for bit
    assert np.array_equal(modes, modes_n[0])
    assert np.array_equal(ctl.state, cs_n[0], equal_nan=True)  # every integrator, filter and timer
    assert np.array_equal(x, x_n[0])
    assert ctl.hover_thrust == core.state_hover_thrust(cs_n[0])


def test_compiled_vehicles_in_one_state_array_are_independent(compiled_flight):
    """Two rows of one (2, N_STATE) array stepped in one loop give what each row gives alone."""
    f = compiled_flight
    cs, x, cmds, modes, ps = f["both"]
    for i in range(2):
        cs_i, x_i, cmds_i, modes_i, ps_i = f["solo"][i]
        assert np.array_equal(cmds[i], cmds_i[0])
        assert np.array_equal(modes[i], modes_i[0])
        assert np.array_equal(cs[i], cs_i[0], equal_nan=True)
        assert np.array_equal(ps[i], ps_i[0])
    # and the two vehicles flew differently: each held its own setpoint before landing
    assert not np.array_equal(cmds[0], cmds[1])
    land_at = f["events"][0][:, 2]
    for i in range(2):
        assert modes[i, land_at[i] - 1] == FlightMode.FLIGHT
        np.testing.assert_allclose(ps[i, land_at[i] - 1], f["sps"][i, 0:3], atol=0.05)
        assert modes[i, -1] == FlightMode.DISARMED


def test_estimate_error_processes_have_their_statistics():
    """The controller's estimate errors (sim.estimates): white gyro noise about the turn-on bias,
    a unit attitude-error quaternion whose rotation vector is Gauss-Markov with the stated sigmas
    and correlation time, a Gauss-Markov velocity error; the same numbers however the steps are
    split; the compiled recursions equal scipy's lfilter and Rotation."""
    from scipy.signal import lfilter
    from scipy.spatial.transform import Rotation

    from sim.estimates import (
        E_GYRO,
        E_Q,
        E_VEL,
        ControllerInputs,
        EstimatorParams,
        _gauss_markov_rows,
        _quat_from_rotvec_rows,
    )

    p, dt, n = EstimatorParams(), 0.01, 400_000
    c = ControllerInputs(p, dt, seed=7)
    e = c.errors(n)
    d2r = math.pi / 180.0
    gyro = e[:, E_GYRO : E_GYRO + 3]
    white = p.gyro_density_dps_rthz * d2r / math.sqrt(dt)  # per-sample sigma
    assert np.abs(gyro.mean(axis=0) - c._gyro_bias).max() < 5 * white / math.sqrt(n)
    np.testing.assert_allclose(gyro.std(axis=0), white, rtol=0.01)
    q = e[:, E_Q : E_Q + 4]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    rv = Rotation.from_quat(q, scalar_first=True).as_rotvec()
    sig = np.array([p.attitude_tilt_deg, p.attitude_tilt_deg, p.attitude_heading_deg]) * d2r
    np.testing.assert_allclose(rv.std(axis=0), sig, rtol=0.08)
    lag = int(round(p.attitude_tau_s / dt))  # correlation exp(-1) one time constant apart
    corr = [np.corrcoef(rv[:-lag, i], rv[lag:, i])[0, 1] for i in range(3)]
    np.testing.assert_allclose(corr, math.exp(-1.0), atol=0.06)
    vel = e[:, E_VEL : E_VEL + 3]
    np.testing.assert_allclose(vel.std(axis=0), p.velocity_noise_m_s, rtol=0.05)
    # the same numbers however the steps are asked for
    c2 = ControllerInputs(p, dt, seed=7)
    split = np.concatenate([c2.errors(m) for m in (1, 4095, 4097, 333, n - 1 - 4095 - 4097 - 333)])
    np.testing.assert_array_equal(split, e)
    # the compiled recursions against scipy's
    rng = np.random.default_rng(3)
    w, x0, a = rng.normal(size=(500, 3)), rng.normal(size=3), 0.97
    out = np.empty((500, 3))
    _gauss_markov_rows(w, a, x0, out)
    ref, _ = lfilter([1.0], [1.0, -a], w, axis=0, zi=(a * x0)[None, :])
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-13)
    v = np.concatenate([rng.normal(size=(200, 3)) * 0.5, rng.normal(size=(200, 3)) * 1e-5])
    qk = np.empty((400, 4))
    _quat_from_rotvec_rows(v, qk)
    np.testing.assert_allclose(qk, Rotation.from_rotvec(v).as_quat(scalar_first=True), rtol=0, atol=1e-15)
