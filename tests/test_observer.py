"""The attitude filter and the AIO observer on synthetic signals with known answers, streaming vs
bulk, bad input, and one short simulated flight with truth-derived network outputs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flightlog import FieldSpec, Flight, Stream
from flightlog.errors import FlightLogError, MissingStreamError
from flightlog.pressure_altitude import G0, altitude_from_pressure, pressure_from_altitude
from observer import (
    AIOObserver,
    AttitudeParams,
    InitialState,
    ObserverConfig,
    attitude_errors_deg,
    flight_initial_state,
    initial_attitude,
    observer_inputs,
    run_observer,
    run_observer_rows,
)
from observer.aio import gyro_bias_from_rows

M_NED = np.array([0.20, 0.005, 0.42])  # gauss, a mid-latitude field (inclination ~64 deg)
K0 = np.array([0.0, 0.0, 1.0])
#: the synthetic field's declination, given to the filter as a user flying there would
CFG = ObserverConfig(attitude=AttitudeParams(declination_deg=math.degrees(math.atan2(M_NED[1], M_NED[0]))))


def synthetic_flight(
    duration=60.0,
    imu_hz=400.0,
    ground_s=2.0,
    moving=True,
    accel_bias=lambda t: np.zeros((len(t), 3)),
    gyro_bias=(0.0, 0.0, 0.0),
    baro_offset=lambda t: np.zeros(len(t)),
    q0=(1.0, 0.0, 0.0, 0.0),
):
    """Exact, noise-free sensor streams of a known motion: on the floor for ``ground_s`` then (if
    ``moving``) a smooth 3-D path with turning and tilting. The attitude is integrated with the
    gyro value of each IMU sample held over the interval before it, as the filter does, so that the
    gyro, the accelerometer and the truth agree exactly at the samples."""
    t = np.arange(0.0, duration, 1.0 / imu_hz)
    n = len(t)
    tau = np.clip(t - ground_s, 0.0, None)
    ramp = 1.0 - np.exp(-((tau / 3.0) ** 2)) if moving else np.zeros(n)
    # position: a slow 3-D Lissajous path, entered smoothly after the ground phase
    w = np.array([0.3, 0.4, 0.25])
    amp = np.array([2.0, 1.5, 0.5])
    pos = np.zeros((n, 3))
    for i in range(3):
        pos[:, i] = ramp * amp[i] * np.sin(w[i] * tau)
    pos[:, 2] -= ramp * 1.0
    dt = 1.0 / imu_hz
    vel = np.gradient(pos, dt, axis=0)
    acc = np.gradient(vel, dt, axis=0)
    omega = np.zeros((n, 3))
    if moving:
        omega[:, 0] = ramp * 0.2 * np.sin(0.7 * tau)
        omega[:, 1] = ramp * 0.15 * np.cos(0.5 * tau)
        omega[:, 2] = ramp * 0.3 * np.sin(0.2 * tau)
    if moving:
        rot = [Rotation.from_quat(q0, scalar_first=True)]
        for k in range(1, n):
            rot.append(rot[-1] * Rotation.from_rotvec(omega[k] * dt))
        r = Rotation.concatenate(rot)
    else:
        r = Rotation.from_quat(np.tile(q0, (n, 1)), scalar_first=True)
    q = r.as_quat(scalar_first=True)
    f = r.apply(acc - G0 * K0, inverse=True) + accel_bias(t)
    mag = r.apply(M_NED, inverse=True)
    gyro = omega + np.asarray(gyro_bias)
    t_b = t[::2]
    p_b = pressure_from_altitude(35.0 - pos[::2, 2] + baro_offset(t_b))
    t_n = t[::4]
    in_air = (tau > 0.0) if moving else np.zeros(n, bool)
    v_body = r.apply(vel, inverse=True)
    streams = [
        Stream("imu", t, {"accel": f, "gyro": gyro}, {"accel": "m/s^2", "gyro": "rad/s"}),
        Stream("mag", t, {"field": mag}, {"field": "gauss"}),
        Stream(
            "baro",
            t_b,
            {"pressure": p_b, "temperature": np.full(len(t_b), 15.0)},
            {"pressure": "Pa", "temperature": "degC"},
        ),
        Stream(
            "network",
            t_n,
            {
                "velocity_body": v_body[::4],
                "acceleration": acc[::4],
                "on_ground_probability": (~in_air[::4]).astype(float),
            },
            {"velocity_body": "m/s", "acceleration": "m/s^2", "on_ground_probability": "1"},
        ),
        Stream(
            "truth",
            t,
            {"position": pos, "velocity": vel, "q": q, "on_ground": ~in_air},
            {
                "position": "m",
                "velocity": "m/s",
                "q": FieldSpec("1", "body->ned", "quat"),
                "on_ground": "bool",
            },
        ),
    ]
    return Flight(streams, {"source": "synthetic"})


def test_initial_attitude_from_gravity_and_field():
    r = Rotation.from_euler("ZYX", [1.1, 0.2, -0.3])
    f = r.apply(-G0 * K0, inverse=True)
    m = r.apply(M_NED, inverse=True)
    decl = math.atan2(M_NED[1], M_NED[0])
    q = initial_attitude(f, m, decl)
    assert np.max(np.abs(attitude_errors_deg(q[None], r.as_quat(scalar_first=True)[None]))) < 1e-9


PRINTED = {"accel_bias_in_air": "alpha", "baro_bias_order": 2}  # the paper's equations as printed


@pytest.mark.parametrize(
    "gain_units,reading", [("per_sample", {}), ("per_sample", PRINTED), ("per_second", PRINTED)]
)
def test_zero_noise_truth_inputs_give_near_zero_drift(gain_units, reading):
    fl = synthetic_flight(duration=60.0)
    cfg = dataclasses.replace(CFG, gain_units=gain_units, **reading)
    est = run_observer(fl, cfg)
    tr = fl["truth"]
    err = est["position"] - tr["position"]
    # the path spans ~10 m over 60 s; exact inputs leave only forward Euler at 400 Hz and the
    # zero-order hold of the 100 Hz network outputs (a delay of 1.5 IMU samples on average).
    # Horizontally: 5-8 mm measured with every reading. Vertically, with the equations as printed
    # the in-air loop has a direction no measurement sees (a constant V_z error balanced by b_w,
    # the barometer bias ramping with it: module observer.aio); the hold's residual during the
    # takeoff excites it and the height error then grows linearly: 1.8 cm at 60 s with gains per
    # second, 21 cm with gains per sample (whose k6 = 2 1/s lets b_w take the residual 400 times
    # faster). The default reading (first-order b_b, b_a on the combined acceleration) has no
    # such direction: 2 mm measured. Bounds at ~1.5x
    assert np.max(np.linalg.norm(err[:, :2], axis=1)) < 0.012
    printed = bool(reading)
    bound_z = (0.3 if gain_units == "per_sample" else 0.03) if printed else 0.005
    assert np.max(np.abs(err[:, 2])) < bound_z
    if gain_units == "per_sample" and printed:
        ve = est["velocity"][-1, 2] - tr["velocity"][-1, 2]
        assert ve == pytest.approx(-est["velocity_bias"][-1, 2], abs=2e-4)  # the direction above
    # the corrections use 4-sample means of the accelerometer and magnetometer while the vehicle
    # turns at up to 0.3 rad/s (a lag of 1.5 samples): 0.03 deg measured
    assert np.max(np.abs(attitude_errors_deg(est["q"], tr["q"]))) < 0.1
    # one takeoff, switched the dwell (0.05 s) plus at most one network period (0.01 s) late
    late = np.flatnonzero(est["on_ground"] != tr["on_ground"])
    assert len(late) > 0 and np.ptp(est.t[late]) <= 0.06 and est.t[late[0]] > 2.0
    # the attitude filter alone (IMU-only: no acceleration estimate, so the path's 0.1-0.3 m/s^2
    # tilt it by up to 2 deg) lets the same exact inputs drift by metres
    dr = run_observer(fl, dataclasses.replace(CFG, dead_reckoning=True), network=None)
    assert np.linalg.norm(dr["position"][-1] - tr["position"][-1]) > 1.0


def test_constant_accelerometer_bias_on_the_ground_is_estimated():
    # the bias steps from zero to b after the initial window (so the initial state cannot see it);
    # Table I's gains: the on-ground bias loop's slow pole is k0 / k1 = 1/900 1/s
    b = np.array([0.0, 0.0, 0.3])
    fl = synthetic_flight(
        duration=4000.0,
        imu_hz=50.0,
        ground_s=1e9,
        moving=False,
        accel_bias=lambda t: np.where(t[:, None] > 1.0, b, 0.0),
    )
    est = run_observer(fl, CFG)
    assert est["on_ground"].all()
    ba = est["accel_bias"]
    assert np.linalg.norm(ba[0]) < 1e-9
    expected = 1.0 - math.exp(-(0.001 / 0.9) * 3999.0)  # first-order approach, 98.8 %
    assert ba[-1, 2] == pytest.approx(expected * b[2], rel=0.05)
    assert np.all(np.abs(ba[-1, :2]) < 1e-3)
    # the on-ground velocity decays with the bias error: with gains per sample (the default)
    # V = (b - b_hat) dt / k1 (0.9 per sample), the slow pole is still k0 / k1 in 1/s
    dt = 1.0 / 50.0
    assert est["velocity"][-1, 2] == pytest.approx((b[2] - ba[-1, 2]) * dt / 0.9, rel=0.05, abs=1e-7)


def _baro_jump_flight(duration: float, imu_hz: float) -> Flight:
    # hovering (network: in the air, at rest); the barometer's altitude jumps by +1 m at 5 s
    fl = synthetic_flight(
        duration=duration,
        imu_hz=imu_hz,
        ground_s=1.0,
        moving=False,
        baro_offset=lambda t: np.where(t > 5.0, 1.0, 0.0),
    )
    net = fl["network"]
    return fl.with_stream(
        Stream(
            "network",
            net.t,
            {**net.fields, "on_ground_probability": np.where(net.t > 1.0, 0.0, 1.0)},
            net.specs,
        )
    )


@pytest.mark.parametrize(
    "gain_units, imu_hz, duration, transient",
    [
        # gains per sample at 400 Hz: k2 = 4 1/s pulls the position 0.89 of the way to the jump
        # first, then the bias's modes (0.21 and 3.8 1/s) take it: -0.96 m at 20 s (measured)
        ("per_sample", 400.0, 90.0, 0.95),
        # gains per second: the position moves at most 0.19 m (measured), the bias takes ~2000 s
        ("per_second", 50.0, 2500.0, 0.6),
    ],
)
def test_printed_barometer_bias_absorbs_an_offset(gain_units, imu_hz, duration, transient):
    """The paper's equations as printed: the second-order bias takes a barometer jump."""
    fl = _baro_jump_flight(duration, imu_hz)
    cfg = dataclasses.replace(CFG, gain_units=gain_units, **PRINTED)
    est = run_observer(fl, cfg)
    assert not est["on_ground"][-1]
    # a +1 m altitude reads as z_b = -1 m; the bias takes it (b_b -> -1 m), the position does not
    assert est["baro_bias"][-1] == pytest.approx(-1.0, abs=0.05)
    assert abs(est["position"][-1, 2]) < 0.05
    # ... and the position moved at most a fraction of the jump on the way
    assert np.max(np.abs(est["position"][:, 2])) < transient
    # the same jump without the barometer leaves everything alone
    nob = run_observer(fl, dataclasses.replace(cfg, use_baro=False))
    assert np.max(np.abs(nob["position"][:, 2])) < 1e-6


def test_first_order_barometer_bias_keeps_the_height_on_the_barometer():
    """The default reading (first-order b_b, b_a on the combined acceleration): the barometer
    anchors the height, so a jump of its altitude moves the position; the velocity estimator's
    vertical bias b_w takes the disagreement with the network (at rest) meanwhile and returns to
    zero. Measured at 400 Hz: -0.86 m at 1 s after the jump, overshoot to -1.13 m, -0.9998 m at
    119 s, b_b and b_w within 3 mm of zero and V_z 3 mm/s at the end (slowest mode 0.042 1/s)."""
    fl = _baro_jump_flight(120.0, 400.0)
    est = run_observer(fl, CFG)
    assert not est["on_ground"][-1]
    assert est["position"][-1, 2] == pytest.approx(-1.0, abs=0.01)
    assert np.max(np.abs(est["position"][:, 2])) < 1.2
    assert abs(est["baro_bias"][-1]) < 0.01
    assert abs(est["velocity"][-1, 2]) < 0.01
    assert abs(est["velocity_bias"][-1, 2]) < 0.01
    nob = run_observer(fl, dataclasses.replace(CFG, use_baro=False))
    assert np.max(np.abs(nob["position"][:, 2])) < 1e-6


@pytest.mark.parametrize(
    "gain_units,reading", [("per_sample", {}), ("per_sample", PRINTED), ("per_second", PRINTED)]
)
def test_streaming_equals_bulk(gain_units, reading):
    fl = synthetic_flight(
        duration=20.0,
        accel_bias=lambda t: np.tile([0.05, -0.02, 0.1], (len(t), 1)),
        gyro_bias=(0.002, -0.001, 0.003),
    )
    cfg = dataclasses.replace(CFG, gain_units=gain_units, **reading)
    bulk = run_observer(fl, cfg)
    inputs = observer_inputs(fl, cfg)
    obs = AIOObserver(flight_initial_state(fl, cfg, inputs), cfg)
    events = [(t, 0, k) for k, t in enumerate(inputs.t_net)]
    events += [(t, 0, -1 - k) for k, t in enumerate(inputs.t_baro)]
    events += [(t, 1, k) for k, t in enumerate(inputs.t_imu)]
    rows = []
    for t, kind, k in sorted(events):
        if kind == 1:
            rows.append(obs.imu(t, inputs.accel[k], inputs.gyro[k], inputs.mag[k]))
        elif k >= 0:
            obs.network(t, inputs.net_vb[k], inputs.net_acc[k], inputs.net_pg[k])
        else:
            obs.baro(t, inputs.pressure[-1 - k])
    for name in bulk.fields:
        streamed = np.concatenate([r[name] for r in rows])
        if streamed.dtype == bool:
            assert np.array_equal(streamed, bulk[name])
        else:
            np.testing.assert_allclose(streamed, bulk[name], rtol=0, atol=1e-9, err_msg=name)


def test_attitude_filter_converges_from_a_wrong_attitude_and_estimates_the_gyro_bias():
    bias = np.array([0.01, -0.02, 0.015])  # rad/s (0.6-1.1 deg/s)
    # at rest, tilted by ~25 deg and turned by ~35 deg; the filter starts 20 deg (roll), 15 deg
    # (pitch) and 40 deg (yaw) off with no gyro bias estimate. Default gains: a double pole at
    # alpha9 / 2 = 0.05 1/s, so ~20 s per e-fold once the errors are small
    fl = synthetic_flight(duration=200.0, imu_hz=100.0, gyro_bias=bias, q0=(0.9, 0.1, 0.2, 0.3), moving=False)
    cfg = CFG
    good = flight_initial_state(fl, cfg, observer_inputs(fl, cfg))
    wrong = Rotation.from_euler("ZYX", [40.0, -15.0, 20.0], degrees=True) * Rotation.from_quat(
        good.q, scalar_first=True
    )
    init = InitialState(
        wrong.as_quat(scalar_first=True),
        np.zeros(3),
        good.accel_bias,
        good.mag_reference_ned,
        good.baro_reference_pa,
        good.baro_reference_k,
        good.position,
    )
    t, rows, _ = run_observer_rows(fl, cfg, init=init)
    tr = fl["truth"]
    err = np.abs(attitude_errors_deg(rows[:, 0:4], tr["q"]))
    assert err[0].max() > 15.0
    assert err[t > 180.0].max() < 0.3
    np.testing.assert_allclose(gyro_bias_from_rows(rows)[-1], bias, atol=3e-4)


def test_missing_streams_give_one_clear_error():
    fl = synthetic_flight(duration=3.0).without("mag", "network")
    with pytest.raises(MissingStreamError) as info:
        run_observer(fl)
    msg = str(info.value)
    assert "mag.field" in msg and "network.velocity_body" in msg and "\n" not in msg
    assert isinstance(info.value, FlightLogError)
    # the IMU-only baseline needs neither the network nor the barometer
    run_observer(
        fl.with_stream(synthetic_flight(duration=3.0)["mag"]).without("baro"),
        dataclasses.replace(CFG, dead_reckoning=True),
        network=None,
    )


def test_pressure_altitude_is_the_one_formula():
    from sim.sensors import pressure_altitude as sim_pa

    assert sim_pa.altitude_from_pressure is altitude_from_pressure
    assert sim_pa.pressure_from_altitude is pressure_from_altitude


@pytest.mark.slow
def test_short_simulated_flight_with_truth_derived_network_has_small_drift():
    from observer import truth_network
    from sim.flight import fly
    from sim.pilots import paper_flight

    fl = fly(paper_flight(3, duration=40.0), seed=3)
    fl = fl.with_stream(truth_network(fl))
    tr = fl["truth"]
    est = run_observer(fl, position=tr["position"][0])
    ref = tr.resample(est.t)
    final = float(np.linalg.norm(est["position"][-1] - ref["position"][-1]))
    flown = float(np.sum(np.linalg.norm(np.diff(ref["position"], axis=0), axis=1)))
    # with exact network outputs the horizontal error comes from the heading error (hard-iron and
    # interference error of the magnetometer, ~1-2 deg) times the distance flown, the vertical from
    # the barometer's errors (ground effect, self-heating): bound 0.5 m + 3 % of the distance flown
    assert final < 0.5 + 0.03 * flown, (final, flown)
    imu = run_observer(fl, ObserverConfig(dead_reckoning=True), network=None, position=tr["position"][0])
    assert np.linalg.norm(imu["position"][-1] - ref["position"][-1]) > 3.0 * final
    # the status follows the truth except within the dwell of each switch
    assert np.mean(est["on_ground"] == ref["on_ground"]) > 0.99


def _in_air_update_matrix(config: ObserverConfig, dt: float = 1.0 / 400.0) -> np.ndarray:
    """The in-air observer's one-sample update of the error state (P, V, b_a, b_w, b_b, d_b: 14
    values), measured on the compiled step itself: hovering level with exact inputs, every state
    perturbed in turn (the step is affine in them, so the differences are exact)."""
    from observer import core
    from observer.aio import parameter_vector, state_vector

    level = np.array([1.0, 0.0, 0.0, 0.0])
    init = InitialState(level, np.zeros(3), np.zeros(3), M_NED, 101325.0, 288.15, np.zeros(3))
    base = state_vector(init)
    base[core.S_ON_GROUND] = 0.0
    base[core.S_HAVE_NET] = base[core.S_HAVE_BARO] = 1.0
    p = parameter_vector(config, init)
    accel = np.array([0.0, 0.0, -config.gravity])  # hovering: the specific force is -g k0
    slots = [core.S_POS + i for i in range(3)] + [core.S_VEL + i for i in range(3)]
    slots += [core.S_BA + i for i in range(3)] + [core.S_BW + i for i in range(3)] + [core.S_BB, core.S_DBB]

    def step(s):
        s = s.copy()
        core.observer_step(s, p, dt, accel)
        return s[slots]

    s0 = step(base)
    cols = []
    for k in slots:
        s = base.copy()
        s[k] += 1.0
        cols.append(step(s) - s0)
    return np.array(cols).T


@pytest.mark.parametrize("alpha", [0.0, 1.0])
def test_per_sample_in_air_loop_is_stable(alpha):
    from observer import ObserverGains

    cfg = ObserverConfig(gains=ObserverGains(alpha=alpha))  # Table I, gains per sample (default)
    assert cfg.gain_units == "per_sample"
    assert (cfg.accel_bias_in_air, cfg.baro_bias_order) == ("combined", 1)
    lam = np.linalg.eigvals(_in_air_update_matrix(cfg))
    mag = np.abs(lam)
    assert mag.max() < 1.0 + 1e-9
    # the modes at 1 are the directions no measurement sees: horizontal position (2), the
    # horizontal velocity-estimator biases (k6 = 0 there: 2), a constant vertical position offset
    # balanced by b_b (1), and the rate d_b that the first-order barometer bias does not use (1);
    # the vertical velocity and b_a in every axis decay, for alpha = 0 as for alpha = 1
    assert np.sum(mag > 1.0 - 1e-5) == 6
    decaying = np.sort(mag[mag <= 1.0 - 1e-5])
    # slowest measured: 0.999894 per sample (0.042 1/s, the horizontal b_a / V loop)
    assert decaying.max() < 1.0 - 5e-5


@pytest.mark.parametrize("alpha", [0.0, 1.0])
def test_per_sample_printed_equations_leave_a_vertical_pair(alpha):
    """The paper's equations as printed (second-order b_b, b_a acting on the IMU term only): a
    Jordan pair at 1 in the vertical loop (a constant V_z error balanced by b_w, with b_b
    ramping), and for alpha = 0 a b_a that neither acts nor moves in the air (3 modes)."""
    from observer import ObserverGains

    cfg = ObserverConfig(gains=ObserverGains(alpha=alpha), accel_bias_in_air="alpha", baro_bias_order=2)
    lam = np.linalg.eigvals(_in_air_update_matrix(cfg))
    mag = np.abs(lam)
    # no mode grows (a Jordan pair at 1 splits by ~sqrt(eps) in eigvals, hence the 1e-6)
    assert mag.max() < 1.0 + 1e-6
    n_unit = 6 + (3 if alpha == 0.0 else 0)
    assert np.sum(mag > 1.0 - 1e-5) == n_unit
    decaying = np.sort(mag[mag <= 1.0 - 1e-5])
    # slowest measured: 0.99947 per sample (0.21 1/s, a b_b mode) for alpha = 0, 0.99974 for 1
    assert decaying.max() < 1.0 - 1e-4
    if alpha == 0.0:
        # the horizontal velocity follows the velocity estimator with 1 - k3 = 0.99 per sample
        assert np.sum(np.isclose(lam, 0.99, atol=1e-9)) == 2


def test_per_second_gains_with_alpha_one_are_unstable():
    # the Routh-Hurwitz failure of the z loop (eval.odometry): Table I's gains read per second,
    # alpha = 1: a mode grows (1.000195 per sample measured, ~0.08 1/s)
    from observer import ObserverGains

    cfg = ObserverConfig(gains=ObserverGains(alpha=1.0), gain_units="per_second")
    assert np.abs(np.linalg.eigvals(_in_air_update_matrix(cfg))).max() > 1.0 + 1e-5


def test_unstable_readings_are_refused():
    fl = synthetic_flight(duration=5.0)
    with pytest.raises(FlightLogError, match="unstable"):
        run_observer(fl, dataclasses.replace(CFG, gain_units="per_second"))
    slow = synthetic_flight(duration=5.0, imu_hz=50.0)
    with pytest.raises(FlightLogError, match="50 Hz"):
        run_observer(slow, CFG)
    # the printed reading runs at 50 Hz
    assert np.isfinite(run_observer(slow, dataclasses.replace(CFG, **PRINTED))["position"]).all()


def test_unknown_gain_units_are_refused():
    fl = synthetic_flight(duration=3.0)
    with pytest.raises(FlightLogError, match="gain_units"):
        run_observer(fl, dataclasses.replace(CFG, gain_units="per_minute"))
