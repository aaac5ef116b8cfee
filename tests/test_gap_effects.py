"""The candidate effects of the gap diagnosis (issue 17, items 1 and 9) and the kernel's extension
point they use (``sim/effects/extension.py``), each against an analytic case; switched off, every
default flight stays bit-identical."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from flightlog.errors import ValidationError
from flightlog.resample import resample_field
from sim import kernel
from sim.effects import extension
from sim.flight import fly
from sim.pilots import FlightScript, Hover, ManualPilot
from sim.sensors import SensorSuiteParams, simulate_sensors
from sim.simulator import EffectFlags, Simulator, dynamics_terms, quat_to_matrix
from sim.vehicle import SimConfig, config_from_metadata, load_vehicle

DYNAMICS = (
    "rotor_thrust_loss",
    "com_offset",
    "added_mass",
    "rotor_imbalance",
    "overhead_downwash",
    "payload_pendulum",
)
SENSOR_ERRORS = ("imu_scale_bias", "baro_offset_lag", "anemometer_gain_offset", "clock_offset")
NEW = DYNAMICS + SENSOR_ERRORS


def hover_script(duration: float = 6.0, height: float = 1.0) -> FlightScript:
    return FlightScript(
        Hover(start=(0.0, 0.0, -height), duration=duration), ground_before=2.0, arm_at=0.5, ground_after=0.5
    )


def config_with(name: str, **params) -> SimConfig:
    vehicle = load_vehicle(overrides={name: params} if params else None)
    return SimConfig(vehicle=vehicle).with_effects(**{name: True})


def wake_config(t_start: float, t_end: float, **params) -> SimConfig:
    """The overhead wake 2.5 m above the 1 m hover point over ``[t_start, t_end]`` (0.3 s ramps)."""
    return config_with(
        "overhead_downwash", position_ned=[0.0, 0.0, -3.5], t_start=t_start, t_end=t_end, ramp=0.3, **params
    )


def steady(flight, script: FlightScript, field: str, span: float = 1.3) -> np.ndarray:
    """Mean of a truth field over the last ``span`` s of the hover before the landing."""
    tr = flight["truth"]
    sel = (tr.t > script.land_at - span - 0.2) & (tr.t < script.land_at - 0.2)
    return np.asarray(tr[field])[sel].mean(axis=0)


# ------------------------------------------------------------------ registry and switches
def test_every_new_effect_is_listed_off_with_units():
    out = subprocess.run(
        [sys.executable, "-m", "eval.cli", "effects", "--json"], capture_output=True, text=True, check=False
    )
    if out.returncode != 0 or not out.stdout.strip():
        out = subprocess.run(["aio", "effects", "--json"], capture_output=True, text=True, check=True)
    listed = json.loads(out.stdout)
    entries = listed["effects"] if isinstance(listed, dict) else listed
    by_name = {e["name"]: e for e in entries}
    for name in NEW:
        e = by_name[name]
        assert e["default_on"] is False
        assert e["params"], name
        for p in e["params"]:
            assert p["unit"] is not None and p["unit_from"] == "declared", (name, p)
    for name in DYNAMICS:
        assert by_name[name]["group"] == "dynamics"
        assert name in extension.extra_names()


def test_switched_off_flights_are_bit_identical():
    script = FlightScript(
        Hover(start=(0.0, 0.0, -0.6), duration=1.0), ground_before=2.0, arm_at=0.5, ground_after=1.0
    )
    default = fly(script, seed=7)
    off = SimConfig().with_effects(**{n: False for n in NEW})
    explicit = fly(script, config=off, seed=7)
    for name in default.streams:
        a, b = default[name], explicit[name]
        assert np.array_equal(a.t, b.t), name
        for k in a.fields:
            assert np.asarray(a[k]).tobytes() == np.asarray(b[k]).tobytes(), (name, k)
    # nothing of the extension point is packed or added when every extension effect is off
    flags = EffectFlags.from_config(SimConfig())
    assert flags.extra == ()
    blob, offsets = kernel.kernel_params(SimConfig().vehicle, kernel.flow_switches(flags), flags.extra)
    extra = blob[offsets[2 * kernel.P_EXTRA] : offsets[2 * kernel.P_EXTRA + 1]]
    assert extra.shape == (extension.N_EXTRA,) and not extra.any()
    v = SimConfig().vehicle
    assert extension.rigid_body(v, ()) == (v.mass, tuple(v.inertia))
    # the default metadata names the new effects (off) and the vehicle carries no extra tables
    meta = SimConfig().to_metadata()
    assert all(meta["effects"][n]["on"] is False for n in NEW)
    assert not set(NEW) & set(meta["vehicle"])


def test_parameters_travel_with_the_vehicle_and_metadata():
    cfg = config_with("rotor_thrust_loss", thrust_loss=[0.0, 0.25, 0.0, 0.0])
    p = cfg.effect_params("rotor_thrust_loss")
    assert p.thrust_loss == (0.0, 0.25, 0.0, 0.0) and p.torque_loss == pytest.approx(
        (0.0, 1.0 / 3.0, 0.0, 0.0)
    )
    back = config_from_metadata(json.loads(json.dumps(cfg.to_metadata())))
    assert back.vehicle == cfg.vehicle and back.on("rotor_thrust_loss")
    assert back.vehicle.extra_params("com_offset") == cfg.vehicle.extra_params("com_offset")  # defaults
    with pytest.raises(ValidationError, match="unknown parameter"):
        load_vehicle(overrides={"com_offset": {"offset": [0.0, 0.0, 0.0]}})
    spec = SimConfig.from_effects_spec("+rotor_thrust_loss,+imu_scale_bias")
    assert spec.on("rotor_thrust_loss") and spec.on("imu_scale_bias") and not spec.on("com_offset")


# ------------------------------------------------------------------ the kernel terms, exactly
def _terms(config: SimConfig, n: int = 3, omega: float = 1100.0, time=None):
    rng = np.random.default_rng(3)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    pos = np.column_stack([rng.normal(0, 0.05, n), rng.normal(0, 0.05, n), np.full(n, 1.0)])
    vel = rng.normal(0, 0.5, (n, 3))
    rates = rng.normal(0, 0.5, (n, 3))
    speeds = omega + rng.normal(0, 30, (n, 4))
    flags = EffectFlags.from_config(config)
    args = (
        pos,
        quat_to_matrix(q),
        vel,
        rates,
        speeds,
        np.zeros((n, 3)),
        np.full((n, 4), 0.4),
        np.full(n, 12.0),
        1e-3,
    )
    return dynamics_terms(config.vehicle, flags, *args, time=time), args


def test_rotor_loss_scales_the_rotor_loads_exactly():
    base, _ = _terms(SimConfig())
    cfg = config_with("rotor_thrust_loss", thrust_loss=[0.0, 0.0, 0.2, 0.0], torque_loss=[0.0, 0.0, 0.3, 0.0])
    on, _ = _terms(cfg)
    assert np.array_equal(on["thrust"], base["thrust"] * np.array([1.0, 1.0, 0.8, 1.0]))
    assert np.array_equal(on["torque"], base["torque"] * np.array([1.0, 1.0, 0.7, 1.0]))
    assert np.array_equal(on["air_velocity"], base["air_velocity"])


def test_com_offset_and_imbalance_moments_exactly():
    d = np.array([0.01, -0.004, 0.002])  # FRD
    base, args = _terms(SimConfig())
    on, _ = _terms(config_with("com_offset", offset_frd=list(d)))
    d_flu = d * np.array([1.0, -1.0, -1.0])
    f_total = base["rotor_force"].sum(axis=1) + base["drag_force"]
    np.testing.assert_allclose(
        on["moment"] - base["moment"], np.cross(-d_flu, f_total), rtol=1e-12, atol=1e-12
    )
    np.testing.assert_array_equal(on["force"], base["force"])
    # imbalance on rotor 1 at blade angle 0.7 rad: m e Omega^2 along (cos, sin) in the rotor plane (FLU)
    u, phase = 3e-7, 0.7
    on, _ = _terms(config_with("rotor_imbalance", unbalance=[0.0, u, 0.0, 0.0], phase=[0.0, phase, 0.0, 0.0]))
    w = args[4][:, 1]
    f = np.column_stack([u * w**2 * math.cos(phase), u * w**2 * math.sin(phase), np.zeros_like(w)])
    np.testing.assert_allclose(on["force"] - base["force"], f, rtol=1e-9, atol=1e-12)
    r1 = SimConfig().vehicle.rotor_positions_flu[1]
    np.testing.assert_allclose(on["moment"] - base["moment"], np.cross(r1, f), rtol=1e-9, atol=1e-12)


def _jet_reference(p, x_ned, t):
    """Independent evaluation of the overhead vehicle's wake (sim/effects/overhead_downwash.py)."""
    v_h = math.sqrt(p["mass"] * 9.80665 / (2 * 1.225 * p["disc_area"]))
    u_j, r_w = 2 * v_h, math.sqrt(p["disc_area"] / math.pi / 2)
    z = x_ned[2] - p["position_ned"][2]  # depth below the source (NED down)
    if z <= 0:
        return 0.0
    core = 5.8 * 2 * r_w
    u_c = u_j if z <= core else u_j * core / z
    r_h = max(r_w, 0.094 * z)
    r2 = (x_ned[0] - p["position_ned"][0]) ** 2 + (x_ned[1] - p["position_ned"][1]) ** 2
    g = np.clip((t - p["t_start"]) / p["ramp"], 0, 1) * np.clip((p["t_end"] - t) / p["ramp"], 0, 1)
    return g * u_c * math.exp(-math.log(2) * r2 / r_h**2)


def test_overhead_downwash_adds_the_wake_to_the_air_velocity():
    p = {
        "position_ned": [0.1, -0.05, -3.0],
        "mass": 0.8,
        "disc_area": 0.05,
        "t_start": 1.0,
        "t_end": 3.0,
        "ramp": 0.5,
    }
    cfg = config_with("overhead_downwash", **p)
    times = np.array([0.5, 1.25, 2.0, 2.9])
    base, args = _terms(SimConfig(), n=4, time=times)
    on, _ = _terms(cfg, n=4, time=times)
    pos_w, rot = args[0], args[1]
    for i, t in enumerate(times):
        x_ned = (pos_w[i, 1], pos_w[i, 0], -pos_w[i, 2])
        w = _jet_reference(p, x_ned, t)
        # the air moves down by w (world -z): the body's air velocity gains R^T (0, 0, +w)
        np.testing.assert_allclose(
            on["air_velocity"][i] - base["air_velocity"][i], rot[i].T @ [0, 0, w], atol=1e-9
        )
    assert _jet_reference(p, (0.1, -0.05, -1.0), 2.0) > 3.0  # a strong wake at 2 m below the source
    # beyond the potential core, centreline decay 1/z; nothing above the source
    assert _jet_reference(p, (0.1, -0.05, -0.0), 2.0) == pytest.approx(
        _jet_reference(p, (0.1, -0.05, -1.5), 2.0) / 2
    )
    far, _ = _terms(
        config_with("overhead_downwash", **{**p, "position_ned": [0.0, 0.0, 0.0]}), n=4, time=times
    )
    assert np.array_equal(far["air_velocity"], base["air_velocity"])


def test_payload_hangs_with_its_weight_at_the_attachment():
    m_p, r_a = 0.08, np.array([0.01, 0.0, 0.04])  # FRD
    cfg = config_with("payload_pendulum", mass=m_p, length=0.4, attachment_frd=list(r_a))
    n = 3
    rng = np.random.default_rng(4)
    q = rng.normal(size=(n, 4)) * [4, 0.3, 0.3, 1]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    rot = quat_to_matrix(q)
    pos = np.tile([0.0, 0.0, 1.5], (n, 1))
    args = (
        pos,
        rot,
        np.zeros((n, 3)),
        np.zeros((n, 3)),
        np.full((n, 4), 1100.0),
        np.zeros((n, 3)),
        np.full((n, 4), 0.4),
        np.full(n, 12.0),
        1e-3,
    )
    base = dynamics_terms(SimConfig().vehicle, EffectFlags.from_config(SimConfig()), *args)
    on = dynamics_terms(cfg.vehicle, EffectFlags.from_config(cfg), *args)
    g = cfg.vehicle.gravity
    # at rest the cable carries the payload's weight: m_p g straight down (world), at r_a
    f_body = np.einsum("nji,j->ni", rot, [0.0, 0.0, -m_p * g])
    np.testing.assert_allclose(on["force"] - base["force"], f_body, atol=1e-9)
    r_flu = r_a * [1.0, -1.0, -1.0]
    np.testing.assert_allclose(on["moment"] - base["moment"], np.cross(r_flu, f_body), atol=1e-9)


def test_payload_pendulum_in_hover_the_rotors_carry_both_masses():
    script = hover_script(duration=6.0)
    m_p = 0.05
    flight = fly(script, config=config_with("payload_pendulum", mass=m_p, length=0.3), seed=1)
    v = SimConfig().vehicle
    total = steady(flight, script, "rotor_thrust", span=2.0).sum()
    base = steady(fly(script, seed=1), script, "rotor_thrust", span=2.0).sum()
    assert total / base == pytest.approx((v.mass + m_p) / v.mass, rel=0.005)
    # it lands and ends on the floor (the payload rests there first)
    assert flight["truth"]["on_ground"][-1]


# ------------------------------------------------------------------ closed loop: trim at hover
def test_rotor_thrust_loss_trim_in_hover():
    script = hover_script()
    f = 0.2
    flight = fly(
        script,
        config=config_with("rotor_thrust_loss", thrust_loss=[0, 0, f, 0], torque_loss=[0, 0, f, 0]),
        seed=1,
    )
    thrust = steady(flight, script, "rotor_thrust")
    speed = steady(flight, script, "rotor_speed")
    # equal thrust and torque loss (Q / T unchanged): every rotor carries a quarter of the weight
    # (roll, pitch and yaw balance), the damaged one driven faster to do it: T ~ Omega^2
    np.testing.assert_allclose(thrust, thrust.mean(), rtol=0.01)
    assert speed[2] / np.mean(speed[[0, 1, 3]]) == pytest.approx(math.sqrt(1 / (1 - f)), rel=0.02)
    # with another torque loss, the yaw balance sum_k s_k Q_k = 0 with Q_k = kappa_k T_k,
    # kappa_2 = kappa (1 - fQ) / (1 - fT), keeps the diagonal pairs equal (roll and pitch) and gives
    # T_ccw / T_cw = (T_0 + T_1) / (T_2 + T_3) = (1 + (1 - fQ) / (1 - fT)) / 2
    fq = 0.05
    flight = fly(
        script,
        config=config_with("rotor_thrust_loss", thrust_loss=[0, 0, f, 0], torque_loss=[0, 0, fq, 0]),
        seed=1,
    )
    thrust = steady(flight, script, "rotor_thrust")
    ratio = (thrust[0] + thrust[1]) / (thrust[2] + thrust[3])
    assert ratio == pytest.approx((1 + (1 - fq) / (1 - f)) / 2, rel=0.01)


def test_com_offset_splits_the_hover_thrust_by_the_moment_balance():
    script = hover_script()
    dx = 0.012
    flight = fly(script, config=config_with("com_offset", offset_frd=[dx, 0.0, 0.0]), seed=1)
    thrust = steady(flight, script, "rotor_thrust")
    arm = abs(SimConfig().vehicle.rotor_positions_frd[0][0])
    front, rear = thrust[0] + thrust[2], thrust[1] + thrust[3]  # quad-x: 0, 2 front; 1, 3 rear
    assert front / rear == pytest.approx((arm + dx) / (arm - dx), rel=0.01)


def test_added_mass_raises_the_hover_thrust_to_the_new_weight():
    script = hover_script()
    v = SimConfig().vehicle
    dm = 0.1
    base = steady(fly(script, seed=1), script, "rotor_thrust").sum()
    cfg = config_with("added_mass", mass=dm)
    flight = fly(script, config=cfg, seed=1)
    assert steady(flight, script, "rotor_thrust").sum() / base == pytest.approx(
        (v.mass + dm) / v.mass, rel=0.003
    )
    assert base == pytest.approx(v.mass * v.gravity, rel=0.005)
    sim = Simulator(cfg)
    assert sim.model.body_mass[sim._body] == pytest.approx(v.mass + dm)  # noqa: SLF001
    np.testing.assert_allclose(
        sim.model.body_inertia[sim._body], np.add(v.inertia, cfg.effect_params("added_mass").inertia)
    )  # noqa: SLF001


def test_rotor_imbalance_shakes_the_body_at_the_rotor_frequency():
    script = hover_script(duration=3.0)
    u = 4e-7
    flight = fly(script, config=config_with("rotor_imbalance", unbalance=[u, 0, 0, 0]), seed=1)
    tr = flight["truth"]
    sel = (tr.t > script.land_at - 1.2) & (tr.t < script.land_at - 0.2)
    t = tr.t[sel]
    omega = np.asarray(tr["rotor_speed"])[sel, 0]
    acc = np.asarray(tr["acceleration"])[sel, :2]
    psi = np.cumsum(omega) * (t[1] - t[0])  # the blade angle, up to a constant phase
    # complex amplitude of the horizontal acceleration on the blade angle: |F| / m = u Omega^2 / m
    amp = 2 * abs(np.mean(acc[:, 0] * np.exp(-1j * psi)))
    expected = u * np.mean(omega**2) / SimConfig().vehicle.mass
    assert amp == pytest.approx(expected, rel=0.15)
    # rotor 0 turns counter-clockwise seen from above: in NED (north, east) the force turns as
    # exp(-i psi), so (a_n + i a_e) exp(+i psi) is steady with magnitude |F| / m
    z = (acc[:, 0] + 1j * acc[:, 1]) * np.exp(1j * psi)
    assert abs(np.mean(z)) == pytest.approx(expected, rel=0.15)
    # without the effect there is no such line
    quiet = fly(script, seed=1)["truth"]
    acc0 = np.asarray(quiet["acceleration"])[sel, 0]
    assert 2 * abs(np.mean(acc0 * np.exp(-1j * psi))) < 0.1 * expected


def test_overhead_downwash_in_flight_pushes_the_commands_up_during_its_span():
    script = hover_script(duration=5.0)
    plan_start = script.land_at - 5.0
    cfg = wake_config(plan_start + 1.5, plan_start + 4.0)
    flight = fly(script, config=cfg, seed=1)
    tr = flight["truth"]
    cmd = np.asarray(tr["motor_command"]).mean(axis=1)
    before = cmd[(tr.t > plan_start + 0.5) & (tr.t < plan_start + 1.2)].mean()
    during = cmd[(tr.t > plan_start + 2.5) & (tr.t < plan_start + 3.8)].mean()
    assert during > before * 1.03
    # the truth's air velocity carries the wake (down in NED: + z), the wind stays ambient
    air = np.asarray(tr["air_velocity"])
    in_span = (tr.t > plan_start + 2.5) & (tr.t < plan_start + 3.8)
    assert np.all(np.asarray(tr["wind"]) == 0.0)
    q = np.asarray(tr["q"])[in_span]
    # air velocity in FRD of a still body in a downward flow w: R^T (V - w e_down) ~ -w e_down (body)
    assert np.mean(air[in_span, 2]) < -1.0 and q.shape[0] > 0


def test_wake_turbulence_modes_have_the_asked_statistics():
    """Random Fourier modes (extension.pack_turbulence): unit variance, the rotors' correlation
    rho, and over many draws the autocorrelation exp(-tau / T) (one draw of 24 modes scatters)."""
    T, rho = 0.05, 0.4
    t = np.arange(0.0, 400.0, 0.002)
    lags = (0.05, 0.15)
    acf = {lag: [] for lag in lags}
    var, corr = [], []
    for seed in range(30):
        x = np.zeros(extension.N_EXTRA)
        extension.pack_turbulence(x, 0.25, T, rho, seed)
        xi = np.array([[extension.jet_turbulence(x, k, tt) for tt in t] for k in range(4)])
        var.append(xi.var(axis=1))
        corr.append(np.corrcoef(xi)[np.triu_indices(4, 1)])
        for lag in lags:
            n = int(round(lag / 0.002))
            acf[lag].append(np.mean(xi[:, :-n] * xi[:, n:]) / np.mean(xi * xi))
    # a mode slower than the record is not averaged out in one draw: the spread, not the mean
    assert np.mean(var) == pytest.approx(1.0, abs=0.05) and np.min(var) > 0.6
    assert np.mean(corr) == pytest.approx(rho, abs=0.05)
    for lag in lags:
        assert np.mean(acf[lag]) == pytest.approx(math.exp(-lag / T), abs=0.05)
    with pytest.raises(ValueError, match="turbulence"):
        extension.pack_turbulence(np.zeros(extension.N_EXTRA), 0.25, 0.0, rho, 0)


def _gyro_band(flight, t0: float, t1: float) -> np.ndarray:
    from scipy.signal import butter, sosfiltfilt

    imu = flight["imu"]
    fs = 1.0 / np.median(np.diff(imu.t))
    g = sosfiltfilt(butter(4, [5.0, 20.0], "bandpass", fs=fs, output="sos"), np.asarray(imu["gyro"]), axis=0)
    sel = (imu.t > t0) & (imu.t < t1)
    return np.sqrt(np.mean(g[sel] ** 2, axis=0))


def test_wake_turbulence_rolls_and_pitches_the_vehicle_in_its_span_only():
    """Hover 2.5 m under the wake: with turbulence the gyro's 5-20 Hz band rises in roll and pitch
    during the span (the rotors' thrust differences), not in yaw, and not outside the span;
    the steady wake alone leaves it as it is."""
    script = hover_script(duration=8.0)
    start = script.land_at - 8.0
    out = {}
    for ti in (0.0, 0.25):
        cfg = wake_config(start + 3.0, start + 7.5, turbulence_intensity=ti)
        f = fly(script, config=cfg, seed=1)
        tr = f["truth"]
        rate = np.asarray(tr["angular_velocity"])[tr.t < start + 3.0]
        out[ti] = (_gyro_band(f, start + 0.5, start + 2.5), _gyro_band(f, start + 3.5, start + 7.3), rate)
    (before0, inside0, rate0), (before1, inside1, rate1) = out[0.0], out[0.25]
    assert np.array_equal(rate0, rate1)  # the same flight until the span
    assert np.all(inside0[:2] < 1.5 * before0[:2])
    assert np.all(inside1[:2] > 4.0 * before1[:2])
    assert inside1[2] < 2.0 * before1[2]


# ------------------------------------------------------------------ sensor errors
@pytest.fixture(scope="module")
def manual_truth():
    script = FlightScript(
        ManualPilot(3, arena=(6.0, 6.0, 3.0), duration=4.0, start=(0.0, 0.0, -1.0)),
        ground_before=2.0, arm_at=0.5, ground_after=0.5,
    )  # fmt: skip
    return fly(script, seed=3)["truth"]


def _sensors(truth, *names, **params):
    p = SensorSuiteParams()
    for n in names:
        p = p.with_effect(n, True)
    if params:
        p = SensorSuiteParams(errors_on=(*p.errors_on, *params), errors=tuple(params.items()))
    return simulate_sensors(truth, p, seed=5)


def test_imu_and_anemometer_gain_offset_exact(manual_truth):
    from sim.sensors.anemometer_gain_offset import AnemometerGainOffsetParams
    from sim.sensors.imu_scale_bias import ImuScaleBiasParams

    ip = ImuScaleBiasParams(
        accel_scale=(0.02, -0.01, 0.0),
        gyro_scale=(0.0, 0.01, 0.03),
        accel_bias=(0.1, 0, -0.2),
        gyro_bias=(0.01, 0, 0),
    )
    ap = AnemometerGainOffsetParams(gain=(0.9, 1.1, 1.0, 1.0), offset=(0.0, 0.0, 0.2, -0.1))
    off = _sensors(manual_truth)
    on = _sensors(manual_truth, imu_scale_bias=ip, anemometer_gain_offset=ap)
    assert on.metadata["effects"]["imu_scale_bias"] and not off.metadata["effects"]["imu_scale_bias"]
    np.testing.assert_allclose(
        on["imu"]["accel"],
        off["imu"]["accel"] * (1 + np.array(ip.accel_scale)) + ip.accel_bias,
        rtol=0,
        atol=1e-12,
    )
    np.testing.assert_allclose(
        on["imu"]["gyro"],
        off["imu"]["gyro"] * (1 + np.array(ip.gyro_scale)) + ip.gyro_bias,
        rtol=0,
        atol=1e-12,
    )
    np.testing.assert_allclose(
        on["anemometer"]["flow"], off["anemometer"]["flow"] * ap.gain + ap.offset, rtol=0, atol=1e-12
    )
    np.testing.assert_array_equal(on["baro"]["pressure"], off["baro"]["pressure"])
    # the attitude estimate is the flight controller's from the erroneous IMU
    assert not np.array_equal(on["attitude"]["q"], off["attitude"]["q"])


def test_baro_offset_and_lag_against_the_exact_first_order_filter(manual_truth):
    from scipy.signal import lfilter

    from sim.sensors.baro_offset_lag import BaroOffsetLagParams

    bp = BaroOffsetLagParams(offset=-40.0, time_constant=0.08)
    off = _sensors(manual_truth)["baro"]
    on = _sensors(manual_truth, baro_offset_lag=bp)["baro"]
    x = np.asarray(off["pressure"])
    dt = np.diff(off.t)
    assert np.allclose(dt, dt[0])
    a = math.exp(-dt[0] / bp.time_constant)
    y, _ = lfilter([1 - a], [1, -a], x[1:], zi=[a * x[0]])
    np.testing.assert_allclose(on["pressure"], np.concatenate([[x[0]], y]) + bp.offset, rtol=0, atol=1e-6)
    # chunked (the streaming suite) and whole-stream application agree
    from sim.sensors.baro_offset_lag import make_baro_offset_lag

    tr1, tr2 = make_baro_offset_lag(bp), make_baro_offset_lag(bp)
    whole = tr1(off.t, {"pressure": x})[1]["pressure"]
    parts = [tr2(off.t[i : i + 37], {"pressure": x[i : i + 37]})[1]["pressure"] for i in range(0, x.size, 37)]
    np.testing.assert_array_equal(whole, np.concatenate(parts))


def test_clock_offset_cross_correlation_lag_equals_the_offset(manual_truth):
    from sim.sensors.clock_offset import ClockOffsetParams

    dt_off = 0.035
    off = _sensors(manual_truth)["imu"]
    on = _sensors(manual_truth, clock_offset=ClockOffsetParams(stream="imu", offset=dt_off))["imu"]
    np.testing.assert_allclose(on.t - off.t, dt_off, atol=1e-12)
    grid = np.arange(off.t[0] + 0.2, off.t[-1] - 0.2, 1e-3)
    a = resample_field(off.t, np.asarray(off["gyro"])[:, 0], grid, "linear")
    b = resample_field(on.t, np.asarray(on["gyro"])[:, 0], grid, "linear")
    a, b = a - a.mean(), b - b.mean()
    lags = np.arange(-80, 81)
    xc = [np.dot(a[max(0, -k) : a.size - max(0, k)], b[max(0, k) : b.size - max(0, -k)]) for k in lags]
    assert lags[int(np.argmax(xc))] * 1e-3 == pytest.approx(dt_off, abs=1.5e-3)


def test_sensor_error_switch_reaches_the_flight():
    script = FlightScript(
        Hover(start=(0.0, 0.0, -0.6), duration=0.5), ground_before=2.0, arm_at=0.5, ground_after=0.5
    )
    base = fly(script, seed=2)
    on = fly(script, config=SimConfig.from_effects_spec("+imu_scale_bias"), seed=2)
    from sim.sensors.imu_scale_bias import ImuScaleBiasParams

    p = ImuScaleBiasParams()
    np.testing.assert_allclose(
        on["imu"]["accel"], base["imu"]["accel"] * (1 + np.array(p.accel_scale)) + p.accel_bias, atol=1e-12
    )
    np.testing.assert_array_equal(on["truth"]["position"], base["truth"]["position"])
    # the flight's metadata records the error and its parameters; a default flight has none
    assert on.metadata["effects"]["imu_scale_bias"]["on"] is True
    assert on.metadata["sensors"]["sensors"]["errors"]["imu_scale_bias"]["accel_bias"] == list(p.accel_bias)
    assert "errors" not in base.metadata["sensors"]["sensors"]
