r"""Thermal anemometers (Sensirion SFM3000 class): four single-axis flow channels on the frame.

Measurement equation
--------------------
The paper (Sec. III-A, eq. vel_model) measures the air velocity at the sensor centre ``C`` in the
sensor frame, :math:`\bar V_a^C = R_0^T (R^T V_a + \omega \times \delta)`. With one channel per
sensor (axis :math:`n_i`, the i-th column of :math:`R_0`, position :math:`\delta_i`, body FRD) and
the air set in motion by the rotors at the site (truth ``induced_flow``, :math:`u_i`, FRD), the
velocity of the air *through* channel ``i`` relative to the channel is

.. math::  v_i = n_i \cdot \big( V_a^{B} + \omega \times \delta_i - u_i \big),
           \qquad V_a^{B} = R^T (V - V_w)

Sign: :math:`V_a^B + \omega \times \delta_i - u_i` is the velocity of the channel relative to the
air at the site, so ``v_i`` is positive when the air meets the channel head-on along ``n_i``: it
enters at the channel's front (the ``+n_i`` end) and leaves at its rear, as a forward channel
(``n = +x``) reads ``+V`` flying forward at ``V`` in still air. In a hover the slipstream moves
the air down, ``u = +w`` along FRD z (``w > 0``); it enters a vertical channel with axis ``+z``
(down) at its rear (top) and leaves at its front, and the channel reads ``-w`` (negative).

Flow units and range
--------------------
The SFM3000 measures a *mass* flow and reports it in standard litres per minute (slm, at 20 degC,
1013.25 hPa: standard density :math:`\rho_s = 1.204` kg/m^3). Through a cylindrical channel of
inner diameter ``d`` (area :math:`A = \pi d^2 / 4`), a velocity ``v`` of air of density
:math:`\rho` is :math:`Q = \rho v A / \rho_s` (m^3/s standard) = ``Q * 60e3`` slm, and this module
reports ``flow = Q / A`` (m/s) -- the velocity the channel would see in standard air, i.e.
:math:`v \rho / \rho_s` (effect ``anemometer_density``). Range +-200 slm (saturation), raw output
``(raw - 32000) / 140`` slm, so one count is 1/140 slm (quantisation). Source: Sensirion,
*SFM3000 Low Pressure Drop Digital Flow Meter* datasheet (flow range, offset 32000, scale factor
140 /slm for air, update time 0.5 ms); the scale factor and offset are also those used by the
public drivers of the sensor. The channel diameter is *not* in the datasheet: 19.6 mm is an
assumption (the bore of the ISO 5356-1 22 mm cone of the housing); it sets 200 slm = 11.0 m/s.

Dynamics and errors
-------------------
* Lag: first-order response ``tau dy/dt = v - y`` with ``tau = 0.5 ms`` (the datasheet's update
  time, assumed to be the response time), run on a 2 kHz internal clock (the sensor's own update
  rate) with the exact discretisation for an input linear between samples,
  ``y[k] = a y[k-1] + b0 v[k] + b1 v[k-1]``, ``a = exp(-dt/tau)``,
  ``b0 = 1 - tau (1 - a) / dt``, ``b1 = 1 - a - b0``; the output reads the latest update.
* Offset and gain: ``flow = (1 + g_i) y + o_i``, ``g_i ~ N(0, 1.5 %)`` (the datasheet's accuracy
  of the measured value, taken as 1 sigma) and ``o_i ~ N(0, 0.1 slm)`` drawn once per unit.
* Noise, heteroscedastic (paper, Sec. III: the anemometer noise variance "correlates with the
  flight state"):

  .. math:: \sigma_i^2 = \sigma_0^2 + (I_t |u_i|)^2
                         + \sigma_{rot}^2 \overline{\Omega^2}/\Omega_{ref}^2
                         + \sigma_{vib}^2 \overline{\Omega^4}/\Omega_{ref}^4

  with :math:`\sigma_0` the electronic floor, :math:`I_t` a turbulence intensity of the rotor
  slipstream at the site, the rotor term for the wake turbulence reaching every site (variance
  proportional to the rotor's kinetic energy flux, :math:`\propto \Omega^2`) and the vibration
  term (vibration amplitude :math:`\propto \Omega^2`, so variance :math:`\propto \Omega^4`);
  averages over the four rotors. The values are assumptions to be fitted by the gap diagnosis.
* Slipstream turbulence (effect ``anemometer_turbulence``): the turbulent shear layer at the edge
  of each rotor's slipstream sends velocity fluctuations to the sites around it. Channel ``i``
  gets coloured noise :math:`\sigma_{t,i}(t)\, x_i(t)`, with :math:`x_i` a unit first-order
  Gauss-Markov process of correlation time :math:`\tau_t` (exact discretisation at the output
  clock, ``x[k] = phi x[k-1] + sqrt(1 - phi^2) w[k]``, ``phi = exp(-dt / tau_t)``, started from
  its stationary law) and

  .. math:: \sigma_{t,i} = I_s \Big(\sum_k \big(v_k\, e^{-d_{ik} / \ell}\big)^2\Big)^{1/2}

  (independent shear layers), :math:`v_k` rotor ``k``'s induced velocity (truth
  ``rotor_induced_velocity``), :math:`d_{ik}` the distance from site ``i`` to the boundary of
  rotor ``k``'s wake, a cylinder of radius ``R`` leaving the disc along the air's velocity
  relative to it, ``w = -V_a^B + v_k z`` (FRD; the wake skew of :mod:`sim.effects.induced_flow`):
  ``d = max(rho - R, 0)`` downstream of the disc plane, ``sqrt(s^2 + max(rho - R, 0)^2)``
  upstream (``s`` along ``w``, ``rho`` from the wake axis). Inside the wake ``d = 0``. Defaults:
  :math:`I_s = 0.15` (the order of the peak rms axial fluctuation across a free shear layer,
  about 0.15-0.18 of the velocity difference: Pope 2000, Turbulent Flows, ch. 5; an assumption
  for a rotor's slipstream edge), ``ell = 0.5 R`` (the irrotational fluctuations outside a
  turbulent layer fall off with the distance from it, Phillips 1955, Proc. Cambridge Phil. Soc.
  51; the exponential form and its length are assumptions) and :math:`\tau_t = 10` ms (the eddy
  turnover time ``R / v_i`` at the hover induced velocity, 0.0635 m / 6.3 m/s; an assumption to
  fit against logs).
* Saturation at +-200 slm and quantisation to 1/140 slm, in that order, on the output.

Mounting presets
----------------
:data:`MOUNTS` names two geometries of the four channels (both with A2, A3 vertical in the discs
of rotors 0 and 1): ``"mast"`` (the default, A0 forward and A1 right on a mast 5-7 cm above the
rotor planes over the frame's centre, the paper's configuration) and ``"rotor_tip"`` (A0 and A1
1 cm above the rotor plane at 1.2 R from the hubs of rotors 0 and 1, outwards on the diagonal:
inside the contracting inflow near the tips, to study how much the horizontal channels see the
rotors). Select with the vehicle option ``anemometer_mount`` (``assets/quadrotor.toml`` or
``--config``); :func:`anemometer_params_for_vehicle` gives the sensor parameters that match a
vehicle's mounting.

The mounting (positions, axes, diameter, conversions) goes into the flight metadata via
:func:`anemometer_mounting`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flightlog import FieldSpec, Stream

from ..mounts import _ROTOR_RADIUS, _TIP, MOUNTS  # noqa: F401  (MOUNTS re-exported)
from ._math import jit
from .base import (
    ClockedSensorModel,
    GaussMarkov,
    TruthLike,
    params_check,
    register_sensor_effects,
    truth_field,
)
from .clock import ClockParams

#: Standard density of the slm unit (Sensirion: 20 degC, 1013.25 hPa), kg/m^3.
STANDARD_DENSITY_KG_M3 = 101325.0 * 0.0289644 / (8.31432 * 293.15)
#: Cubic metres per second in one litre per minute.
M3S_PER_SLM = 1e-3 / 60.0

#: rotor hubs of the testbed (FRD, m) and rotor radius (m), assets/quadrotor.toml
_ROTORS_FRD = ((0.075, 0.075, -0.03), (-0.075, -0.075, -0.03), (0.075, -0.075, -0.03), (-0.075, 0.075, -0.03))


@dataclass(frozen=True)
class AnemometerParams:
    """Four SFM3000-class channels on the paper's symmetric configuration (see module docstring)."""

    clock: ClockParams = field(default_factory=lambda: ClockParams(500.0))  # paper Sec. V-B
    oversample: int = 4  # internal 2 kHz: SFM3000 update time 0.5 ms
    #: channel centres delta_i relative to the centre of mass, body FRD (m)
    positions_frd: tuple[tuple[float, float, float], ...] = (
        (0.0, 0.0, -0.08),
        (0.0, 0.0, -0.10),
        (0.045, 0.045, 0.0),
        (-0.045, -0.045, 0.0),
    )
    #: channel axes n_i (columns of the paper's R_0), body FRD, unit vectors
    axes_frd: tuple[tuple[float, float, float], ...] = (
        (1.0, 0.0, 0.0),
        (0.0, 1.0, 0.0),
        (0.0, 0.0, 1.0),
        (0.0, 0.0, 1.0),
    )
    channel_diameter_m: float = 0.0196  # assumption: bore of the 22 mm medical cone
    standard_density_kg_m3: float = STANDARD_DENSITY_KG_M3
    range_slm: float = 200.0  # SFM3000 datasheet, +-200 slm
    scale_factor_per_slm: float = 140.0  # SFM3000 datasheet, counts per slm (air)
    time_constant_s: float = 0.5e-3  # SFM3000 update time, taken as response time
    noise_floor_mps: float = 0.01  # assumption: electronic floor, motors off
    turbulence_intensity: float = 0.1  # assumption: slipstream turbulence sigma / |u|
    rotor_noise_mps: float = 0.05  # assumption: at omega_ref on every rotor
    vibration_noise_mps: float = 0.03  # assumption: at omega_ref on every rotor
    omega_ref_rad_s: float = 1200.0  # order of the hover speed of 5-inch props on 0.5 kg
    offset_sigma_slm: float = 0.1  # assumption: zero-point error per unit
    gain_sigma: float = 0.015  # SFM3000 accuracy 1.5 % of measured value, as 1 sigma
    #: slipstream turbulence (module docstring): intensity I_s, decay length ell / R, tau_t (s)
    slipstream_turbulence_intensity: float = 0.15  # order of a shear layer's peak (Pope 2000 ch. 5)
    turbulence_decay_over_radius: float = 0.5  # assumption (decay outside the layer: Phillips 1955)
    turbulence_time_s: float = 0.010  # assumption: R / v_i at hover
    #: rotor hubs (FRD, m) and radius (m) for the wake boundary (assets/quadrotor.toml)
    rotor_positions_frd: tuple[tuple[float, float, float], ...] = _ROTORS_FRD
    rotor_radius_m: float = _ROTOR_RADIUS
    # switches (registered as anemometer_<name>)
    noise: bool = True
    state_noise: bool = True
    lag: bool = True
    offset_gain: bool = True
    saturation: bool = True
    quantisation: bool = True
    density: bool = True
    turbulence: bool = True

    def __post_init__(self) -> None:
        n = len(self.positions_frd)
        params_check(
            n >= 1 and len(self.axes_frd) == n, "anemometer", "positions_frd and axes_frd differ in length"
        )
        for a in self.axes_frd:
            params_check(abs(np.linalg.norm(a) - 1.0) < 1e-9, "anemometer", f"axis {a} is not a unit vector")
        params_check(self.channel_diameter_m > 0, "anemometer", "channel_diameter_m must be positive")
        params_check(self.time_constant_s > 0, "anemometer", "time_constant_s must be positive")
        params_check(
            self.range_slm > 0 and self.scale_factor_per_slm > 0, "anemometer", "range/scale must be > 0"
        )
        params_check(self.omega_ref_rad_s > 0, "anemometer", "omega_ref_rad_s must be positive")
        params_check(
            self.turbulence_time_s > 0 and self.turbulence_decay_over_radius > 0 and self.rotor_radius_m > 0,
            "anemometer",
            "turbulence_time_s, turbulence_decay_over_radius and rotor_radius_m must be positive",
        )
        params_check(
            self.slipstream_turbulence_intensity >= 0,
            "anemometer",
            "slipstream_turbulence_intensity must be >= 0",
        )
        params_check(
            np.asarray(self.rotor_positions_frd, dtype=float).shape == (4, 3),
            "anemometer",
            "rotor_positions_frd needs four (x, y, z) rows",
        )

    @property
    def n_sensors(self) -> int:
        return len(self.positions_frd)

    @property
    def channel_area_m2(self) -> float:
        return float(np.pi * self.channel_diameter_m**2 / 4.0)


def velocity_from_slm(q_slm: np.ndarray | float, params: AnemometerParams) -> np.ndarray:
    """Standard-air channel velocity (m/s) of a standard volume flow (slm)."""
    return np.asarray(q_slm, dtype=np.float64) * M3S_PER_SLM / params.channel_area_m2


def slm_from_velocity(v_mps: np.ndarray | float, params: AnemometerParams) -> np.ndarray:
    """Standard volume flow (slm) of a standard-air channel velocity (m/s)."""
    return np.asarray(v_mps, dtype=np.float64) * params.channel_area_m2 / M3S_PER_SLM


def anemometer_mounting(params: AnemometerParams) -> dict[str, Any]:
    """Mounting and unit conversion, JSON-friendly, for the flight metadata."""
    return {
        "model": "Sensirion SFM3000 class thermal mass-flow meter",
        "n_sensors": params.n_sensors,
        "positions_frd_m": [list(map(float, p)) for p in params.positions_frd],
        "axes_frd": [list(map(float, a)) for a in params.axes_frd],
        "frame": "body FRD relative to the centre of mass; axes are the columns of R_0",
        "measurement": (
            "flow_i = n_i . (air_velocity_frd + omega_frd x delta_i - induced_flow_frd_i) * rho / rho_std"
        ),
        "channel_diameter_m": params.channel_diameter_m,
        "channel_area_m2": params.channel_area_m2,
        "standard_density_kg_m3": params.standard_density_kg_m3,
        "standard_conditions": "20 degC, 1013.25 hPa",
        "mps_per_slm": float(velocity_from_slm(1.0, params)),
        "range_slm": params.range_slm,
        "range_mps": float(velocity_from_slm(params.range_slm, params)),
        "resolution_slm": 1.0 / params.scale_factor_per_slm,
        "raw_to_slm": f"(raw - 32000) / {params.scale_factor_per_slm}",
        "time_constant_s": params.time_constant_s,
    }


@jit
def _channel_kernel(
    va, omega, induced, rho, rho_std, rotor, positions, axes, omega_ref, density, out
):  # pragma: no cover - compiled
    """Per truth sample: channel flows (A), ``|u_i|`` (A), ``mean(s^2)``, ``mean(s^4)``; (n, 2A + 2).

    Flow ``n_i . (V_a^B + omega x delta_i - u_i)``, times ``rho / rho_std`` with ``density``;
    ``s = Omega / Omega_ref`` over the four rotors (module docstring).
    """
    a = positions.shape[0]
    for k in range(out.shape[0]):
        ox, oy, oz = omega[k, 0], omega[k, 1], omega[k, 2]
        for i in range(a):
            dx, dy, dz = positions[i, 0], positions[i, 1], positions[i, 2]
            ux, uy, uz = induced[k, i, 0], induced[k, i, 1], induced[k, i, 2]
            rx = va[k, 0] + (oy * dz - oz * dy) - ux
            ry = va[k, 1] + (oz * dx - ox * dz) - uy
            rz = va[k, 2] + (ox * dy - oy * dx) - uz
            f = rx * axes[i, 0] + ry * axes[i, 1] + rz * axes[i, 2]
            if density:
                f = f * (rho[k] / rho_std)
            out[k, i] = f
            out[k, a + i] = np.sqrt(ux * ux + uy * uy + uz * uz)
        m2 = 0.0
        m4 = 0.0
        for j in range(4):
            s2 = (rotor[k, j] / omega_ref) ** 2
            m2 += s2
            m4 += s2 * s2
        out[k, 2 * a] = m2 / 4.0
        out[k, 2 * a + 1] = m4 / 4.0


def _channel_features(truth: Mapping[str, np.ndarray], params: AnemometerParams, density: bool) -> np.ndarray:
    a = params.n_sensors
    omega = truth_field(truth, "angular_velocity", (3,), "anemometer", default=0.0)
    if "air_velocity" in truth:
        va = truth_field(truth, "air_velocity", (3,), "anemometer")
    else:
        from ._math import rotate

        v = truth_field(truth, "velocity", (3,), "anemometer")
        q = truth_field(truth, "q", (4,), "anemometer")
        wind = truth_field(truth, "wind", (3,), "anemometer", default=0.0)
        va = rotate(q, v - wind, inverse=True)
    induced = truth_field(truth, "induced_flow", (a, 3), "anemometer", default=0.0)
    if density:
        rho = truth_field(truth, "air_density", (), "anemometer", default=params.standard_density_kg_m3)
    else:
        rho = np.empty(0)
    rotor = truth_field(truth, "rotor_speed", (4,), "anemometer", default=0.0)
    out = np.empty((omega.shape[0], 3 * a + 2))
    _channel_kernel(
        va, omega, induced, rho, params.standard_density_kg_m3, rotor,
        np.asarray(params.positions_frd, dtype=np.float64), np.asarray(params.axes_frd, dtype=np.float64),
        params.omega_ref_rad_s, density, out,
    )  # fmt: skip
    if params.turbulence:
        v_ind = truth_field(truth, "rotor_induced_velocity", (4,), "anemometer", default=0.0)
        out[:, 2 * a + 2 :] = wake_turbulence_std(va, v_ind, params)
    else:
        out[:, 2 * a + 2 :] = 0.0
    return out


def wake_turbulence_std(
    air_velocity_frd: np.ndarray, induced_velocity: np.ndarray, params: AnemometerParams
) -> np.ndarray:
    """Standard deviation (n, A) m/s of the slipstream turbulence at each site (module docstring).

    ``air_velocity_frd`` (n, 3) is ``V_a^B``, ``induced_velocity`` (n, 4) each rotor's ``v_i``."""
    va = np.ascontiguousarray(air_velocity_frd, dtype=np.float64).reshape(-1, 3)
    vi = np.ascontiguousarray(induced_velocity, dtype=np.float64).reshape(va.shape[0], -1)
    out = np.empty((va.shape[0], params.n_sensors))
    _wake_sigma_kernel(
        va,
        vi,
        np.asarray(params.rotor_positions_frd, dtype=np.float64),
        np.asarray(params.positions_frd, dtype=np.float64),
        float(params.rotor_radius_m),
        float(params.turbulence_decay_over_radius * params.rotor_radius_m),
        float(params.slipstream_turbulence_intensity),
        out,
    )
    return out


@jit
def _wake_sigma_kernel(va, vi, hubs, sites, radius, ell, intensity, out):  # pragma: no cover - compiled
    """:func:`wake_turbulence_std` per sample: wake axis ``w = -V_a + v_k z`` (FRD, unit), distance
    ``d`` from each site to the wake cylinder of radius ``R``, ``I_s sqrt(sum_k (v_k exp(-d / ell))^2)``."""
    for n in range(va.shape[0]):
        for i in range(sites.shape[0]):
            acc = 0.0
            for k in range(hubs.shape[0]):
                wx = -va[n, 0]
                wy = -va[n, 1]
                wz = -va[n, 2] + vi[n, k]
                wn = np.sqrt(wx * wx + wy * wy + wz * wz)
                if wn > 1e-9:
                    wx /= wn
                    wy /= wn
                    wz /= wn
                else:
                    wx, wy, wz = 0.0, 0.0, 1.0
                rx = sites[i, 0] - hubs[k, 0]
                ry = sites[i, 1] - hubs[k, 1]
                rz = sites[i, 2] - hubs[k, 2]
                s_ax = rx * wx + ry * wy + rz * wz
                rho = np.sqrt(max(rx * rx + ry * ry + rz * rz - s_ax * s_ax, 0.0))
                outside = max(rho - radius, 0.0)
                d = outside if s_ax >= 0.0 else np.sqrt(s_ax * s_ax + outside * outside)
                amp = abs(vi[n, k]) * np.exp(-d / ell)
                acc += amp * amp
            out[n, i] = intensity * np.sqrt(acc)


def anemometer_params_for_vehicle(vehicle: Any, base: AnemometerParams | None = None) -> AnemometerParams:
    """``base`` (default parameters) with the vehicle's anemometer positions and axes and its
    rotor hubs and radius: the sensor model then matches the sites the dynamics computes the flow
    at (e.g. with ``anemometer_mount = "rotor_tip"``)."""
    import dataclasses

    base = base or AnemometerParams()
    return dataclasses.replace(
        base,
        positions_frd=tuple(tuple(float(x) for x in p) for p in vehicle.anemometer_positions_frd),
        axes_frd=tuple(tuple(float(x) for x in a) for a in vehicle.anemometer_axes_frd),
        rotor_positions_frd=tuple(tuple(float(x) for x in p) for p in vehicle.rotor_positions_frd),
        rotor_radius_m=float(vehicle.rotor.radius),
    )


def true_channel_flow(truth: Mapping[str, np.ndarray], params: AnemometerParams) -> np.ndarray:
    """``n_i . (V_a^B + omega x delta_i - u_i)`` (n, A) in m/s, before any sensor effect."""
    return _channel_features(truth, params, density=False)[:, : params.n_sensors]


class AnemometerModel(ClockedSensorModel):
    """Streaming and bulk model of the anemometers; stream ``anemometer``, field ``flow`` (n, A)."""

    sensor = "anemometer"
    stream_name = "anemometer"
    specs = {"flow": FieldSpec("m/s", "sensor")}
    truth_specs = {"anemometer_noise_std": FieldSpec("m/s", "sensor")}

    def __init__(self, params: AnemometerParams | None = None, rng: np.random.Generator | None = None):
        params = params or AnemometerParams()
        super().__init__(params, rng if rng is not None else np.random.default_rng())
        a = params.n_sensors
        # static draws: fixed count whatever the switches
        z = self._rng_static.standard_normal((3, a))
        self.gain_error = params.gain_sigma * z[0] if params.offset_gain else np.zeros(a)
        self.offset_mps = (
            velocity_from_slm(params.offset_sigma_slm * z[1], params) if params.offset_gain else np.zeros(a)
        )
        self._setup(
            params.clock,
            [("linear", 0, 3 * a + 2)],
            oversample=params.oversample,
            n_output_noise=2 * a,
        )
        # unit Gauss-Markov process of the slipstream turbulence, one per channel
        self._turbulence = GaussMarkov(
            np.array([params.turbulence_time_s]), np.ones((1, a)), self.dt_output, z[2]
        )
        dt = self.dt_internal
        tau = params.time_constant_s
        alpha = np.exp(-dt / tau)
        b0 = 1.0 - tau * (1.0 - alpha) / dt
        self._lag_coeffs = (b0, 1.0 - alpha - b0, alpha)
        self._lag_state: tuple[np.ndarray, np.ndarray] | None = None

    def _features(self, truth: Mapping[str, np.ndarray]) -> np.ndarray:
        return _channel_features(truth, self.params, density=self.params.density)

    def _internal(self, t: np.ndarray, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        if not self.params.lag:
            return x
        from ._filters import iir1

        a = self.params.n_sensors
        flow = x[:, :a]
        if self._lag_state is None:  # start at rest on the first value
            self._lag_state = (flow[0].copy(), flow[0].copy())
        b0, b1, alpha = self._lag_coeffs
        y, self._lag_state = iir1(flow, b0, b1, alpha, self._lag_state)
        x[:, :a] = y  # x is this call's own interpolated array
        return x

    def noise_std(self, u_mag: np.ndarray, mean_s2: np.ndarray, mean_s4: np.ndarray) -> np.ndarray:
        """Heteroscedastic noise standard deviation (n, A) in m/s (module docstring)."""
        p = self.params
        var = np.full(u_mag.shape, p.noise_floor_mps**2 if p.noise else 0.0)
        if p.state_noise:
            var = var + (p.turbulence_intensity * u_mag) ** 2
            var = var + (p.rotor_noise_mps**2 * mean_s2 + p.vibration_noise_mps**2 * mean_s4)[:, None]
        return np.sqrt(var)

    def _output(self, t, y, w):
        p = self.params
        a = p.n_sensors
        flow, u_mag, mean_s2, mean_s4 = y[:, :a], y[:, a : 2 * a], y[:, 2 * a], y[:, 2 * a + 1]
        sigma = self.noise_std(u_mag, mean_s2, mean_s4)
        sigma_t = y[:, 2 * a + 2 : 3 * a + 2]
        turb = self._turbulence.step(w[:, a : 2 * a])  # advanced whatever the switch (same draws)
        out = (1.0 + self.gain_error) * flow + self.offset_mps + sigma * w[:, :a]
        if p.turbulence:
            out = out + sigma_t * turb
            sigma = np.sqrt(sigma * sigma + sigma_t * sigma_t)
        if p.saturation:
            v_max = float(velocity_from_slm(p.range_slm, p))
            out = np.clip(out, -v_max, v_max)
        if p.quantisation:
            q = float(velocity_from_slm(1.0 / p.scale_factor_per_slm, p))
            out = np.round(out / q) * q
        return {"flow": out}, {"anemometer_noise_std": sigma}

    def calibration(self) -> dict[str, Any]:
        return {"gain_error": self.gain_error.tolist(), "offset_mps": self.offset_mps.tolist()}


def simulate_anemometer(
    truth: TruthLike, params: AnemometerParams | None = None, rng: np.random.Generator | None = None
) -> Stream:
    """The ``anemometer`` stream of a whole truth trajectory (bulk form of :class:`AnemometerModel`)."""
    return AnemometerModel(params, rng).run(truth).stream


register_sensor_effects(
    "anemometer",
    AnemometerParams,
    {
        "noise": "electronic white noise floor of the flow channels",
        "state_noise": "noise growing with rotor speed, vibration and slipstream turbulence",
        "lag": "first-order response of the thermal sensor (0.5 ms)",
        "offset_gain": "per-unit zero offset and gain error",
        "saturation": "flow range +-200 slm",
        "quantisation": "output resolution 1/140 slm",
        "density": "mass-flow reading: velocity scaled by rho / rho_standard",
        "turbulence": "coloured (Gauss-Markov) slipstream turbulence, decaying with the distance from "
        "each rotor's wake boundary",
    },
)
