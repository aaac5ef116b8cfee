r"""The AIO observer (paper Sec. IV-C, eqs. oberser_on_ground / oberser_in_air), in NED.

Inputs (streams of a :class:`flightlog.Flight`): ``imu`` (``accel`` specific force, ``gyro``,
body FRD, 400 Hz), ``mag`` (``field``, on the IMU's clock), ``baro`` (``pressure``, 200 Hz),
``network`` (``velocity_body`` m/s FRD, ``acceleration`` m/s^2 NED, ``on_ground_probability``, at
the networks' output rate). Output: a stream ``estimate`` with ``position``, ``velocity`` (NED),
``q`` (w, x, y, z), ``accel_bias``, ``velocity_bias``, ``baro_bias``, ``on_ground`` at the IMU's
rate.

Equations, as implemented (``R`` the attitude filter's estimate, :mod:`observer.attitude`;
``k0 = (0, 0, 1)``; ``A_imu = g k0 + R (a_m - b_a)``; ``z_b = P0_z - h`` the barometric
down-position, ``h`` the pressure altitude of :mod:`flightlog.pressure_altitude` above the first
on-ground samples), in the default reading (``accel_bias_in_air="combined"``,
``baro_bias_order=1``; both below)::

    on the ground                         in the air
    dP/dt   = V                           dP/dt   = V - k2 F e_h
    dV/dt   = A_imu - k1 V                dV/dt   = A - k3 e_v
                                          A = alpha A_imu + (1 - alpha) (a_p - R b_a)
    db_a/dt = R^T k0 V                    db_a/dt = R^T (k4 e_v + k5 F e_h)
    (b_w, b_b held)                       db_w/dt = -k6 e_v
                                          db_b/dt = -beta k5_z e_h

    e_v = V + b_w - R v_w      (velocity residual; v_w the velocity estimator's body-frame output)
    e_h = P_z + b_b - z_b      (barometer residual, a scalar on the z axis: F = diag(0, 0, 1))

and as printed in the paper (``accel_bias_in_air="alpha"`` or ``"paper"``, ``baro_bias_order=2``):
``A = alpha A_imu + (1 - alpha) a_p`` and ``db_b/dt = d_b, dd_b/dt = -beta k5_z e_h``, with
Table I's gains as defaults (:class:`ObserverGains`), read as gains per IMU sample
(``gain_units``, below). Readings of the paper, and why:

* **The default reading: the barometer bias of first order, the accelerometer bias acting on the
  whole in-air acceleration.** The paper's text says the barometer bias "is set as a first-order
  equation", its equation has ``dd b_b``; and with its ``alpha = 0`` the printed ``A`` leaves
  ``b_a`` out of the in-air loop while its update ``k4 e_v + k5 e_h`` runs there. As printed, the
  vertical loop has a direction no measurement sees (next bullets: a constant ``V_z`` error
  balanced by ``b_w`` with ``b_b`` ramping) and nothing feeds the barometer back into ``V`` when
  ``alpha = 0``: an acceleration-estimator bias ``delta_z`` ramps ``V_z`` at ``delta_z k6 / (k3 +
  k6)``. With ``b_b`` first order (``db_b/dt = -beta k5 e_h``, the text) and ``b_a`` subtracted
  from the combined ``A`` (so that its in-air update acts, and with ``alpha = 0`` estimates the
  acceleration estimator's bias in the body frame), the barometer anchors the height and the
  loop has no growing or neutral vertical velocity mode (``tests/test_observer.py``). Chosen on
  12 train/val flights of the 203 s manual dataset (``aio dataset`` seed 15; flight_0000, 0001,
  0003, 0004, 0006, 0007, 0010, 0011, 0012, 0013, 0015, 0016) with the default models, final
  drift median / worst: as printed 27.9 / 120.1 m (vertical error -120 m at worst); ``alpha = 1``
  as printed 7.6 / 25.2 m; combined bias with the second-order ``b_b`` 12.6 / 37.4 m; first-order
  ``b_b`` with the bias frozen at ``alpha = 0`` 9.7 / 21.6 m; both (the default) 3.0 / 4.8 m, the
  vertical error below 1.1 m on every flight, the rest horizontal (the velocity estimator's
  horizontal bias, which nothing observes). ``k6_z`` 0, 0.001, 0.02 instead of Table I's 0.005
  gave 3.3 / 5.5, 3.0 / 4.9, 3.4 / 4.4 m: Table I's kept. Trade-off: a jump of the barometer's
  altitude now moves the position (the barometer is trusted for the height; as printed the
  second-order bias took it). Stability (eigenvalues of the one-sample update, measured): at 100,
  200 and 400 Hz with gains per sample every mode is inside or on the unit circle; at 50 Hz one
  grows (+0.0052 1/s), and with gains per second one grows at every rate (+0.077 1/s at 400 Hz),
  so :func:`check_stable_reading` refuses those combinations with one error line (the printed
  reading stays available for them). The figures of the bullets below were measured with the
  printed reading (before this one was chosen) unless they say otherwise.
* **Units of Table I's gains: per IMU sample** (``gain_units="per_sample"``, the default; the
  continuous-time reading, gains in 1/s, stays selectable as ``"per_second"``). Table I gives no
  units. Per sample, every correction ``k e`` of the equations above is applied once per IMU
  sample (400 Hz in the paper, Sec. V-B), the kinematic terms (``V``, ``A``, ``d_b``) over ``dt``::

      V += dt A - k3 e_v        P += dt V - k2 F e_h        b_w += -k6 e_v
      b_a += R^T (k4 e_v + k5 F e_h)    d_b += -beta k5 e_h    b_b += dt d_b
      on the ground: V += dt A_imu - k1 V,  b_a += R^T k0 V

  i.e. the continuous gains ``400 k`` 1/s at 400 Hz. Stability and time constants under it
  (eigenvalues of the one-sample update at 400 Hz, ``tests/test_observer.py`` measures them on
  the compiled step): on the ground the velocity pole is ``1 - k1 = 0.1`` per sample (921 1/s:
  the velocity stays at ``dt dA / k1``, 1e-4 of the per-second reading's ``dA / k1``), the bias
  pole ``k0 / k1`` 1/s is the same in both readings; in the air the horizontal velocity follows
  the velocity estimator with ``1 - k3 = 0.99`` per sample (4 1/s, 0.25 s, against 100 s per
  second), the vertical loop's modes are 6.0, 3.8 and 0.21 1/s (``alpha = 0``); every mode is
  inside or on the unit circle for ``alpha = 0`` and ``alpha = 1``, the modes on it being the
  directions no measurement sees (horizontal position, horizontal ``b_w``, ``b_a`` when
  ``alpha = 0``, and the vertical pair below). Per second, ``alpha = 1`` is unstable (a mode at
  +0.08 1/s: :mod:`eval.odometry`), per sample it is stable. Why this reading: with the trained
  networks the per-second reading cannot give the paper's 5.7 m, since the acceleration
  estimator's bias ``delta`` (0.1-0.5 m/s^2) holds the in-air velocity error at ``delta / k3``
  (tens of m/s); per sample that is ``delta / 4`` m/s. Measured with ``aio run`` (default models
  of ``estimators/models/default``) and ``aio eval`` on 6 TRAIN flights (flight_0001, 0003, 0004,
  0006, 0007, 0011) of a 203 s manual dataset (``aio dataset``, seed 15), final drift median /
  worst: full AIO 2135 / 3362 m per second against 24.8 / 120.1 m per sample; truth-derived
  network outputs 1.07 / 1.40 m against 1.64 / 1.76 m; alpha = 1 879 / 3324 km against
  7.0 / 25.2 m; the velocity estimator alone 13.7 / 26.2 m. On the same flights the on-ground
  velocity before takeoff was at most 0.003 m/s per sample (0.02-0.08 m/s per second). The
  reading is tied to the IMU rate: a log at another rate gets other continuous gains (``400 k``
  at 400 Hz, ``50 k`` at 50 Hz); the per-sample corrections stay stable for any rate
  (``k1 = 0.9 < 2``).
* **The vertical direction no measurement sees.** In the air a constant vertical velocity error
  ``c`` with ``b_w,z = -c`` leaves ``e_v`` at zero, and a barometer bias ramping at ``-c``
  (``d_b = -c``) leaves ``e_h`` at zero: the height then drifts at ``c`` (a Jordan pair at 1 of
  the update, in both readings). Whatever residual ``b_w`` takes while ``V_z`` is wrong feeds it;
  an acceleration-estimator bias ``delta_z`` with ``alpha = 0`` keeps ``e_v = delta_z / k3`` and
  ramps ``b_w`` and with it ``V_z``. On the train flights above, per sample, this is where the
  full AIO's drift is: final error (NED) on flight_0011 (-0.2, 5.4, -119.9) m with ``b_b`` at
  120.5 m (truth 0.19 m), while the horizontal errors stay at 0-7 m. With ``alpha = 1`` the
  accelerometer's bias closes the loop (``b_a`` takes ``k5 e_h``): median 7.0 m.
* **Frames and signs.** The paper's ``P - h + b_b`` mixes a position (NED: z down) with an altitude
  (up). The barometer is read as a down-position ``z_b = P0_z - h``, its model ``z_b = P_z + b_b``,
  so the residual is ``P_z + b_b - z_b`` (the paper's form with ``h`` replaced by ``z_b``). ``b_b``
  is in metres, positive down: a positive pressure bias lowers ``h`` and gives a positive ``b_b``
  (``b_b = dp / (rho g)``, about 8.3 cm per Pa). Likewise ``R v_w = V + b_w`` (residual
  ``V + b_w - R v_w``). ``g`` is ``+9.80665 k0`` (gravity points down in NED); the accelerometer
  measures specific force, so ``A_imu = g k0 + R (a_m - b_a)`` (the paper's ``g + R a_m - b_a``).
  Each correction's sign was checked to make its error decay (``tests/test_observer.py``).
* **The accelerometer bias is a body-frame quantity** (paper eq. imu_model ``a_m = R^T(..) + b_a``),
  so ``b_a`` is kept in the body frame and its inertial-frame update (the paper's ``k0 V``,
  ``k4 e_v + k5 e_h``) is rotated by ``R^T``; on the ground, where ``R`` is constant, this is the
  paper's equation up to the constant rotation, and the output compares directly with the
  simulator's ``truth.imu_accel_bias``. With Table I's ``alpha = 0`` the in-air acceleration is the
  estimator's alone and ``b_a`` does not act in the air; it acts again after landing. The in-air
  update of ``b_a`` is then an open loop (``b_a`` does not feed back into ``e_v`` or ``e_h``): it
  integrates whatever the residuals hold (mostly the barometer's, ``k5 e_h``), and the drifted
  ``b_a`` drives the on-ground velocity after landing at ``db_a / k1``. Measured on simulated 150 s
  manual flights (seeds 1-3) with truth-derived network outputs: ``b_a,z`` moved by +0.04, +0.01,
  -0.01 m/s^2 over the flights (0.04 m/s of on-ground velocity after landing on seed 1); final
  drift 0.89 / 1.60 / 0.56 m with the paper's update, 0.76 / 1.57 / 0.56 m with it frozen (gains
  per second). ``accel_bias_in_air="alpha"`` (the default) scales the in-air update by ``alpha``
  (its observable share: frozen for ``alpha = 0``, the paper's for ``alpha = 1``);
  ``accel_bias_in_air="paper"`` keeps the paper's equation. Per sample the paper's update is 400
  times faster and ran ``b_a`` to 2-11 m/s^2 from the truth over the 6 train flights above
  (|b_a - truth| at the end: 10.4, 1.9, 5.6, 2.9, 11.4, 3.7 m/s^2); frozen: 0.49, 0.05, 0.38,
  0.11, 0.57, 0.03 m/s^2 (the horizontal part, absorbed by the tilt on the ground, is what
  remains) and the on-ground velocity after landing fell from a median 0.005-0.028 m/s to
  0.0001-0.002 m/s; the drift is unchanged (24.8 / 120 m both).
* **Second-order barometer bias.** ``dd b_b = -beta k5 (P - h + b_b)`` needs a state for
  ``d b_b``; it is ``d_b`` above, starting at zero, held on the ground. ``k5`` there is the z entry
  of ``k5 = 0.005 F``.
* **Gains written as matrices** (``E`` identity, ``F = diag(0, 0, 1)``) act per NED axis: ``k2 F``
  and ``k5 F`` on z only (the barometer measures z only), ``k6 F``: only the velocity estimator's
  vertical bias is estimated (the paper's Sec. V-E: horizontal biases are not observable).
* **After landing** the on-ground velocity settles at ``dA / k1`` where ``dA = g (tilt error -
  its on-ground equilibrium)``: on the floor the attitude filter's tilt absorbs the horizontal
  accelerometer bias (it cannot be told from a tilt), in the air its tilt error wanders (the
  magnetometer's hard-iron and current errors pull the gyro-bias estimate), and after touchdown it
  takes the filter's ~10 s to return; meanwhile the position creeps. On a 25 s simulated manual
  flight (seed 5) with truth-derived network outputs the roll error went 0.4 -> 1.4 deg over the
  10 s after touchdown (equilibrium 1.6 deg), the on-ground velocity peaked at 0.15 m/s, and the
  drift went from 0.37 m at touchdown to 1.15 m at the end. This is the paper's observer as printed (no
  position hold on the ground); shrinking ``alpha8`` (0.025 -> 0.005) or ``alpha10`` (0.1 -> 0.03,
  0.01) did not change it much (final drift 0.86-1.37 m on the three tuning flights, seeds
  1000-1002, for every combination tried, against 0.92 / 1.10 / 1.37 m with the defaults).
* **Table I's ``k3 = 0.01`` read per second** (``gain_units="per_second"``) ties the velocity to
  the velocity estimator with a 100 s time constant, so in the air the position is mostly the
  double integral of the acceleration estimator's output, and a velocity error carried into the
  air decays only at that rate. One is always carried: on the ground the velocity settles at
  ``dA / k1``, not zero, for any residual ``dA`` of ``g k0 + R (a_m - b_a)`` (0.01 m/s^2, a
  0.06 deg tilt, gives 0.011 m/s); on a simulated
  150 s manual flight (seed 2) with truth-derived network outputs the velocity error at takeoff was
  (-0.009, 0.009, -0.001) m/s and, with ``k3 = 0``, stayed so for the whole flight. The position
  error at landing on that flight: (-1.53, 1.47, -0.84) m with ``k3 = 0``, (-0.75, 0.76, -0.43) m
  with Table I's 0.01, (0.03, 0.14, 0.09) m with 0.1 and (0.16, 0.07, 0.19) m with 1 (with exact
  network outputs a larger ``k3`` can only help; with trained networks it trades against their
  errors). Per sample (the default) ``k3`` is 4 1/s.
* **Flight status.** The on-ground probability is held between network outputs; the status turns
  "in the air" when it stays below ``p_air`` (0.3) and "on the ground" when it stays above
  ``p_ground`` (0.7) for ``dwell_s`` (0.05 s) without interruption: two thresholds (hysteresis, so a
  probability wandering around 0.5 does not chatter) and a dwell (a single spurious output does not
  switch), 0.05 s being half the takeoff/touchdown delay the status network aims at (issue 14). The
  status starts "on the ground" (the observer starts from on-ground samples).
* **Multi-rate.** The observer is the system above, stepped at each IMU sample (forward Euler over
  the interval since the previous IMU sample, 2.5 ms at 400 Hz; the corrections once per sample
  when the gains are per sample), with the latest network output and the latest barometer sample
  held (zero-order hold) from the time they arrive: each measurement acts at its own rate, from
  the IMU sample at or after its time stamp (a delay of at most one IMU period). The attitude is
  propagated first, in the same IMU sample.
* **Initial state** from the first on-ground samples (``init_s``, 0.5 s): attitude and gyro bias as
  in :mod:`observer.attitude`; ``P = P0`` (the known origin, default zero), ``V = 0``; ``b_a``
  starts at the observable part of the accelerometer bias, ``a_bar (1 - g / |a_bar|)`` (the mean
  specific force's excess over ``g`` along itself; its horizontal part cannot be told from a tilt
  and is absorbed by the initial attitude), the other biases at zero; the barometer's reference
  pressure and temperature are those samples' means, so ``z_b = P0_z`` there. Without the initial
  ``b_a``, Table I's on-ground gains read per second would let the vertical bias (0.2-0.4 m/s^2
  on the simulated IMU) run the on-ground velocity to ``b_a / k1`` (about 0.4 m/s; per sample
  ``b_a dt / k1``, 1 mm/s) and the position with it: the bias loop's slow pole is
  ``k0 / k1 = 0.0011 1/s`` (a 15-minute time constant) in both readings.

Stream and bulk: :class:`AIOObserver` takes samples one at a time (``network``, ``baro``, then
``imu`` returning the state); :func:`run_observer` runs a whole flight in one compiled loop
(:func:`observer.core.run_flight`) over the same compiled per-sample functions, so both give the
same numbers (``tests/test_observer.py``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from flightlog import FieldSpec, Flight, Stream
from flightlog.errors import MissingStreamError, ValidationError
from flightlog.pressure_altitude import G0, altitude_from_pressure

from . import core
from .attitude import AttitudeParams, declination_from_metadata, initial_attitude

E = (1.0, 1.0, 1.0)
F = (0.0, 0.0, 1.0)
#: the readings of Table I's gains (module docstring)
GAIN_UNITS = ("per_sample", "per_second")
#: readings of the in-air accelerometer-bias update (module docstring)
ACCEL_BIAS_IN_AIR = ("alpha", "paper", "combined")


def _scaled(k: float, m: tuple[float, float, float]) -> tuple[float, float, float]:
    return (k * m[0], k * m[1], k * m[2])


@dataclass(frozen=True)
class ObserverGains:
    """Gains of the observer: diagonals of the paper's matrices, defaults from its Table I."""

    k0: tuple[float, float, float] = _scaled(0.001, E)
    k1: tuple[float, float, float] = _scaled(0.9, E)
    k2: tuple[float, float, float] = _scaled(0.01, F)
    k3: tuple[float, float, float] = _scaled(0.01, E)
    k4: tuple[float, float, float] = _scaled(0.001, E)
    k5: tuple[float, float, float] = _scaled(0.005, F)
    k6: tuple[float, float, float] = _scaled(0.005, F)
    alpha: float = 0.0
    beta: float = 0.4


@dataclass(frozen=True)
class ObserverConfig:
    """Everything the observer needs besides its inputs (module docstring)."""

    gains: ObserverGains = field(default_factory=ObserverGains)
    attitude: AttitudeParams = field(default_factory=AttitudeParams)
    p_ground: float = 0.7  # on-ground probability above which the status turns "on the ground"
    p_air: float = 0.3  # ... below which it turns "in the air"
    dwell_s: float = 0.05  # the request must hold this long
    init_s: float = 0.5  # first on-ground samples the initial state is computed from
    use_baro: bool = True
    use_network_status: bool = True
    dead_reckoning: bool = False  # IMU-only: no correction at all, attitude filter unchanged
    #: in-air accelerometer-bias update: "paper" (as printed) or "alpha" (scaled by alpha: frozen
    #: when alpha = 0, where b_a does not act in the air; module docstring)
    accel_bias_in_air: str = "combined"
    #: units of Table I's gains k0..k6 (and of beta k5): "per_sample" (each correction k e applied
    #: once per IMU sample, the paper's 400 Hz) or "per_second" (continuous-time gains, 1/s)
    gain_units: str = "per_sample"
    #: order of the barometer-bias model: 2 (the paper's equation, a bias with a rate) or 1 (the
    #: paper's text, "a first-order equation": db_b/dt = -beta k5 e_h)
    baro_bias_order: int = 1
    gravity: float = G0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class InitialState:
    """What the first on-ground samples give (:func:`initial_state`)."""

    q: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    mag_reference_ned: np.ndarray
    baro_reference_pa: float | None
    baro_reference_k: float | None
    position: np.ndarray


def _where(flight: Flight) -> str:
    return str(flight.metadata.get("path") or flight.metadata.get("source") or "flight")


def initial_state(
    imu_t: np.ndarray,
    accel: np.ndarray,
    gyro: np.ndarray,
    mag: np.ndarray,
    baro_t: np.ndarray | None,
    pressure: np.ndarray | None,
    temperature_c: np.ndarray | None,
    config: ObserverConfig,
    declination_deg: float = 0.0,
    position: np.ndarray | None = None,
) -> InitialState:
    """Initial state from the samples of the first ``config.init_s`` seconds (on the ground)."""
    t0 = imu_t[0]
    sel = imu_t <= t0 + config.init_s
    a_mean = accel[sel].mean(axis=0)
    m_mean = mag[sel].mean(axis=0)
    if not np.linalg.norm(a_mean) > 0.5 * config.gravity:
        raise ValidationError(
            f"observer: mean specific force of the first {config.init_s} s is "
            f"{np.linalg.norm(a_mean):.2f} m/s^2, not a vehicle at rest"
        )
    q0 = initial_attitude(a_mean, m_mean, np.deg2rad(declination_deg))
    from scipy.spatial.transform import Rotation

    mref = Rotation.from_quat(q0, scalar_first=True).apply(m_mean)
    p_ref = t_ref = None
    if baro_t is not None and pressure is not None and len(baro_t):
        bsel = baro_t <= baro_t[0] + config.init_s
        p_ref = float(np.mean(pressure[bsel]))
        t_ref = float(np.mean(temperature_c[bsel])) + 273.15 if temperature_c is not None else 288.15
    pos = np.zeros(3) if position is None else np.asarray(position, dtype=np.float64).reshape(3)
    # at rest the specific force is -g R^T k0: the part of its mean along itself beyond g is the
    # accelerometer bias's observable (vertical) component; the horizontal part tilts q0 instead
    ba0 = a_mean * (1.0 - config.gravity / np.linalg.norm(a_mean))
    return InitialState(q0, gyro[sel].mean(axis=0), ba0, mref, p_ref, t_ref, pos)


def parameter_vector(config: ObserverConfig, init: InitialState) -> np.ndarray:
    """The flat parameter array of :mod:`observer.core`."""
    p = np.zeros(core.N_PARAM)
    a8, a9, a10 = config.attitude.gains
    p[core.P_A8], p[core.P_A9], p[core.P_A10] = a8, a9, a10
    p[core.P_N_AVG] = max(1, int(config.attitude.samples_per_correction))
    p[core.P_HEADING_ONLY] = float(config.attitude.heading_only)
    p[core.P_MREF : core.P_MREF + 3] = init.mag_reference_ned
    p[core.P_G] = config.gravity
    g = config.gains
    for slot, k in (
        (core.P_K0, g.k0),
        (core.P_K1, g.k1),
        (core.P_K2, g.k2),
        (core.P_K3, g.k3),
        (core.P_K4, g.k4),
        (core.P_K5, g.k5),
        (core.P_K6, g.k6),
    ):
        p[slot : slot + 3] = k
    p[core.P_ALPHA], p[core.P_BETA] = g.alpha, g.beta
    p[core.P_P_GROUND], p[core.P_P_AIR], p[core.P_DWELL] = config.p_ground, config.p_air, config.dwell_s
    p[core.P_USE_BARO] = float(config.use_baro)
    p[core.P_USE_NET_ACC_ATT] = float(config.attitude.use_network_acceleration)
    p[core.P_DEAD_RECKONING] = float(config.dead_reckoning)
    p[core.P_USE_NET_STATUS] = float(config.use_network_status)
    if config.accel_bias_in_air not in ACCEL_BIAS_IN_AIR:
        raise ValidationError(
            f"observer: accel_bias_in_air must be one of {', '.join(ACCEL_BIAS_IN_AIR)}, "
            f"got {config.accel_bias_in_air!r}"
        )
    p[core.P_BA_AIR_GAIN] = g.alpha if config.accel_bias_in_air == "alpha" else 1.0
    p[core.P_BA_COMBINED] = 1.0 if config.accel_bias_in_air == "combined" else 0.0
    if config.baro_bias_order not in (1, 2):
        raise ValidationError(f"observer: baro_bias_order must be 1 or 2, got {config.baro_bias_order!r}")
    p[core.P_BB_FIRST_ORDER] = 1.0 if config.baro_bias_order == 1 else 0.0
    if config.gain_units not in GAIN_UNITS:
        raise ValidationError(
            f"observer: gain_units must be one of {', '.join(GAIN_UNITS)}, got {config.gain_units!r}"
        )
    p[core.P_PER_SAMPLE] = 1.0 if config.gain_units == "per_sample" else 0.0
    return p


def state_vector(init: InitialState) -> np.ndarray:
    """The flat state array of :mod:`observer.core` at the initial state."""
    s = np.zeros(core.N_SLOTS)
    s[core.S_Q : core.S_Q + 4] = init.q
    s[core.S_BG : core.S_BG + 3] = init.gyro_bias
    s[core.S_POS : core.S_POS + 3] = init.position
    s[core.S_BA : core.S_BA + 3] = init.accel_bias
    s[core.S_ON_GROUND] = 1.0
    s[core.S_CANDIDATE_SINCE] = np.nan
    s[core.S_ZBARO] = init.position[2]
    return s


class AIOObserver:
    """The observer as a stream: feed samples in time order (at equal times, network and barometer
    samples before the IMU sample), read the state after each IMU sample.

    Build it with the initial state (:func:`initial_state`, from the first on-ground samples), then
    feed every sample from the start of the flight, those first samples included.
    """

    def __init__(self, init: InitialState, config: ObserverConfig | None = None):
        self.config = config or ObserverConfig()
        self.init = init
        self.p = parameter_vector(self.config, init)
        self.s = state_vector(init)

    def network(self, t: float, velocity_body, acceleration, on_ground_probability: float) -> None:
        core.network_sample(
            self.s,
            np.asarray(velocity_body, dtype=np.float64),
            np.asarray(acceleration, dtype=np.float64),
            float(on_ground_probability),
        )

    def baro(self, t: float, pressure_pa: float) -> None:
        if self.init.baro_reference_pa is None:
            raise MissingStreamError("observer: barometer sample given but no barometer reference")
        h = altitude_from_pressure(
            np.asarray([pressure_pa], dtype=np.float64),
            p1=self.init.baro_reference_pa,
            t1=self.init.baro_reference_k,
        )[0]
        core.baro_sample(self.s, float(self.init.position[2] - h))

    def imu(self, t: float, accel, gyro, mag) -> dict[str, np.ndarray]:
        core.imu_sample(
            self.s,
            self.p,
            float(t),
            np.asarray(accel, dtype=np.float64),
            np.asarray(gyro, dtype=np.float64),
            np.asarray(mag, dtype=np.float64),
        )
        return state_fields(self.s[None, : core.N_STATE])


def state_fields(rows: np.ndarray) -> dict[str, np.ndarray]:
    """The contract fields of ``estimate`` from rows of the state array."""
    return {
        "position": rows[:, core.S_POS : core.S_POS + 3].copy(),
        "velocity": rows[:, core.S_VEL : core.S_VEL + 3].copy(),
        "q": rows[:, core.S_Q : core.S_Q + 4].copy(),
        "accel_bias": rows[:, core.S_BA : core.S_BA + 3].copy(),
        "velocity_bias": rows[:, core.S_BW : core.S_BW + 3].copy(),
        "baro_bias": rows[:, core.S_BB].copy(),
        "on_ground": rows[:, core.S_ON_GROUND] > 0.5,
    }


#: units, frames and interpolation of the ``estimate`` stream's fields
ESTIMATE_SPECS = {
    "position": FieldSpec("m", "ned", "linear"),
    "velocity": FieldSpec("m/s", "ned", "linear"),
    "q": FieldSpec("1", "body->ned", "quat"),
    "accel_bias": FieldSpec("m/s^2", "frd", "linear"),
    "velocity_bias": FieldSpec("m/s", "ned", "linear"),
    "baro_bias": FieldSpec("m", "ned", "linear"),
    "on_ground": FieldSpec("bool", "", "hold"),
}


@dataclass
class ObserverInputs:
    """The arrays the observer reads from a flight (checked once)."""

    t_imu: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray
    mag: np.ndarray
    t_net: np.ndarray
    net_vb: np.ndarray
    net_acc: np.ndarray
    net_pg: np.ndarray
    t_baro: np.ndarray
    pressure: np.ndarray
    temperature_c: np.ndarray | None


def observer_inputs(
    flight: Flight, config: ObserverConfig, network: str | None = "network"
) -> ObserverInputs:
    """The observer's input arrays; one :class:`MissingStreamError` naming everything absent."""
    needs = ["imu.accel", "imu.gyro", "mag.field"]
    if config.use_baro and not config.dead_reckoning:
        needs.append("baro.pressure")
    if network is not None and not config.dead_reckoning:
        needs += [f"{network}.velocity_body", f"{network}.acceleration", f"{network}.on_ground_probability"]
    try:
        flight.require(*needs)
    except MissingStreamError as exc:
        raise MissingStreamError(f"{_where(flight)}: observer needs {', '.join(needs)}: {exc}") from None
    imu = flight["imu"]
    mag = flight["mag"]
    mag_field = mag["field"] if np.array_equal(mag.t, imu.t) else mag.resample(imu.t)["field"]
    if network is not None and not config.dead_reckoning:
        net = flight[network]
        t_net = net.t
        vb = np.ascontiguousarray(net["velocity_body"], dtype=np.float64)
        acc = np.ascontiguousarray(net["acceleration"], dtype=np.float64)
        pg = np.ascontiguousarray(net["on_ground_probability"], dtype=np.float64).reshape(-1)
    else:
        t_net, vb, acc, pg = np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    if "baro" in flight and "pressure" in flight["baro"]:
        baro = flight["baro"]
        t_baro, pressure = baro.t, np.asarray(baro["pressure"], dtype=np.float64)
        temp = np.asarray(baro["temperature"], dtype=np.float64) if "temperature" in baro else None
    else:
        t_baro, pressure, temp = np.zeros(0), np.zeros(0), None
    return ObserverInputs(
        np.ascontiguousarray(imu.t, dtype=np.float64),
        np.ascontiguousarray(imu["accel"], dtype=np.float64),
        np.ascontiguousarray(imu["gyro"], dtype=np.float64),
        np.ascontiguousarray(mag_field, dtype=np.float64),
        np.ascontiguousarray(t_net, dtype=np.float64),
        vb,
        acc,
        pg,
        np.ascontiguousarray(t_baro, dtype=np.float64),
        pressure,
        temp,
    )


def flight_initial_state(
    flight: Flight, config: ObserverConfig, inputs: ObserverInputs, position: np.ndarray | None = None
) -> InitialState:
    """:func:`initial_state` from a flight (declination from the config, else its metadata)."""
    decl = config.attitude.declination_deg
    if decl is None:
        decl = declination_from_metadata(flight.metadata)
    use_baro = len(inputs.t_baro) > 0
    return initial_state(
        inputs.t_imu,
        inputs.accel,
        inputs.gyro,
        inputs.mag,
        inputs.t_baro if use_baro else None,
        inputs.pressure if use_baro else None,
        inputs.temperature_c,
        config,
        decl,
        position,
    )


#: lowest IMU rate (Hz) at which the default reading is stable with Table I's gains per sample
MIN_RATE_COMBINED_HZ = 100.0


def check_stable_reading(config: ObserverConfig, t_imu: np.ndarray, where: str = "flight") -> None:
    """Refuse the combinations of readings whose in-air loop grows (module docstring): the
    combined accelerometer bias with gains per second (a mode at +0.077 1/s at 400 Hz), or with
    gains per sample below :data:`MIN_RATE_COMBINED_HZ` (+0.0052 1/s at 50 Hz), both measured on
    the compiled update (``tests/test_observer.py``)."""
    if config.accel_bias_in_air != "combined":
        return
    printed = "accel_bias_in_air='alpha', baro_bias_order=2"
    if config.gain_units == "per_second":
        raise ValidationError(
            f"{where}: observer: gain_units='per_second' with accel_bias_in_air='combined' is "
            f"unstable (a growing in-air mode); use the printed reading ({printed}) with it"
        )
    if len(t_imu) > 10:
        rate = 1.0 / float(np.median(np.diff(t_imu)))
        if rate < MIN_RATE_COMBINED_HZ:
            raise ValidationError(
                f"{where}: observer: IMU at {rate:.0f} Hz; Table I's gains per sample with "
                f"accel_bias_in_air='combined' are stable from {MIN_RATE_COMBINED_HZ:.0f} Hz up; "
                f"resample the IMU or use the printed reading ({printed})"
            )


def run_observer_rows(
    flight: Flight,
    config: ObserverConfig | None = None,
    network: str | None = "network",
    position: np.ndarray | None = None,
    init: InitialState | None = None,
) -> tuple[np.ndarray, np.ndarray, InitialState]:
    """The observer over a whole flight in one compiled loop: IMU times, the full state after each
    IMU sample (rows of :mod:`observer.core`'s state, the gyro bias included) and the initial state
    (``init``: given instead of computed from the first samples)."""
    config = config or ObserverConfig()
    inputs = observer_inputs(flight, config, network)
    if network is not None and not config.dead_reckoning and np.any(inputs.net_pg < config.p_air):
        check_stable_reading(config, inputs.t_imu, _where(flight))
    if init is None:
        init = flight_initial_state(flight, config, inputs, position)
    p = parameter_vector(config, init)
    s = state_vector(init)
    if init.baro_reference_pa is not None and config.use_baro:
        z_baro = init.position[2] - altitude_from_pressure(
            inputs.pressure, p1=init.baro_reference_pa, t1=init.baro_reference_k
        )
        t_baro = inputs.t_baro
    else:
        z_baro, t_baro = np.zeros(0), np.zeros(0)
    out = np.empty((len(inputs.t_imu), core.N_STATE))
    core.run_flight(
        s,
        p,
        inputs.t_imu,
        inputs.accel,
        inputs.gyro,
        inputs.mag,
        inputs.t_net,
        inputs.net_vb,
        inputs.net_acc,
        inputs.net_pg,
        np.ascontiguousarray(t_baro),
        np.ascontiguousarray(z_baro),
        out,
    )
    return inputs.t_imu.copy(), out, init


def run_observer(
    flight: Flight,
    config: ObserverConfig | None = None,
    network: str | None = "network",
    position: np.ndarray | None = None,
    name: str = "estimate",
) -> Stream:
    """The observer over a whole flight: the stream ``name`` (default ``estimate``) at the IMU rate.

    ``network``: the name of the stream with the networks' outputs (``None``: none, e.g. IMU-only
    dead reckoning); ``position``: the known origin ``P0`` (default zero).
    """
    t, rows, _ = run_observer_rows(flight, config, network, position)
    return Stream(name, t, state_fields(rows), ESTIMATE_SPECS)


def gyro_bias_from_rows(rows: np.ndarray) -> np.ndarray:
    """The attitude filter's gyro-bias estimate (rad/s, body) from state rows."""
    return rows[:, core.S_BG : core.S_BG + 3]
