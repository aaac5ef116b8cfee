"""Dynamics of the simulator against analytic cases and independent computations.

* asset and parameter file agree (the binding FRD geometry, converted to FLU here by hand);
* hover with the trim command: |vertical acceleration| < 0.05 m/s^2 for 10 s (re-trimmed once a
  second at the current battery state, because the pack sags ~0.05 V over 10 s, which alone
  would give ~0.1 m/s^2: see test_hover_trim_holds_altitude);
* free fall at g (semi-implicit Euler: |z - g t^2 / 2| <= g t dt / 2), then rest on the gear;
* terminal speed under a constant horizontal body force in zero gravity: v(t) = v_t tanh(t / tau)
  with v_t = sqrt(2 F / (rho C_D A)), tau = m / sqrt(F rho C_D A / 2);
* every effect switched off contributes exactly zero; effects that only feed sensors leave the
  trajectory bit-identical;
* same seed -> bit-identical truth;
* the vectorised evaluation along the recorded trajectory equals the in-loop values, and the
  recorded accelerations satisfy Newton's and Euler's equations with the evaluated wrench;
* idle motors on the floor: the vehicle stays put;
* spinning up the counter-clockwise rotors yaws the body clockwise seen from above (+z FRD), at
  the rate Euler's equation gives from the recorded rotor torques and accelerations.
"""

from __future__ import annotations

import json
import tomllib

import mujoco
import numpy as np
import pytest

from assets import asset_path
from flightlog.errors import FormatError, ValidationError
from sim.simulator import Simulator, evaluate_effects
from sim.trim import hover_speed, hover_trim
from sim.truth import TRUTH_FIELDS
from sim.vehicle import EFFECT_SECTIONS, SimConfig, config_from_metadata, load_vehicle

T_FRD_FLU = np.diag([1.0, -1.0, -1.0])
DT = 1e-3

# fields that only depend on the rigid body and the rotors (not on the flow seen by the sensors)
DYNAMIC_FIELDS = (
    "position",
    "velocity",
    "acceleration",
    "q",
    "angular_velocity",
    "angular_acceleration",
    "rotor_speed",
    "rotor_thrust",
    "rotor_torque",
    "rotor_induced_velocity",
    "battery_voltage",
    "battery_current",
    "battery_soc",
    "on_ground",
)


def _manoeuvre_command(c0: np.ndarray):
    def fn(t: float, sim: Simulator) -> np.ndarray:
        return c0 + np.array([0.03 * np.sin(20 * t), -0.02 * np.sin(15 * t), 0.025 * np.cos(12 * t), -0.01])

    return fn


def _gust_vehicle():
    return load_vehicle(
        overrides={
            "wind": {
                "mode": "gust",
                "mean": [1.0, 0.5, 0.0],
                "gust_amplitude": [1.5, -1.0, 0.5],
                "gust_start": 0.05,
                "gust_duration": 0.2,
            }
        }
    )


def _run_manoeuvre(config: SimConfig, duration: float = 0.25, seed: int = 3):
    """Low over the floor (CoM 0.25 m), rotors at hover speed, differential commands, yawed."""
    sim = Simulator(config)
    sim.reset(seed, position_ned=(0.0, 0.0, -0.25), rotor_speed=hover_speed(config), yaw=0.4)
    return sim.run(_manoeuvre_command(hover_trim(config)), duration)["truth"]


@pytest.fixture(scope="module")
def gust_config() -> SimConfig:
    return SimConfig.from_effects_spec("+wind", vehicle=_gust_vehicle())


@pytest.fixture(scope="module")
def manoeuvre(gust_config):
    return _run_manoeuvre(gust_config)


# ------------------------------------------------------------------ asset and parameters
def test_asset_geometry_matches_vehicle_params():
    veh = load_vehicle()
    with open(asset_path("quadrotor.toml"), "rb") as fh:
        raw = tomllib.load(fh)["vehicle"]
    m = mujoco.MjModel.from_xml_path(str(asset_path("quadrotor.xml")))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    body = m.body("quadrotor").id
    assert m.body_mass[body] == pytest.approx(raw["mass"])
    np.testing.assert_allclose(m.body_inertia[body], raw["inertia"])
    np.testing.assert_allclose(m.body_ipos[body], 0.0)
    assert m.opt.timestep == pytest.approx(1e-3)
    assert m.opt.density == 0.0 and m.opt.viscosity == 0.0
    for i, p in enumerate(raw["rotor_positions_frd"]):
        np.testing.assert_allclose(m.site(f"rotor{i}").pos, T_FRD_FLU @ p, atol=1e-12)
        np.testing.assert_allclose(d.site(f"rotor{i}").xmat.reshape(3, 3)[:, 2], [0, 0, 1], atol=1e-12)
    for j, (p, a) in enumerate(zip(raw["anemometer_positions_frd"], raw["anemometer_axes_frd"], strict=True)):
        np.testing.assert_allclose(m.site(f"anem{j}").pos, T_FRD_FLU @ p, atol=1e-12)
        # the site z axis is the channel axis (body frame at identity pose = world)
        np.testing.assert_allclose(d.site(f"anem{j}").xmat.reshape(3, 3)[:, 2], T_FRD_FLU @ a, atol=1e-9)
    np.testing.assert_allclose(m.site("imu").pos, T_FRD_FLU @ raw["imu_position_frd"], atol=1e-12)
    np.testing.assert_allclose(m.site("baro").pos, T_FRD_FLU @ raw["baro_position_frd"], atol=1e-12)
    # A2 sits inside rotor 0's disc at 0.67 R, 3 cm below it (binding geometry)
    hub, a2 = np.array(raw["rotor_positions_frd"][0]), np.array(raw["anemometer_positions_frd"][2])
    assert np.hypot(*(a2 - hub)[:2]) / veh.rotor.radius == pytest.approx(0.67, abs=0.01)
    assert (a2 - hub)[2] == pytest.approx(0.03)
    # only the feet collide, and their lowest points sit gear_height below the CoM
    colliding = [
        g for g in range(m.ngeom) if m.geom_bodyid[g] == body and (m.geom_contype[g] or m.geom_conaffinity[g])
    ]
    assert len(colliding) == 4
    for g in colliding:
        assert m.geom_pos[g, 2] - m.geom_size[g, 0] == pytest.approx(-raw["gear_height"])


def test_toml_documents_every_effect_parameter():
    """The toml lists every effect parameter, at the value of the effect module's default.

    The effect modules and the toml describe the same platform; when a default changes in a
    module, the toml (with its source comment) must follow, and this test says where.
    """
    import dataclasses

    with open(asset_path("quadrotor.toml"), "rb") as fh:
        raw = tomllib.load(fh)
    may_omit = {"wind": {"sigma", "length"}}  # None defaults: TOML has no null
    for section, cls in EFFECT_SECTIONS.items():
        table = raw.get(section, {})
        for f in dataclasses.fields(cls):
            if f.name in may_omit.get(section, set()):
                continue
            assert f.name in table, f"[{section}] lacks {f.name}"
            value = tuple(table[f.name]) if isinstance(table[f.name], list) else table[f.name]
            where = f"[{section}] {f.name}: toml {value!r}, module default {f.default!r}"
            if isinstance(f.default, (float, tuple)):
                assert value == pytest.approx(f.default, rel=1e-12), where
            else:
                assert value == f.default, where


def test_load_vehicle_overrides_and_errors(tmp_path):
    veh = load_vehicle(overrides={"mass": 0.6, "motor": {"tau_up": 0.05}})
    assert veh.mass == 0.6 and veh.motor.tau_up == 0.05
    assert veh.motor.tau_down == load_vehicle().motor.tau_down
    np.testing.assert_allclose(veh.rotor_positions_flu[0], [0.075, -0.075, 0.03])
    with pytest.raises(ValidationError, match="massa"):
        load_vehicle(overrides={"massa": 0.6})
    with pytest.raises(ValidationError, match="tau_upp"):
        load_vehicle(overrides={"motor": {"tau_upp": 0.03}})
    with pytest.raises(ValidationError, match="inertia"):
        load_vehicle(overrides={"inertia": [1e-3, 1e-3, 5e-3]})  # violates the triangle inequality
    with pytest.raises(FormatError, match="not found"):
        load_vehicle(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle\nmass = ")
    with pytest.raises(FormatError, match="bad.toml"):
        load_vehicle(bad)


def test_effects_spec_and_metadata_round_trip():
    default = SimConfig()
    assert default.effects["wind"] is False and default.effects["ground_effect"] is True
    cfg = SimConfig.from_effects_spec("-ground_effect, +wind")
    assert cfg.effects["ground_effect"] is False and cfg.effects["wind"] is True
    assert all(cfg.effects[k] == v for k, v in default.effects.items() if k not in ("ground_effect", "wind"))
    none = SimConfig.from_effects_spec("none:dynamics,+rotor_inflow")
    assert none.on("rotor_inflow") and not none.on("motor_lag")
    with pytest.raises(ValidationError, match="ground_efect"):
        SimConfig.from_effects_spec("-ground_efect")
    meta = cfg.to_metadata()
    text = json.dumps(meta, allow_nan=False)
    assert meta["effects"]["wind"]["on"] is True
    assert meta["effects"]["motor_lag"]["params"]["tau_up"] == cfg.vehicle.motor.tau_up
    back = config_from_metadata(json.loads(text))
    assert back.vehicle == cfg.vehicle
    assert back.effects == cfg.effects
    assert back.physics_rate_hz == cfg.physics_rate_hz


def test_bad_commands_and_state_raise():
    sim = Simulator(SimConfig())
    with pytest.raises(ValidationError, match="reset"):
        sim.step(np.zeros(4))
    sim.reset(0)
    with pytest.raises(ValidationError, match="command"):
        sim.step(np.zeros(3))
    with pytest.raises(ValidationError, match="command"):
        sim.step(np.array([0.1, np.nan, 0.1, 0.1]))
    with pytest.raises(ValidationError, match="position_ned"):
        sim.reset(0, position_ned=(0.0, 1.0))


# ------------------------------------------------------------------ hover
@pytest.mark.slow
def test_hover_trim_holds_altitude():
    """10 s at 20 m with the trim command, re-trimmed each second at the current battery state.

    The sag of the 3S pack over 10 s of hover (~5.5 A: 1 % of charge, the RC branch charging)
    lowers the bus voltage by ~0.05 V, which with a single trim grows the vertical acceleration to
    ~0.1 m/s^2 by the end; re-trimmed every second the drift within a second stays ~0.01 m/s^2.
    ``downwash`` / ``ground_flow`` only feed the sensors (test_flow_effects_leave_trajectory...),
    so they are off here to keep the run short.
    """
    cfg = SimConfig.from_effects_spec("-downwash,-ground_flow")
    veh = cfg.vehicle
    sim = Simulator(cfg)
    sim.reset(0, position_ned=(0.0, 0.0, -20.0), rotor_speed=hover_speed(cfg))
    state: dict = {"second": -1, "command": None}

    def retrim(t: float, s: Simulator) -> np.ndarray:
        second = int(np.floor(t + 1e-9))
        if second != state["second"]:
            state["second"] = second
            state["command"] = hover_trim(cfg, soc=s.soc, v_rc=s.polarisation_voltage)
        return state["command"]

    truth = sim.run(retrim, 10.0)["truth"]
    assert len(truth) == 10000
    a_z = truth["acceleration"][:, 2]
    assert np.max(np.abs(a_z)) < 0.05
    # the trim balances the weight: total thrust at the start equals m g (the multirotor image
    # model still adds 1e-5 of thrust at 20 m, z / R = 315)
    assert truth["rotor_thrust"][0].sum() == pytest.approx(veh.mass * veh.gravity, rel=3e-5)
    # the pack did sag (the re-trim is needed), and the attitude stayed level
    assert truth["battery_voltage"][0] - truth["battery_voltage"][-1] > 0.02
    assert np.max(np.abs(truth["q"][:, 1:3])) < 1e-6
    assert np.max(np.abs(truth["position"][:, :2])) < 1e-6


def test_hover_trim_respects_voltage():
    cfg = SimConfig()
    full = hover_trim(cfg, battery_voltage=12.6)
    low = hover_trim(cfg, battery_voltage=11.1)
    assert np.all(full == full[0]) and low[0] > full[0]  # a lower voltage needs a larger command


# ------------------------------------------------------------------ free fall and rest
def test_free_fall_then_rest_on_gear():
    cfg = SimConfig.from_effects_spec("-parasitic_drag")
    veh = cfg.vehicle
    g, h0 = veh.gravity, 1.5
    sim = Simulator(cfg)
    sim.reset(0, position_ned=(0.0, 0.0, -h0), yaw=1.0)
    truth = sim.run(lambda t, s: np.zeros(4), 1.3)["truth"]
    t, h = truth.t, truth["height"]
    first = int(np.argmax(truth["on_ground"]))
    t_contact = np.sqrt(2.0 * (h0 - veh.gear_height) / g)
    assert abs(t[first] - t_contact) <= 2 * DT
    fall = slice(0, first)
    # semi-implicit Euler lags the analytic parabola by g t dt / 2 at most
    np.testing.assert_array_less(
        np.abs(h[fall] - (h0 - 0.5 * g * t[fall] ** 2)), 0.5 * g * t[fall] * DT + 1e-9
    )
    np.testing.assert_allclose(truth["acceleration"][fall], np.tile([0.0, 0.0, g], (first, 1)), atol=1e-9)
    # at rest on the gear: no rebound, no motion, on the floor
    assert np.max(h[first:]) <= veh.gear_height + 1e-3
    last = t > t[-1] - 0.3
    assert np.max(np.abs(truth["velocity"][last])) < 1e-3
    assert np.max(np.abs(h[last] - veh.gear_height)) < 1e-3
    assert truth["on_ground"][last].all()
    assert np.max(np.abs(truth["position"][:, :2])) < 1e-3


def test_idle_on_floor_stays_put():
    cfg = SimConfig()
    veh = cfg.vehicle
    for command in (0.0, 0.12):  # motors off, then spinning slowly above the ESC idle
        sim = Simulator(cfg)
        sim.reset(0, yaw=0.7)
        truth = sim.run(lambda t, s, c=command: np.full(4, c), 0.6)["truth"]
        if command > 0:
            assert truth["rotor_speed"][-1].min() > 100.0  # the rotors do turn
            assert truth["rotor_thrust"][-1].sum() < 0.2 * veh.mass * veh.gravity
        settled = truth.t > 0.05
        assert truth["on_ground"][settled].all()
        assert np.max(np.abs(truth["position"][:, :2])) < 1e-4
        assert np.max(np.abs(truth["height"] - veh.gear_height)) < 1e-3
        assert np.max(np.abs(truth["velocity"][settled])) < 1e-3
        yaw = 2.0 * np.arctan2(truth["q"][:, 3], truth["q"][:, 0])
        assert np.max(np.abs(yaw - 0.7)) < 1e-4


# ------------------------------------------------------------------ terminal speed
def test_terminal_velocity_horizontal_push():
    """Zero gravity, rotors stopped, constant force along body x: the tanh law of quadratic drag.

    A light vehicle (0.05 kg) shortens the time constant to 0.43 s so 3 s reach the steady speed.
    """
    veh = load_vehicle(overrides={"gravity": 0.0, "mass": 0.05})
    cfg = SimConfig(vehicle=veh)
    force, yaw = 2.0, 0.3
    sim = Simulator(cfg)
    sim.reset(0, position_ned=(0.0, 0.0, -50.0), yaw=yaw)
    sim.external_force_frd[:] = (force, 0.0, 0.0)
    truth = sim.run(lambda t, s: np.zeros(4), 3.0)["truth"]
    cda = veh.drag.cd_x * veh.drag.area_x
    v_t = np.sqrt(2.0 * force / (veh.rho * cda))
    tau = veh.mass / np.sqrt(0.5 * veh.rho * cda * force)
    v_air = truth["air_velocity"]
    np.testing.assert_allclose(v_air[:, 0], v_t * np.tanh(truth.t / tau), atol=2e-3 * v_t)
    assert v_air[-1, 0] == pytest.approx(v_t, rel=1e-3)
    np.testing.assert_allclose(v_air[:, 1:], 0.0, atol=1e-9)
    # heading yaw: the NED velocity points along (cos yaw, sin yaw, 0)
    np.testing.assert_allclose(
        truth["velocity"][-1], v_t * np.array([np.cos(yaw), np.sin(yaw), 0.0]), rtol=1e-3, atol=1e-6
    )


def test_linear_drag_gives_an_exponential_approach():
    """Zero gravity, rotors stopped, no quadratic drag, a linear drag ``c`` along body y and a
    constant push ``F``: ``v(t) = F / c (1 - exp(-c t / m))``."""
    drag = {"cd_x": 0.0, "cd_y": 0.0, "cd_z": 0.0, "linear_y": 0.1}
    veh = load_vehicle(overrides={"gravity": 0.0, "mass": 0.05, "drag": drag})
    sim = Simulator(SimConfig(vehicle=veh))
    sim.reset(0, position_ned=(0.0, 0.0, -50.0), yaw=0.0)
    sim.external_force_frd[:] = (0.0, 0.2, 0.0)
    truth = sim.run(lambda t, s: np.zeros(4), 2.0)["truth"]
    v = truth["air_velocity"][:, 1]
    np.testing.assert_allclose(v, 2.0 * (1.0 - np.exp(-2.0 * truth.t)), atol=2e-3)
    np.testing.assert_allclose(truth["air_velocity"][:, [0, 2]], 0.0, atol=1e-9)


# ------------------------------------------------------------------ effects off are zero
def test_switched_off_effects_contribute_zero(manoeuvre, gust_config):
    on = evaluate_effects(manoeuvre, gust_config)
    # the manoeuvre exercises every term (so that the checks below could fail)
    assert np.abs(on["drag_force"]).max() > 1e-3
    assert on["rotor_h_force"].max() > 1e-3
    assert np.abs(on["ground_ratio"] - 1.0).max() > 0.01
    assert np.abs(on["induced_flow"]).max() > 1.0
    assert np.abs(on["baro_pressure_disturbance"]).max() > 0.01
    off = {
        name: evaluate_effects(manoeuvre, gust_config.with_effects(**{name: False}))
        for name in ("parasitic_drag", "rotor_drag", "ground_effect", "downwash", "ground_flow")
    }
    assert np.array_equal(off["parasitic_drag"]["drag_force"], np.zeros_like(on["drag_force"]))
    assert np.array_equal(off["rotor_drag"]["rotor_h_force"], np.zeros_like(on["rotor_h_force"]))
    assert np.array_equal(off["ground_effect"]["ground_ratio"], np.ones_like(on["ground_ratio"]))
    assert np.array_equal(off["ground_flow"]["baro_pressure_disturbance"], np.zeros(len(manoeuvre)))
    both = evaluate_effects(
        manoeuvre, gust_config.with_effects(downwash=False, ground_flow=False, airframe_flow=False)
    )
    assert np.array_equal(both["induced_flow"], np.zeros_like(on["induced_flow"]))
    # far from the floor the ground flow is exactly nothing
    high = {k: manoeuvre[k].copy() for k in manoeuvre.fields}
    high["position"][:, 2] -= 100.0
    far = evaluate_effects(high, gust_config)
    only_downwash = evaluate_effects(high, gust_config.with_effects(ground_flow=False))
    np.testing.assert_array_equal(far["ground_ratio"] > 1.0 + 1e-6, False)
    np.testing.assert_allclose(far["induced_flow"], only_downwash["induced_flow"], atol=1e-12)


def test_wind_off_gives_zero_wind_and_same_trajectory():
    wind_cfg = SimConfig.from_effects_spec("+wind", vehicle=_gust_vehicle())
    windy = _run_manoeuvre(wind_cfg, duration=0.15)
    calm = _run_manoeuvre(wind_cfg.with_effects(wind=False), duration=0.15)
    assert np.abs(windy["wind"]).max() > 1.0
    assert np.array_equal(calm["wind"], np.zeros_like(calm["wind"]))
    # wind switched on with mode "off" is the same as no wind, bit for bit
    still = _run_manoeuvre(SimConfig.from_effects_spec("+wind"), duration=0.15)
    assert still.equals(calm)


def test_flow_effects_leave_trajectory_bit_identical(manoeuvre, gust_config):
    no_flow = _run_manoeuvre(gust_config.with_effects(downwash=False, ground_flow=False, airframe_flow=False))
    assert np.array_equal(no_flow["induced_flow"], np.zeros_like(no_flow["induced_flow"]))
    assert np.array_equal(no_flow["baro_pressure_disturbance"], np.zeros(len(no_flow)))
    for key in DYNAMIC_FIELDS:
        assert np.array_equal(no_flow[key], manoeuvre[key]), key


def test_battery_sag_and_motor_lag_off():
    cfg = SimConfig.from_effects_spec("-battery_sag,-motor_lag,-downwash,-ground_flow")
    truth = _run_manoeuvre(cfg, duration=0.1)
    # off: the constant full-charge voltage of the 3S pack, 3 x 4.20 V
    np.testing.assert_allclose(truth["battery_voltage"], 12.6, rtol=1e-12)
    assert np.all(truth["battery_voltage"] == truth["battery_voltage"][0])
    ev = evaluate_effects(truth, cfg)
    # no lag: the next speed is the commanded speed (computed here from the recorded state)
    np.testing.assert_allclose(truth["rotor_speed"][1:], ev["commanded_speed"][:-1], rtol=1e-9)
    assert truth["battery_soc"][-1] < truth["battery_soc"][0]  # the charge still drains


# ------------------------------------------------------------------ determinism
def test_same_seed_bit_identical_truth():
    veh = load_vehicle(overrides={"wind": {"mode": "dryden", "mean": [2.0, 0.0, 0.0]}})
    cfg = SimConfig.from_effects_spec("+wind,-downwash,-ground_flow", vehicle=veh)

    def fly(seed: int):
        sim = Simulator(cfg)
        sim.reset(seed, position_ned=(0.0, 0.0, -5.0), rotor_speed=hover_speed(cfg))
        return sim.run(_manoeuvre_command(hover_trim(cfg)), 0.1)

    a, b, c = fly(7), fly(7), fly(8)
    assert a.equals(b)
    assert a["truth"].equals(b["truth"])
    assert not np.array_equal(a["truth"]["wind"], c["truth"]["wind"])
    assert a.metadata["seed"] == 7 and a.metadata["source"] == "sim"
    # the flight's metadata rebuilds the configuration it was generated with
    back = config_from_metadata(json.loads(json.dumps(a.metadata)))
    assert back.vehicle == cfg.vehicle and back.effects == cfg.effects


def test_truth_stream_contract(manoeuvre):
    n = len(manoeuvre)
    for key, (spec, trailing) in TRUTH_FIELDS.items():
        assert key in manoeuvre, key
        assert manoeuvre.specs[key] == spec
        shape = manoeuvre[key].shape[1:]
        assert len(shape) == len(trailing) and all(
            t is None or s == t for s, t in zip(shape, trailing, strict=True)
        )
    assert manoeuvre["induced_flow"].shape == (n, 4, 3)
    np.testing.assert_allclose(np.linalg.norm(manoeuvre["q"], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.diff(manoeuvre.t), DT, atol=1e-12)
    # kinematic consistency of the recorded clock: V_{k+1} = V_k + a_k dt (the integrator's update)
    np.testing.assert_allclose(
        np.diff(manoeuvre["velocity"], axis=0), manoeuvre["acceleration"][:-1] * DT, atol=1e-12
    )
    # the vertical anemometers under rotors 0 and 1 see the slipstream downwards (+z FRD)
    assert np.all(manoeuvre["induced_flow"][:, 2:, 2] > 1.0)


# ------------------------------------------------------------------ vectorised = in-loop
def test_vectorised_evaluation_matches_loop(manoeuvre, gust_config):
    ev = evaluate_effects(manoeuvre, gust_config)
    assert not manoeuvre["on_ground"].any()
    np.testing.assert_allclose(ev["air_velocity"], manoeuvre["air_velocity"], atol=1e-12)
    # the rotor solver stops on a batch-wide criterion: agreement to its tolerance
    np.testing.assert_allclose(ev["rotor_thrust"], manoeuvre["rotor_thrust"], rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(ev["rotor_torque"], manoeuvre["rotor_torque"], rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(ev["rotor_induced_velocity"], manoeuvre["rotor_induced_velocity"], atol=1e-6)
    np.testing.assert_allclose(ev["induced_flow"], manoeuvre["induced_flow"], atol=1e-6)
    np.testing.assert_allclose(
        ev["baro_pressure_disturbance"], manoeuvre["baro_pressure_disturbance"], atol=1e-6
    )
    np.testing.assert_allclose(ev["battery_current"], manoeuvre["battery_current"], rtol=1e-9)
    np.testing.assert_allclose(ev["rotor_speed_next"][:-1], manoeuvre["rotor_speed"][1:], rtol=1e-8)
    # Newton and Euler: MuJoCo integrated exactly the wrench that the effects give
    np.testing.assert_allclose(ev["acceleration"], manoeuvre["acceleration"], atol=1e-6)
    np.testing.assert_allclose(ev["angular_acceleration"], manoeuvre["angular_acceleration"], atol=1e-5)
    assert np.abs(manoeuvre["angular_acceleration"]).max() > 1.0  # the manoeuvre does rotate
    # the in-plane rotor force opposes each hub's in-plane air velocity (FRD: v_a + omega x r)
    veh = gust_config.vehicle
    hub = manoeuvre["air_velocity"][:, None, :] + np.cross(
        manoeuvre["angular_velocity"][:, None, :], np.asarray(veh.rotor_positions_frd)[None]
    )
    v_ip = hub[..., :2]
    f_ip = ev["rotor_force"][..., :2]
    speed_ip = np.linalg.norm(v_ip, axis=-1)
    np.testing.assert_allclose(np.sum(f_ip * v_ip, axis=-1), -ev["rotor_h_force"] * speed_ip, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(f_ip, axis=-1), ev["rotor_h_force"], atol=1e-12)
    # thrust along body -z FRD
    np.testing.assert_allclose(ev["rotor_force"][..., 2], -manoeuvre["rotor_thrust"], rtol=1e-6, atol=1e-8)


# ------------------------------------------------------------------ yaw reaction
@pytest.mark.parametrize(("pair", "sign"), [((0, 1), 1.0), ((2, 3), -1.0)])
def test_spin_up_yaw_reaction_direction(pair, sign):
    """Zero gravity, only one diagonal pair commanded: the body yaws against the rotors' spin.

    CCW rotors (0, 1) -> clockwise seen from above -> positive yaw rate about +z FRD. Rotor drag
    is off so the only yaw moment is the reaction, and the Euler equation about z is exact
    (omega and the rotor momentum both along z): I_zz r' = sum_i s_i (Q_i + J Omega_i').
    """
    veh = load_vehicle(overrides={"gravity": 0.0})
    cfg = SimConfig.from_effects_spec("-rotor_drag,-downwash,-ground_flow", vehicle=veh)
    sim = Simulator(cfg)
    sim.reset(0, position_ned=(0.0, 0.0, -50.0))
    command = np.zeros(4)
    command[list(pair)] = 0.5
    truth = sim.run(lambda t, s: command, 0.15)["truth"]
    rate = truth["angular_velocity"]
    assert sign * rate[-1, 2] > 1.0
    np.testing.assert_allclose(rate[:, :2], 0.0, atol=1e-9)
    speed = truth["rotor_speed"]
    omega_dot = np.diff(speed, axis=0) / DT
    # about +z FRD the reaction of rotor i is +s_i (Q_i + J Omega_i') (s = +1 counter-clockwise)
    reaction = veh.spin_array * (truth["rotor_torque"][:-1] + veh.motor.rotor_inertia * omega_dot)
    expected = reaction.sum(axis=1) / veh.inertia[2]
    np.testing.assert_allclose(truth["angular_acceleration"][:-1, 2], expected, rtol=1e-9, atol=1e-9)
