"""Physics checks of the aerodynamic effects against analytic cases and independent computations.

Rotor (BEMT): momentum-theory hover, climb and forward-flight relations, the vortex-ring fit,
exact profile-drag H-force and torque, linear blade-element theory in climb, a quadrature
re-implementation of the blade-element integral. Ground effect: the image formulas. Drag: the
quadratic law and its inverse. Induced flow: the actuator-disc axis profile, the sink-disc field
against direct integration, wake skew geometry, floor outwash. Wind: Dryden statistics and the
1-cos gust. Every switch off gives exactly zero (or exactly one).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.optimize import brentq

from flightlog.errors import FlightLogError, ValidationError
from flightlog.frames import flu_from_frd
from sim.effects import drag, ground_effect, induced_flow, rotor, wind
from sim.effects.registry import EFFECTS

RHO = 1.225
P = rotor.RotorParams()  # default solver: the precomputed table
P_EXACT = rotor.RotorParams(solver="exact")  # pinned where a test checks the exact solver itself
AREA = math.pi * P.radius**2
HOVER_OMEGA = 1117.0  # rad/s, about the hover speed of the 0.5 kg vehicle

ROTORS_FLU = flu_from_frd(
    np.array([[0.075, 0.075, -0.03], [-0.075, -0.075, -0.03], [0.075, -0.075, -0.03], [-0.075, 0.075, -0.03]])
)
ANEMOMETERS_FLU = flu_from_frd(
    np.array([[0.0, 0.0, -0.08], [0.0, 0.0, -0.10], [0.045, 0.045, 0.0], [-0.045, -0.045, 0.0]])
)
LEVEL_DOWN = np.array([0.0, 0.0, -1.0])


# ============================================================================ helpers
def independent_blade_element(
    omega: float, v_axial: float, v_i: float, p: rotor.RotorParams
) -> tuple[float, float]:
    """Axial-flight blade-element thrust and torque by adaptive quadrature (scipy.quad).

    Written from the formulas of the rotor module docstring, independently of its Gauss grid.
    """
    r0 = p.root_cutout * p.radius

    def section(r: float) -> tuple[float, float]:
        frac = (r - r0) / (p.radius - r0)
        c = p.chord_root + (p.chord_tip - p.chord_root) * frac
        theta = p.pitch_root + (p.pitch_tip - p.pitch_root) * frac
        u_t, u_p = omega * r, v_axial + v_i
        w = math.hypot(u_t, u_p)
        alpha = theta - math.atan2(u_p, u_t)
        alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
        x = p.lift_slope * (alpha - p.alpha_zero_lift) / p.cl_max
        cl = p.cl_max * x / (1.0 + x**4) ** 0.25 * math.cos(max(abs(alpha) - math.pi / 2, 0.0)) ** 2
        s = 0.5 * (1 + math.tanh((abs(alpha - p.alpha_zero_lift) - p.alpha_stall) / p.stall_width))
        cd = (1 - s) * (p.cd0 + p.cd2 * (alpha - p.alpha_min_drag) ** 2) + s * (
            p.cd0 + 2 * math.sin(alpha) ** 2
        )
        if p.tip_loss:
            sin_phi = abs(v_i) / math.hypot(v_i, u_t)
            f = p.n_blades * (p.radius - r) / (2 * r * max(sin_phi, 1e-9))
            cl *= 2 / math.pi * math.acos(math.exp(-min(f, 700.0)))
        q = 0.5 * RHO * c * w
        return q * (cl * u_t - cd * u_p), q * (cl * u_p + cd * u_t) * r

    thrust = p.n_blades * quad(lambda r: section(r)[0], r0, p.radius, limit=200, epsabs=1e-10)[0]
    torque = p.n_blades * quad(lambda r: section(r)[1], r0, p.radius, limit=200, epsabs=1e-12)[0]
    return thrust, torque


def glauert_climb_ratio(x: np.ndarray) -> np.ndarray:
    """Momentum theory v_i / v_h in climb (x = V_c / v_h >= 0)."""
    return -x / 2 + np.sqrt(x**2 / 4 + 1)


def leishman_vrs_ratio(x: np.ndarray) -> np.ndarray:
    """Leishman's (2006) descent fit divided by kappa, end-corrected to meet momentum theory."""
    kappa, k1, k2, k3, k4 = 1.15, -1.125, -1.372, -1.718, -0.655

    def fit(z):
        return (kappa + k1 * z + k2 * z**2 + k3 * z**3 + k4 * z**4) / kappa

    return fit(x) + 0.5 * x * (fit(-2.0) - 1.0)


# ============================================================================ rotor
def test_static_coefficients_in_published_range():
    ct0, cq0 = rotor.static_coefficients(P)
    cp0 = 2 * math.pi * cq0
    figure_of_merit = ct0**1.5 / (math.sqrt(math.pi / 2) * cp0)
    # UIUC static data of small propellers (Brandt & Selig 2011): C_T ~ 0.08-0.13, C_P ~ 0.04-0.07
    assert 0.08 <= ct0 <= 0.13
    assert 0.035 <= cp0 <= 0.07
    assert 0.45 <= figure_of_merit <= 0.75
    # the coefficients do not depend on the rotor speed (no Reynolds effects)
    f = rotor.rotor_forces(np.array([300.0, 2000.0]), 0.0, 0.0, RHO, P)
    np.testing.assert_allclose(
        rotor.thrust_coefficient(f.thrust, [300.0, 2000.0], RHO, P.radius), ct0, rtol=1e-6
    )


def test_hover_of_the_paper_vehicle_is_plausible():
    weight_per_rotor = 0.5 * 9.80665 / 4
    omega = brentq(lambda o: rotor.rotor_forces(o, 0.0, 0.0, RHO, P).thrust - weight_per_rotor, 200.0, 4000.0)
    rpm = omega * 60 / (2 * math.pi)
    assert 8000 < rpm < 16000  # 5-inch propellers on ~0.5 kg quadrotors hover at 8-16 krpm


@pytest.mark.parametrize("p", [P, P_EXACT], ids=["table", "exact"])
@pytest.mark.parametrize("omega", [300.0, 800.0, 1117.0, 2000.0])
def test_hover_induced_velocity_is_momentum_theory(omega, p):
    f = rotor.rotor_forces(omega, 0.0, 0.0, RHO, p)
    v_h = math.sqrt(f.thrust / (2 * RHO * AREA))
    assert f.induced_velocity == pytest.approx(v_h, rel=0.03)
    assert f.induced_velocity == pytest.approx(
        rotor.hover_induced_velocity(f.thrust, RHO, P.radius), rel=1e-6
    )


@pytest.mark.parametrize("p", [P, P_EXACT], ids=["table", "exact"])
@pytest.mark.parametrize("v_axial", [-2.0, 0.0, 3.0])
def test_thrust_and_torque_equal_independent_blade_element_quadrature(v_axial, p):
    f = rotor.rotor_forces(HOVER_OMEGA, v_axial, 0.0, RHO, p)
    thrust, torque = independent_blade_element(HOVER_OMEGA, v_axial, float(f.induced_velocity), P)
    assert float(f.thrust) == pytest.approx(thrust, rel=2e-3)
    assert float(f.torque) == pytest.approx(torque, rel=2e-3)


def independent_axial_solution(omega: float, v_axial: float, p: rotor.RotorParams) -> float:
    """Thrust of the BE(quadrature) = 2 rho A v (V_c + v) balance solved with brentq (V_c >= 0)."""

    def balance(v: float) -> float:
        return independent_blade_element(omega, v_axial, v, p)[0] - 2 * RHO * AREA * v * (v_axial + v)

    v = brentq(balance, 1e-6, 30.0)
    return independent_blade_element(omega, v_axial, v, p)[0]


@pytest.mark.parametrize("p", [P, P_EXACT], ids=["table", "exact"])
def test_climb_follows_bemt_consistent_momentum_relation(p):
    """T(V_c)/T(0) equals an independent solution of BE(quadrature) = 2 rho A v (V_c + v)."""
    climb = np.array([0.5, 1.0, 2.0, 4.0, 6.0])
    f = rotor.rotor_forces(HOVER_OMEGA, climb, 0.0, RHO, p)
    f0 = rotor.rotor_forces(HOVER_OMEGA, 0.0, 0.0, RHO, p)
    assert np.all(np.diff(np.r_[f0.thrust, f.thrust]) < 0)  # thrust falls with climb speed
    t0_ref = independent_axial_solution(HOVER_OMEGA, 0.0, P)
    for vc, t_model in zip(climb, f.thrust, strict=True):
        t_ref = independent_axial_solution(HOVER_OMEGA, float(vc), P)
        assert t_model / f0.thrust == pytest.approx(t_ref / t0_ref, rel=3e-3)
    # induced velocity on the momentum-theory climb curve, v_h from the thrust at that speed
    v_h = np.sqrt(f.thrust / (2 * RHO * AREA))
    np.testing.assert_allclose(f.induced_velocity / v_h, glauert_climb_ratio(climb / v_h), rtol=0.01)


@pytest.mark.parametrize("solver", ["table", "exact"])
def test_climb_matches_linear_blade_element_theory(solver):
    """Small-angle rotor (linear lift, no drag or tip loss): closed-form T(V_c) of classical theory."""
    p = rotor.RotorParams(
        solver=solver,
        chord_root=0.01,
        chord_tip=0.01,
        pitch_root=math.radians(10.0),
        pitch_tip=math.radians(6.0),
        alpha_zero_lift=0.0,
        cl_max=1e3,
        cd0=0.0,
        cd2=0.0,
        alpha_stall=10.0,
        tip_loss=False,
        n_elements=24,
    )
    omega = 3000.0
    r0, big_r = p.root_cutout * p.radius, p.radius
    k = p.n_blades * 0.5 * RHO * p.chord_root * p.lift_slope

    def pitch(r):
        return p.pitch_root + (p.pitch_tip - p.pitch_root) * (r - r0) / (big_r - r0)

    t_a = k * omega**2 * quad(lambda r: pitch(r) * r * r, r0, big_r)[0]  # T = T_a - T_b (V_c + v)
    t_b = k * omega * (big_r**2 - r0**2) / 2
    a2 = 2 * RHO * AREA
    for vc in [0.0, 2.0, 5.0, 10.0]:
        b = a2 * vc + t_b
        v = (-b + math.sqrt(b * b - 4 * a2 * (t_b * vc - t_a))) / (2 * a2)
        t_lin = t_a - t_b * (vc + v)
        f = rotor.rotor_forces(omega, vc, 0.0, RHO, p)
        assert float(f.thrust) == pytest.approx(t_lin, rel=0.03)
        assert float(f.induced_velocity) == pytest.approx(v, rel=0.03)


@pytest.mark.parametrize("p", [P, P_EXACT], ids=["table", "exact"])
def test_descent_is_finite_bounded_and_continuous(p):
    f0 = rotor.rotor_forces(HOVER_OMEGA, 0.0, 0.0, RHO, p)
    v_h = float(f0.induced_velocity)
    vc = np.linspace(-3.0, 0.0, 301) * v_h
    f = rotor.rotor_forces(HOVER_OMEGA, vc, 0.0, RHO, p)
    for a in (f.thrust, f.torque, f.induced_velocity, f.h_force):
        assert np.all(np.isfinite(a))
    assert np.all(f.thrust > 0.3 * f0.thrust) and np.all(f.thrust < 3.0 * f0.thrust)
    assert np.all(f.induced_velocity > 0) and np.all(f.induced_velocity < 3.0 * v_h)
    # continuity: steps of 0.01 v_h change thrust and induced velocity by little
    assert np.max(np.abs(np.diff(f.thrust))) < 0.02 * f0.thrust
    assert np.max(np.abs(np.diff(f.induced_velocity))) < 0.05 * v_h
    # the induced velocity peaks in the vortex-ring state
    assert f.induced_velocity.max() > 1.5 * v_h


@pytest.mark.parametrize("p", [P, P_EXACT], ids=["table", "exact"])
def test_vortex_ring_and_windmill_states_follow_their_curves(p):
    vc = np.array([-12.0, -9.0, -6.0, -3.0, -1.0, -25.0, -40.0])
    f = rotor.rotor_forces(HOVER_OMEGA, vc, 0.0, RHO, p)
    v_h = np.sqrt(f.thrust / (2 * RHO * AREA))
    x = vc / v_h
    ratio = f.induced_velocity / v_h
    vrs = (x > -2) & (x < 0)
    windmill = x < -2
    assert vrs.sum() >= 3 and windmill.sum() >= 1
    np.testing.assert_allclose(ratio[vrs], leishman_vrs_ratio(x[vrs]), rtol=5e-3)
    np.testing.assert_allclose(
        ratio[windmill], -x[windmill] / 2 - np.sqrt(x[windmill] ** 2 / 4 - 1), rtol=5e-3
    )


@pytest.mark.parametrize("p", [P, P_EXACT], ids=["table", "exact"])
def test_forward_flight_tends_to_glauert_high_speed_limit(p):
    speeds = np.array([2.0, 5.0, 10.0, 20.0, 30.0])
    f = rotor.rotor_forces(HOVER_OMEGA, 0.0, speeds, RHO, p)
    # Glauert: v_i = T / (2 rho A sqrt(V^2 + v_i^2)) at every speed ...
    np.testing.assert_allclose(
        f.induced_velocity,
        f.thrust / (2 * RHO * AREA * np.sqrt(speeds**2 + f.induced_velocity**2)),
        rtol=1e-5,
    )
    # ... and v_i -> T / (2 rho A V) at high advance ratio
    limit = f.thrust / (2 * RHO * AREA * speeds)
    err = np.abs(f.induced_velocity / limit - 1)
    assert np.all(np.diff(err) < 0) and err[-1] < 0.01
    assert np.all(np.diff(f.h_force) > 0) and np.all(f.h_force > 0)
    np.testing.assert_allclose(f.advance_ratio, speeds / (HOVER_OMEGA * P.radius))


@pytest.mark.parametrize("solver, rtol", [("exact", 1e-9), ("table", 1e-5)])
def test_profile_h_force_and_torque_are_exact_for_a_lift_free_blade(solver, rtol):
    """Untwisted, lift-free constant-chord blade: H and Q have closed forms (uniform c_d0).

    The exact solver integrates them to rounding; the table reproduces the (linear, quadratic)
    dependence on the advance ratio to its interpolation error.
    """
    p = rotor.RotorParams(
        solver=solver,
        chord_root=0.012,
        chord_tip=0.012,
        pitch_root=0.0,
        pitch_tip=0.0,
        lift_slope=0.0,
        alpha_zero_lift=0.0,
        cd2=0.0,
        alpha_min_drag=0.0,
        tip_loss=False,
    )
    omega, c, cd0, nb = 1000.0, 0.012, p.cd0, p.n_blades
    r0, big_r = p.root_cutout * p.radius, p.radius
    speeds = np.array([0.0, 2.0, 5.0, 9.0])  # below omega r0 = 9.5 m/s: no reverse flow
    f = rotor.rotor_forces(omega, 0.0, speeds, RHO, p)
    h_exact = nb * 0.5 * RHO * c * cd0 * 1.5 * omega * speeds * (big_r**2 - r0**2) / 2
    q_exact = (
        nb
        * 0.5
        * RHO
        * c
        * cd0
        * (omega**2 * (big_r**4 - r0**4) / 4 + speeds**2 / 2 * (big_r**2 - r0**2) / 2)
    )
    np.testing.assert_allclose(f.h_force, h_exact, rtol=rtol, atol=1e-15)
    np.testing.assert_allclose(f.torque, q_exact, rtol=rtol)
    np.testing.assert_allclose(f.thrust, 0.0, atol=1e-12)


def test_zero_rotor_speed_gives_zeros_not_nan():
    f = rotor.rotor_forces(
        np.zeros(4), np.array([0.0, -5.0, 5.0, 0.0]), np.array([0.0, 3.0, 0.0, 10.0]), RHO, P
    )
    for a in (f.thrust, f.torque, f.h_force, f.induced_velocity, f.inflow_ratio, f.advance_ratio):
        assert np.all(a == 0.0)
    f_off = rotor.rotor_forces(0.0, 1.0, 1.0, RHO, P, inflow_on=False)
    assert f_off.thrust == 0.0 and f_off.induced_velocity == 0.0


def test_inflow_off_is_static_law():
    ct0, cq0 = rotor.static_coefficients(P)
    omega = np.array([500.0, 1117.0, 1117.0, 1500.0])
    f = rotor.rotor_forces(
        omega, np.array([0.0, 3.0, -3.0, 0.0]), np.array([0.0, 0.0, 5.0, 2.0]), RHO, P, inflow_on=False
    )
    n = omega / (2 * math.pi)
    np.testing.assert_allclose(f.thrust, ct0 * RHO * n**2 * (2 * P.radius) ** 4, rtol=1e-12)
    np.testing.assert_allclose(f.torque, cq0 * RHO * n**2 * (2 * P.radius) ** 5, rtol=1e-12)
    np.testing.assert_allclose(f.induced_velocity, np.sqrt(f.thrust / (2 * RHO * AREA)), rtol=1e-12)
    on = rotor.rotor_forces(omega[1], 0.0, 0.0, RHO, P)
    assert float(f.thrust[1]) == pytest.approx(float(on.thrust), rel=1e-6)
    assert f.h_force[0] == 0.0 and f.h_force[2] > 0.0


def test_ground_ratio_is_constant_power():
    base = rotor.rotor_forces(HOVER_OMEGA, 0.0, 1.0, RHO, P)
    k = 1.3
    ige = rotor.rotor_forces(HOVER_OMEGA, 0.0, 1.0, RHO, P, ground_ratio=k)
    assert float(ige.thrust) == pytest.approx(k * float(base.thrust), rel=1e-12)
    assert float(ige.induced_velocity) == pytest.approx(float(base.induced_velocity) / k, rel=1e-12)
    assert float(ige.torque) == pytest.approx(float(base.torque), rel=1e-12)
    assert float(ige.thrust * ige.induced_velocity) == pytest.approx(
        float(base.thrust * base.induced_velocity)
    )


def test_rotor_drag_off_is_exactly_zero():
    f = rotor.rotor_forces(HOVER_OMEGA, 0.0, np.array([1.0, 5.0, 12.0]), RHO, P, drag_on=False)
    assert np.all(f.h_force == 0.0)
    assert np.all(rotor.rotor_forces(HOVER_OMEGA, 0.0, np.array([1.0, 5.0]), RHO, P).h_force > 0)


@pytest.mark.parametrize("p", [P, P_EXACT], ids=["table", "exact"])
def test_rotor_vectorised_equals_loop_and_warm_start(p):
    rng = np.random.default_rng(3)
    omega = rng.uniform(200.0, 2000.0, (5, 4))
    v_axial = rng.uniform(-8.0, 6.0, (5, 4))
    v_inplane = rng.uniform(0.0, 12.0, (5, 4))
    kg = rng.uniform(1.0, 1.3, (5, 4))
    batch = rotor.rotor_forces(omega, v_axial, v_inplane, RHO, p, ground_ratio=kg)
    assert batch.thrust.shape == (5, 4)
    for idx in np.ndindex(5, 4):
        one = rotor.rotor_forces(omega[idx], v_axial[idx], v_inplane[idx], RHO, p, ground_ratio=kg[idx])
        for name in ("thrust", "torque", "h_force", "induced_velocity"):
            assert float(getattr(one, name)) == pytest.approx(
                float(getattr(batch, name)[idx]), rel=1e-6, abs=1e-9
            )
    warm = rotor.rotor_forces(
        omega,
        v_axial,
        v_inplane,
        RHO,
        p,
        ground_ratio=kg,
        induced_velocity_guess=batch.induced_velocity * 1.01,
    )
    np.testing.assert_allclose(warm.induced_velocity, batch.induced_velocity, rtol=1e-6, atol=1e-7)
    bad_guess = rotor.rotor_forces(
        omega, v_axial, v_inplane, RHO, p, ground_ratio=kg, induced_velocity_guess=50.0
    )
    np.testing.assert_allclose(bad_guess.induced_velocity, batch.induced_velocity, rtol=1e-6, atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(
    omega=st.floats(0.0, 3000.0),
    v_axial=st.floats(-40.0, 40.0),
    v_inplane=st.floats(0.0, 40.0),
)
def test_rotor_is_finite_and_balanced_everywhere(omega, v_axial, v_inplane):
    # the exact solver converges to the blade-element / momentum balance ...
    f = rotor.rotor_forces(omega, v_axial, v_inplane, RHO, P_EXACT)
    for a in (f.thrust, f.torque, f.h_force, f.induced_velocity):
        assert np.isfinite(a)
    assert abs(float(f.thrust)) < 50.0 and float(f.h_force) >= 0.0
    if omega <= rotor.OMEGA_STOPPED:
        assert float(f.thrust) == 0.0 and float(f.induced_velocity) == 0.0
    else:
        t_be = rotor.blade_element_loads(omega, v_axial, f.induced_velocity, v_inplane, RHO, P)[0]
        t_mt = rotor.momentum_thrust(f.induced_velocity, v_axial, v_inplane, RHO, AREA)
        assert float(t_be) == pytest.approx(float(t_mt), rel=1e-5, abs=1e-6)
        assert float(f.thrust) == pytest.approx(float(t_be), rel=1e-9, abs=1e-12)
    # ... and the default (table) solver is finite and bounded everywhere too, inside its grid or not
    ft = rotor.rotor_forces(omega, v_axial, v_inplane, RHO, P)
    for a in (ft.thrust, ft.torque, ft.h_force, ft.induced_velocity, ft.inflow_ratio, ft.advance_ratio):
        assert np.isfinite(a)
    assert abs(float(ft.thrust)) < 50.0 and float(ft.h_force) >= 0.0
    if omega <= rotor.OMEGA_STOPPED:
        assert float(ft.thrust) == 0.0 and float(ft.induced_velocity) == 0.0


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"omega": -1.0}, "omega"),
        ({"omega": np.nan}, "omega"),
        ({"v_inplane": -0.5}, "v_inplane"),
        ({"rho": 0.0}, "rho"),
        ({"v_axial": np.inf}, "v_axial"),
    ],
)
def test_rotor_bad_input_raises(kwargs, word):
    args = {"omega": 1000.0, "v_axial": 0.0, "v_inplane": 0.0, "rho": RHO}
    args.update(kwargs)
    with pytest.raises(ValidationError, match=word):
        rotor.rotor_forces(params=P, **args)
    with pytest.raises(FlightLogError, match="radius"):
        rotor.RotorParams(radius=-1.0)


# ============================================================================ ground effect
def test_ground_effect_matches_formulas():
    z = np.array([1.0, 2.0, 4.0])
    d, b, kb = 0.15 / 0.0635, math.hypot(0.075, 0.075) / 0.0635, 2.0
    g = (1 / (4 * z)) ** 2 + z / (d**2 + 4 * z**2) ** 1.5 + 0.5 * z / (2 * d**2 + 4 * z**2) ** 1.5
    g += 2 * kb * z / (b**2 + 4 * z**2) ** 1.5
    assert np.all(g < 0.8 * 0.5)  # below the saturation knee: the plain formula applies
    np.testing.assert_allclose(ground_effect.thrust_ratio(z), 1 / (1 - g), rtol=1e-12)
    cb = ground_effect.GroundEffectParams(model="cheeseman_bennett")
    np.testing.assert_allclose(ground_effect.thrust_ratio(z, cb), 1 / (1 - (1 / (4 * z)) ** 2), rtol=1e-12)


@pytest.mark.parametrize("model", ["sanchez_cuevas", "cheeseman_bennett"])
def test_ground_effect_limits(model):
    params = ground_effect.GroundEffectParams(model=model)
    assert float(ground_effect.thrust_ratio(1e4, params)) == pytest.approx(1.0, abs=1e-6)
    z = np.linspace(-1.0, 30.0, 3101)
    k = ground_effect.thrust_ratio(z, params)
    assert np.all(np.isfinite(k)) and np.all(k >= 1.0) and np.all(k <= params.ratio_max + 1e-12)
    assert np.all(np.diff(k) <= 1e-12)  # non-increasing with height
    assert float(ground_effect.thrust_ratio(0.0, params)) == pytest.approx(params.ratio_max)
    assert np.all(ground_effect.thrust_ratio(z, params, on=False) == 1.0)


def test_rotor_heights():
    h = ground_effect.rotor_heights(0.08, ROTORS_FLU, LEVEL_DOWN)
    np.testing.assert_allclose(h, 0.11)
    roll = 0.2  # about body x: world down in body coordinates
    down = np.array([0.0, -math.sin(roll), -math.cos(roll)])
    h = ground_effect.rotor_heights(np.array([1.0, 2.0]), ROTORS_FLU, np.stack([down, down]))
    expected = np.array([1.0, 2.0])[:, None] - ROTORS_FLU @ down
    np.testing.assert_allclose(h, expected)


# ============================================================================ parasitic drag
def test_drag_opposes_velocity_and_is_quadratic():
    rng = np.random.default_rng(7)
    va = rng.normal(0.0, 4.0, (50, 3))
    f = drag.parasitic_drag(va, RHO)
    assert np.all(np.sum(f * va, axis=-1) < 0)
    np.testing.assert_allclose(drag.parasitic_drag(2 * va, RHO), 4 * f, rtol=1e-12)
    cda = np.array([0.37 * 0.03, 0.37 * 0.03, 0.53 * 0.04])
    np.testing.assert_allclose(
        f, -0.5 * RHO * cda * np.linalg.norm(va, axis=-1, keepdims=True) * va, rtol=1e-12
    )


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_terminal_speed_inverts_drag(axis):
    v = drag.terminal_speed(1.5, axis, RHO)
    va = np.zeros(3)
    va[axis] = v
    assert float(-drag.parasitic_drag(va, RHO)[axis]) == pytest.approx(1.5, rel=1e-12)


def test_linear_drag_adds_minus_c_v_and_terminal_speed_solves_both():
    lin = drag.ParasiticDragParams(cd_x=0.0, cd_y=0.0, cd_z=0.0, linear_x=0.6, linear_y=0.3, linear_z=0.9)
    va = np.random.default_rng(3).normal(0.0, 3.0, (20, 3))
    np.testing.assert_allclose(drag.parasitic_drag(va, RHO, lin), -va * [0.6, 0.3, 0.9], rtol=1e-12)
    both = drag.ParasiticDragParams(linear_x=0.6, linear_y=0.3, linear_z=0.9)
    np.testing.assert_allclose(
        drag.parasitic_drag(va, RHO, both),
        drag.parasitic_drag(va, RHO) + drag.parasitic_drag(va, RHO, lin),
        rtol=1e-12,
    )
    for params in (lin, both):
        v = drag.terminal_speed(1.5, 1, RHO, params)
        assert float(-drag.parasitic_drag(np.array([0.0, v, 0.0]), RHO, params)[1]) == pytest.approx(1.5)
    assert drag.terminal_speed(1.5, 1, RHO, lin) == pytest.approx(5.0)
    with pytest.raises(ValidationError, match="linear_x"):
        drag.ParasiticDragParams(linear_x=-0.1)


def test_drag_off_and_bad_shape():
    assert np.all(drag.parasitic_drag(np.ones((4, 3)), RHO, on=False) == 0.0)
    with pytest.raises(ValidationError, match="air_velocity_body"):
        drag.parasitic_drag(np.ones(2), RHO)


# ============================================================================ induced flow
def single_rotor_flow(points, vi=5.0, air=(0.0, 0.0, 0.0), height=1e3, params=None, **kw):
    return induced_flow.induced_flow_at_points(
        np.asarray(points, float),
        np.zeros((1, 3)),
        np.array([vi]),
        np.asarray(air, float),
        P.radius,
        height,
        LEVEL_DOWN,
        params,
        **kw,
    )


def test_axial_profile_below_hovering_rotor():
    big_r = P.radius
    no_decay = induced_flow.InducedFlowParams(decay_length_over_radius=1e9)
    s = np.array([1e-9, 0.5, 1.0, 3.0, 200.0]) * big_r
    pts = np.stack([np.zeros_like(s), np.zeros_like(s), -s], axis=-1)
    u = single_rotor_flow(pts, vi=5.0, params=no_decay)
    np.testing.assert_allclose(u[:, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(-u[:, 2], 5.0 * (1 + s / np.sqrt(big_r**2 + s**2)), rtol=1e-6)
    assert -u[0, 2] == pytest.approx(5.0, rel=1e-6)  # v_i at the disc
    assert -u[-1, 2] == pytest.approx(10.0, rel=1e-4)  # 2 v_i far downstream
    # with mixing the far wake decays
    u_mix = single_rotor_flow(pts, vi=5.0)
    assert -u_mix[-1, 2] < 0.2 * 10.0
    # above the disc on the axis: the actuator-disc inflow v_i (1 - a / sqrt(R^2 + a^2))
    a = np.array([0.3, 1.0, 2.5, 5.5, 10.0]) * big_r
    up = single_rotor_flow(np.stack([0 * a, 0 * a, a], -1), vi=5.0)
    exact = 5.0 * (1 - a / np.sqrt(big_r**2 + a**2))
    np.testing.assert_allclose(-up[:-1, 2], exact[:-1], rtol=2e-3)  # tabulated near field
    assert -up[-1, 2] == pytest.approx(exact[-1], rel=0.01)  # point-sink far field


def test_sink_field_matches_direct_integration():
    """Off-axis inflow against a brute-force integral over the disc of a sink of density 2 v_i."""

    def direct(rho, a, n=300):
        r = (np.arange(n) + 0.5) / n
        th = (np.arange(2 * n) + 0.5) * math.pi / n
        rr, tt = np.meshgrid(r, th)
        dx, dy, dz = rr * np.cos(tt) - rho, rr * np.sin(tt), -a
        w = rr * (1.0 / n) * (math.pi / n) * 2.0 / (4 * math.pi) / (dx * dx + dy * dy + dz * dz) ** 1.5
        return np.sum(w * dx), np.sum(w * dz)

    for rho, a in [(1.67, 0.79), (0.5, 0.3), (1.3, 0.16), (3.0, 1.5), (0.8, -1.2)]:
        ur_ref, uz_ref = direct(rho, abs(a))
        uz_ref = uz_ref if a > 0 else -uz_ref
        ur, uz = induced_flow.sink_disc_velocity(np.array(rho), np.array(a))
        assert float(ur) == pytest.approx(ur_ref, rel=0.02, abs=2e-3)
        assert float(uz) == pytest.approx(uz_ref, rel=0.02, abs=2e-3)


def test_flow_vanishes_far_away_laterally():
    big_r = P.radius
    lateral = np.array([5.0, 10.0, 30.0]) * big_r
    for depth in (0.0, -2.0 * big_r):
        pts = np.stack([lateral, 0 * lateral, depth + 0 * lateral], -1)
        mag = np.linalg.norm(single_rotor_flow(pts, vi=5.0), axis=-1)
        assert np.all(np.diff(mag) < 0) and mag[-1] < 1e-3 * 5.0
        # the far field falls like a point sink, v_i R^2 / (2 r^2)
        r = np.hypot(lateral[-1], depth)
        assert mag[-1] == pytest.approx(5.0 * big_r**2 / (2 * r**2), rel=0.05)
    # the slipstream part itself is exactly zero outside the shear layer
    only_slip = induced_flow.InducedFlowParams(inflow_factor=0.0)
    assert np.all(single_rotor_flow([[10 * big_r, 0.0, -2 * big_r]], params=only_slip) == 0.0)


def test_skew_moves_wake_aft_along_the_skew_angle():
    big_r, vi, speed = P.radius, 5.0, 3.0
    depth = 3.0 * big_r
    x = np.linspace(-4.0, 2.0, 601) * big_r
    pts = np.stack([x, 0 * x, -depth + 0 * x], -1)
    params = induced_flow.InducedFlowParams(contraction=0.0, decay_length_over_radius=1e9, inflow_factor=0.0)
    u = single_rotor_flow(pts, vi=vi, air=(speed, 0.0, 0.0), params=params)
    down = -u[:, 2]
    # wake axis along (-V, 0, -v_i): at this depth it is depth * V / v_i aft of the hub
    x_peak = 0.5 * (x[down > 0.5 * down.max()][0] + x[down > 0.5 * down.max()][-1])
    assert x_peak == pytest.approx(-depth * speed / vi, abs=0.05 * big_r)
    # in forward flight the aft point sees more downwash than the forward one; in hover both equal
    i_aft, i_fwd = np.argmin(np.abs(x + 1.5 * big_r)), np.argmin(np.abs(x - 1.5 * big_r))
    assert down[i_aft] > down[i_fwd] + 1.0
    hover = -single_rotor_flow(pts, vi=vi, params=params)[:, 2]
    assert hover[i_aft] == pytest.approx(hover[i_fwd], rel=1e-9)


def test_floor_outwash_is_radial_and_only_near_the_floor():
    big_r, vi = P.radius, 6.0
    hub_height = 2.0 * big_r
    zeta = 0.1 * big_r  # points just above the floor, outside the slipstream
    radii = np.array([2.0, 3.0, 5.0]) * big_r
    angles = np.linspace(0.0, 2 * math.pi, 7, endpoint=False)
    rr, aa = np.meshgrid(radii, angles, indexing="ij")
    pts = np.stack([rr * np.cos(aa), rr * np.sin(aa), np.full_like(rr, zeta - hub_height)], -1).reshape(-1, 3)
    both = single_rotor_flow(pts, vi=vi, height=hub_height)
    slip = single_rotor_flow(pts, vi=vi, height=hub_height, ground_flow_on=False)
    ground = both - slip
    horizontal = ground[:, :2]
    radial_dir = pts[:, :2] / np.linalg.norm(pts[:, :2], axis=-1, keepdims=True)
    mag = np.linalg.norm(horizontal, axis=-1)
    assert np.all(mag > 0.05 * vi)
    cross = horizontal[:, 0] * radial_dir[:, 1] - horizontal[:, 1] * radial_dir[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)
    assert np.all(np.sum(horizontal * radial_dir, axis=-1) > 0)  # outwards
    np.testing.assert_allclose(ground[:, 2], 0.0, atol=1e-9 * vi)
    mag = mag.reshape(radii.size, angles.size)
    assert np.all(mag[2] < mag[1])  # the wall jet decays with radius
    # the same points carried 50 R above the floor: no ground flow at all (to rounding)
    high = single_rotor_flow(pts, vi=vi, height=50 * big_r) - single_rotor_flow(
        pts, vi=vi, height=50 * big_r, ground_flow_on=False
    )
    assert np.max(np.abs(high)) < 1e-9


def test_ground_flow_of_the_vehicle_near_the_floor():
    vi = np.full(4, 6.3)
    landed = induced_flow.induced_flow_at_points(
        ANEMOMETERS_FLU, ROTORS_FLU, vi, np.zeros(3), P.radius, 0.08, LEVEL_DOWN
    )
    high = induced_flow.induced_flow_at_points(
        ANEMOMETERS_FLU, ROTORS_FLU, vi, np.zeros(3), P.radius, 3.0, LEVEL_DOWN
    )
    # the under-rotor sensors see less downwash on the floor (stagnation, fountain), the flow is finite
    assert np.all(np.isfinite(landed))
    assert np.all(-landed[2:, 2] < -high[2:, 2])
    # symmetric vehicle: no net horizontal flow at the centre masts
    np.testing.assert_allclose(high[:2, :2], 0.0, atol=1e-9)


def test_skipped_wall_jet_and_stagnation_terms_are_negligible(monkeypatch):
    """The compiled core, which skips the wall-jet and stagnation terms whose Gaussian factor is
    below 1e-40, against the same core run in Python with only the terms that underflow to exactly
    zero skipped: within 1e-36 m/s at every height, tilt and airspeed; the skip happens, and the
    ground flow near the floor is still evaluated."""
    rng = np.random.default_rng(11)
    n = 160
    height = np.concatenate([rng.uniform(0.05, 0.6, n // 2), rng.uniform(0.6, 4.0, n // 2)])
    tilt = rng.uniform(0.0, 0.5, n)
    azim = rng.uniform(-np.pi, np.pi, n)
    down = np.stack([np.sin(tilt) * np.cos(azim), np.sin(tilt) * np.sin(azim), -np.cos(tilt)], axis=1)
    vi = rng.uniform(3.0, 9.0, (n, 4))
    va = rng.normal(0.0, 2.0, (n, 3))
    got = induced_flow.induced_flow_at_points(ANEMOMETERS_FLU, ROTORS_FLU, vi, va, P.radius, height, down)

    calls = {"erfc": 0}
    erfc = induced_flow._erfc_core

    def counting_erfc(x):
        calls["erfc"] += 1
        return erfc(x)

    monkeypatch.setattr(induced_flow, "_erfc_core", counting_erfc)
    geo = induced_flow.flow_geometry(ANEMOMETERS_FLU, ROTORS_FLU, P.radius)
    prm = induced_flow.pack_params(induced_flow.InducedFlowParams())
    pts = np.ascontiguousarray(ANEMOMETERS_FLU, dtype=np.float64)
    rot = np.ascontiguousarray(ROTORS_FLU, dtype=np.float64)

    def in_python(threshold: float) -> tuple[np.ndarray, int]:
        monkeypatch.setattr(induced_flow, "_NEGLIGIBLE_EXP_ARG", threshold)
        calls["erfc"] = 0
        out = np.empty((n, len(pts), 3))
        scratch = np.empty(len(rot) * (len(pts) + 10))
        for b in range(n):
            induced_flow.induced_flow_core.py_func(
                pts, rot, geo, vi[b], va[b], height[b], down[b], P.radius, prm, True, True, out[b], scratch
            )
        return out, calls["erfc"]

    full, n_full = in_python(746.0)  # math.exp(-a) is exactly 0 for a > 745.2
    skipped, n_skipped = in_python(40.0 * math.log(10.0))
    assert np.max(np.abs(got - full)) <= 1e-36
    np.testing.assert_array_equal(skipped, got)  # the Python run of the core is the compiled one
    assert n_skipped < 0.7 * n_full  # many wall-jet terms are skipped ...
    near = height < 0.3
    assert (
        n_skipped > 0
        and np.max(
            np.abs(
                got[near]
                - induced_flow.induced_flow_at_points(
                    ANEMOMETERS_FLU,
                    ROTORS_FLU,
                    vi[near],
                    va[near],
                    P.radius,
                    height[near],
                    down[near],
                    ground_flow_on=False,
                )
            )
        )
        > 0.1
    )  # ... but not the ground flow near the floor


def test_switches_give_exact_zero_and_one():
    vi = np.full(4, 6.3)
    off = induced_flow.induced_flow_at_points(
        ANEMOMETERS_FLU,
        ROTORS_FLU,
        vi,
        np.ones(3),
        P.radius,
        0.08,
        LEVEL_DOWN,
        downwash_on=False,
        ground_flow_on=False,
        airframe_on=False,  # the airframe's potential flow needs no rotor: its own switch
    )
    assert off.shape == (4, 3) and np.all(off == 0.0)
    idle = induced_flow.induced_flow_at_points(
        ANEMOMETERS_FLU, ROTORS_FLU, np.zeros(4), np.ones(3), P.radius, 0.08, LEVEL_DOWN, airframe_on=False
    )
    assert np.all(idle == 0.0)  # rotors stopped: no induced flow
    ground_only = induced_flow.induced_flow_at_points(
        ANEMOMETERS_FLU,
        ROTORS_FLU,
        vi,
        np.ones(3),
        P.radius,
        5.0,
        LEVEL_DOWN,
        downwash_on=False,
        airframe_on=False,
    )
    assert np.max(np.abs(ground_only)) < 1e-9  # far from the floor the ground flow is zero
    assert np.all(
        induced_flow.baro_pressure_disturbance(np.array([0.05, 1.0]), np.full((2, 4), 6.0), RHO, on=False)
        == 0.0
    )
    assert np.all(ground_effect.thrust_ratio(np.array([0.1, 1.0]), on=False) == 1.0)
    assert np.all(drag.parasitic_drag(np.ones(3), RHO, on=False) == 0.0)
    assert np.all(
        wind.wind_series(np.linspace(0, 1, 11), wind.WindParams(mode="off", mean=(3.0, 0, 0))) == 0.0
    )


def test_induced_flow_trajectory_equals_loop():
    rng = np.random.default_rng(11)
    n = 9
    vi = rng.uniform(0.0, 9.0, (n, 4))
    air = rng.normal(0.0, 3.0, (n, 3))
    height = rng.uniform(0.0, 1.0, n)
    tilt = rng.normal(0.0, 0.2, (n, 2))
    down = np.stack([np.sin(tilt[:, 0]), -np.sin(tilt[:, 1]), -np.cos(tilt[:, 0]) * np.cos(tilt[:, 1])], -1)
    down /= np.linalg.norm(down, axis=-1, keepdims=True)
    batch = induced_flow.induced_flow_at_points(ANEMOMETERS_FLU, ROTORS_FLU, vi, air, P.radius, height, down)
    baro = induced_flow.baro_pressure_disturbance(height, vi, RHO)
    assert batch.shape == (n, 4, 3) and baro.shape == (n,)
    for i in range(n):
        one = induced_flow.induced_flow_at_points(
            ANEMOMETERS_FLU, ROTORS_FLU, vi[i], air[i], P.radius, height[i], down[i]
        )
        np.testing.assert_allclose(one, batch[i], rtol=1e-12, atol=1e-14)
        assert float(induced_flow.baro_pressure_disturbance(height[i], vi[i], RHO)) == pytest.approx(
            baro[i], rel=1e-12
        )


def test_baro_disturbance_model():
    p = induced_flow.InducedFlowParams()
    vi = np.array([6.0, 6.2, 6.4, 6.6])
    h = np.array([0.0, 0.08, 0.3, 5.0])
    dp = induced_flow.baro_pressure_disturbance(h, np.tile(vi, (4, 1)), RHO)
    vi2 = np.mean(vi**2)
    expected = p.baro_stagnation_coefficient * 0.5 * RHO * 4 * vi2 * np.exp(-h / p.baro_decay_height)
    expected -= p.baro_propwash_coefficient * 0.5 * RHO * vi2
    np.testing.assert_allclose(dp, expected, rtol=1e-12)
    assert dp[0] > 0 and dp[1] > 0  # pressure rise near the floor
    assert np.all(np.diff(dp) < 0) and dp[-1] < 0  # decays to the propwash suction aloft


# ============================================================================ wind
def test_dryden_statistics_and_reproducibility():
    params = wind.WindParams(
        mode="dryden", mean=(2.0, 1.0, 0.0), sigma=(1.0, 0.8, 0.5), length=(5.0, 5.0, 2.0)
    )
    dt, airspeed = 0.02, 5.0
    t = np.arange(0.0, 2000.0, dt)
    w = wind.wind_series(t, params, seed=1, airspeed=airspeed)
    assert w.shape == (t.size, 3)
    ex = np.array([2.0, 1.0, 0.0]) / math.sqrt(5.0)
    ey = np.array([-ex[1], ex[0], 0.0])
    turb = w - np.array(params.mean)
    u, v, z = turb @ ex, turb @ ey, turb[:, 2]
    for series, sigma in ((u, 1.0), (v, 0.8), (z, 0.5)):
        assert np.std(series) == pytest.approx(sigma, rel=0.08)
        assert abs(np.mean(series)) < 0.15 * sigma

    def autocorr(x, lag):
        return float(np.mean(x[:-lag] * x[lag:]) / np.mean(x * x))

    tau_u, tau_v = 5.0 / airspeed, 5.0 / airspeed
    lag = int(round(tau_u / dt))
    assert autocorr(u, lag) == pytest.approx(math.exp(-1.0), abs=0.05)  # exp(-tau / T)
    assert autocorr(v, int(round(tau_v / dt))) == pytest.approx(
        0.5 * math.exp(-1.0), abs=0.05
    )  # (1 - 1/2) e^-1
    again = wind.wind_series(t[:5000], params, seed=1, airspeed=airspeed)
    other = wind.wind_series(t[:5000], params, seed=2, airspeed=airspeed)
    assert np.array_equal(again, wind.wind_series(t[:5000], params, seed=1, airspeed=airspeed))
    assert not np.allclose(again, other)


def test_dryden_low_altitude_scales():
    s, length = wind.dryden_scales(wind.WindParams(mode="dryden", altitude=30.48, wind_speed_20ft=10.0))
    h = 100.0  # ft
    den = 0.177 + 0.000823 * h
    np.testing.assert_allclose(s, [1.0 / den**0.4, 1.0 / den**0.4, 1.0])
    np.testing.assert_allclose(length, np.array([h / den**1.2, h / den**1.2, h]) * 0.3048)


def test_gust_shape_is_exact():
    params = wind.WindParams(
        mode="gust", mean=(1.0, 0.0, 0.0), gust_amplitude=(0.0, 3.0, -1.0), gust_start=0.5, gust_duration=0.8
    )
    t = np.linspace(0.0, 2.0, 401)
    w = wind.wind_series(t, params)
    shape = np.where((t >= 0.5) & (t <= 1.3), 0.5 * (1 - np.cos(2 * math.pi * (t - 0.5) / 0.8)), 0.0)
    np.testing.assert_allclose(
        w, np.array([1.0, 0.0, 0.0]) + shape[:, None] * np.array([0.0, 3.0, -1.0]), atol=1e-15
    )
    assert w[np.argmin(np.abs(t - 0.9)), 1] == pytest.approx(3.0)


def test_wind_at_interpolates_and_holds():
    t = np.linspace(0.0, 1.0, 11)
    series = np.stack([t, 2 * t, -t + 3], -1)
    q = np.array([[0.05, 0.55], [0.999, 2.0]])
    got = wind.wind_at(q, t, series)
    qc = np.clip(q, 0.0, 1.0)
    np.testing.assert_allclose(got, np.stack([qc, 2 * qc, -qc + 3], -1), rtol=1e-12)
    with pytest.raises(ValidationError, match="uniform"):
        wind.wind_series(np.array([0.0, 0.1, 0.3]), wind.WindParams(mode="dryden"))


def test_registry_entries():
    for name in (
        "rotor_inflow",
        "rotor_drag",
        "parasitic_drag",
        "ground_effect",
        "downwash",
        "ground_flow",
        "wind",
    ):
        assert name in EFFECTS and EFFECTS[name].group == "dynamics"
    assert EFFECTS["wind"].default_on is False
    assert EFFECTS["downwash"].params_cls is induced_flow.InducedFlowParams
