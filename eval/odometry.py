"""Odometry over whole flights: the AIO observer and its baselines, and their metrics against truth.

:func:`run_odometry` adds to a flight the stream ``estimate`` (the full AIO: estimators' ``network``
stream + :func:`observer.run_observer` with Table I's gains) and the baselines, as streams
``estimate_<name>`` with the same fields (:data:`BASELINES`):

* ``imu``: IMU-only dead reckoning with the same attitude filter (no network, no barometer, no
  correction);
* ``velocity``: integration of the velocity network alone, ``P = P0 + int R v_w dt`` with the AIO's
  attitude (the paper's grey curves, Fig. fusion);
* ``no_baro``: the observer without the barometer;
* ``no_accel``: the observer without the acceleration estimator (``alpha = 1``: the accelerometer
  drives the in-air velocity). With Table I's gains read per second this observer is unstable on
  the vertical axis (the loop ``dp = v - k2 e``, ``dv = -b - k3 v``, ``db = k4 v + k5 e`` fails
  Routh-Hurwitz: ``(k2 + k3)(k2 k3 + k4) = 2.2e-5 < k2 k4 + k5 = 5.0e-3``); read per IMU sample
  (:class:`observer.ObserverConfig` ``gain_units="per_sample"``, the default) it is stable
  (see :mod:`observer.aio`);
* ``truth_network``: the observer fed truth-derived network outputs (:func:`observer.truth_network`;
  simulated flights only), which isolates the observer's error from the networks'.

:func:`evaluate` measures each estimate against the reference trajectory (``truth``, else
``mocap``): final and maximum position drift, drift as % of the distance flown, ATE and RPE,
velocity RMSE (NED and body), attitude RMSE, and the final bias estimates beside the truth biases
the simulator records.

ATE and RPE are computed with evo's library (``evo.core.trajectory.PoseTrajectory3D``,
``evo.core.sync.associate_trajectories`` with ``SyncMethod.interpolation``: the reference is
interpolated (positions linearly, attitudes by slerp) at the estimate's time stamps;
``evo.core.metrics.APE`` / ``RPE``, translation part, RMSE), on the estimate's samples thinned to
at most :data:`TRAJECTORY_RATE_HZ` (every k-th sample, no interpolation of the estimate):

* ``ate_m``: APE with **no alignment**: the odometry starts at the known origin ``P0`` (the
  reference's first position) in the reference's NED frame, so any offset is the method's error;
* ``ate_posyaw_m``: APE after the **posyaw** alignment, for comparison with VIO papers: the
  rotation about the vertical (NED ``z``) by a yaw angle and the translation that together
  minimise the summed squared position error over the whole flight (Umeyama's least squares with
  the rotation restricted to yaw and the scale fixed at 1; the "posyaw" of rpg_trajectory_evaluation,
  Zhang & Scaramuzza, IROS 2018, the 4 degrees of freedom a gravity-aware odometry cannot observe).
  evo 1.38 offers only the full 6/7-DoF Umeyama alignment (``align``, ``correct_scale``,
  ``correct_only_scale``) and the first-pose ``align_origin``, so the yaw and translation are solved
  here in closed form (:func:`posyaw_alignment`) and applied with evo's ``transform``;
* ``rpe_m``: RPE of the position displacement over ``RPE_DELTA_S`` (10 s) in the inertial frame,
  every sample a window start (evo ``all_pairs``, delta in frames of the thinned clock); the
  trajectories are given to evo with identity attitudes, so its relative translation is exactly
  ``|(p_j - p_i) - (p_ref_j - p_ref_i)|``, the drift accrued over the window;
* ``rpe_se3_m`` (JSON only): evo's standard SE(3) RPE with the estimated and the reference
  attitudes, ``|R_i^T (p_j - p_i) - R_ref_i^T (p_ref_j - p_ref_i)|``: also charges the attitude
  filter's heading error at the window start.

:func:`trajectory_errors_numpy` computes the same four numbers in numpy from the same samples (the
cross-check of ``tests/test_odometry.py``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightlog import Flight, Stream
from flightlog.errors import MissingStreamError
from flightlog.frames import rotate_to_body, rotate_to_inertial
from observer import ObserverConfig, attitude_errors_deg, run_observer, truth_network
from observer.aio import ESTIMATE_SPECS

#: the baselines ``aio run`` computes beside the full AIO, in table order
BASELINES = ("truth_network", "no_baro", "no_accel", "velocity", "imu")
#: what each one is, for tables and reports
BASELINE_TITLES = {
    "estimate": "AIO (networks + observer)",
    "truth_network": "observer, truth-derived network",
    "no_baro": "AIO without barometer",
    "no_accel": "AIO without acceleration net (alpha=1)",
    "velocity": "velocity network alone, integrated",
    "imu": "IMU-only dead reckoning",
    "attitude": "attitude filter alone (real log)",
}
#: the other rows ``aio eval`` can print
OTHER_TITLES = {"pressure_altitude": "pressure altitude (real log)"}
#: standard gravity (m/s^2), the hydrostatic ``dp = rho g dh`` of the pressure-altitude reading
G0 = 9.80665
#: window of the relative position error (s)
RPE_DELTA_S = 10.0
#: highest rate of the estimate samples ATE and RPE are computed on (Hz): 10 s RPE windows hold
#: 100 samples, and evo's per-pose loops stay under a second per estimate stream of a 203 s flight
TRAJECTORY_RATE_HZ = 10.0


@dataclass(frozen=True)
class OdometryConfig:
    """The observer's configuration and which baselines to compute."""

    observer: ObserverConfig = dataclasses.field(default_factory=ObserverConfig)
    baselines: tuple[str, ...] = BASELINES
    truth_network_rate_hz: float = 100.0


def reference(flight: Flight) -> Stream | None:
    """The ground-truth trajectory: ``truth`` (simulator), else ``mocap`` (real logs), else None."""
    for name in ("truth", "mocap"):
        if name in flight and "position" in flight[name]:
            return flight[name]
    return None


def known_origin(flight: Flight) -> np.ndarray:
    """``P0``: the reference trajectory's first position (the odometry starts at a known origin),
    zero without one."""
    ref = reference(flight)
    return np.zeros(3) if ref is None else np.asarray(ref["position"][0], dtype=np.float64)


def integrate_velocity(flight: Flight, attitude: Stream, origin: np.ndarray, name: str) -> Stream:
    """The velocity network alone: ``P = P0 + int R v_w dt`` (trapezoid) on the network's clock,
    with the attitude of ``attitude`` (slerped to that clock)."""
    net = flight["network"]
    q = attitude.resample(np.clip(net.t, attitude.t[0], attitude.t[-1]))["q"]
    v = rotate_to_inertial(q, np.asarray(net["velocity_body"], dtype=np.float64))
    dt = np.diff(net.t)[:, None]
    pos = origin + np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (v[1:] + v[:-1]) * dt, axis=0)])
    n = len(net.t)
    pg = np.asarray(net["on_ground_probability"], dtype=np.float64).reshape(-1)
    fields = {
        "position": pos,
        "velocity": v,
        "q": q,
        "accel_bias": np.zeros((n, 3)),
        "velocity_bias": np.zeros((n, 3)),
        "baro_bias": np.zeros(n),
        "on_ground": pg > 0.5,
    }
    return Stream(name, net.t.copy(), fields, ESTIMATE_SPECS)


def run_odometry(flight: Flight, estimator=None, config: OdometryConfig | None = None) -> Flight:
    """``flight`` with ``network`` (from ``estimator`` if given, else the flight's own), ``estimate``
    and ``estimate_<baseline>`` for each baseline the flight supports (module docstring)."""
    config = config or OdometryConfig()
    unknown = sorted(set(config.baselines) - set(BASELINES))
    if unknown:
        raise ValueError(f"unknown baselines {unknown} (known: {', '.join(BASELINES)})")
    if estimator is not None:
        flight = estimator.predict(flight)
    if "network" not in flight:
        raise MissingStreamError(
            f"{flight.metadata.get('source', 'flight')}: no stream 'network' and no models to compute it"
        )
    p0 = known_origin(flight)
    obs = config.observer
    est = run_observer(flight, obs, "network", position=p0, name="estimate")
    out = flight.with_stream(est)
    for b in config.baselines:
        name = f"estimate_{b}"
        if b == "imu":
            s = run_observer(flight, dataclasses.replace(obs, dead_reckoning=True), None, p0, name)
        elif b == "no_baro":
            s = run_observer(flight, dataclasses.replace(obs, use_baro=False), "network", p0, name)
        elif b == "no_accel":
            gains = dataclasses.replace(obs.gains, alpha=1.0)
            s = run_observer(flight, dataclasses.replace(obs, gains=gains), "network", p0, name)
        elif b == "velocity":
            s = integrate_velocity(flight, est, p0, name)
        else:  # truth_network
            if "truth" not in flight:
                continue
            tn = truth_network(flight, config.truth_network_rate_hz, name="network_truth")
            s = run_observer(flight.with_stream(tn), obs, "network_truth", p0, name)
        out = out.with_stream(s)
    return out


#: the attitude filter's stream on a real log where the full observer does not run (field ``q``)
ATTITUDE_STREAM = "estimate_attitude"
#: the barometer's pressure altitude on a real log (fields ``height`` m up, ``down`` m NED)
PRESSURE_ALTITUDE_STREAM = "pressure_altitude"


def _needs_reason(flight: Flight, needs: Iterable[str]) -> str:
    """``no anemometer stream; no field gyro in imu`` for the ``stream.field`` names absent."""
    from flightlog.capabilities import has

    out: list[str] = []
    for need in needs:
        if has(flight, need):
            continue
        stream, _, fld = need.partition(".")
        text = f"no {stream} stream" if stream not in flight else f"no field {fld} in {stream}"
        if text not in out:
            out.append(text)
    return "; ".join(out)


def _attitude_reference(flight: Flight) -> tuple[str, Stream] | None:
    """The attitude to evaluate against, in the capability map's order (truth, mocap, the flight
    controller's ``attitude``): ``(stream.field, stream)``."""
    for name in ("truth", "mocap", "attitude"):
        if name in flight and "q" in flight[name]:
            return f"{name}.q", flight[name]
    return None


def starts_at_rest(flight: Flight, config: ObserverConfig | None = None) -> bool:
    """Whether the log starts still (on the floor, or hovering in place), so that the observer may
    start at zero velocity: the capability map's rule, :func:`flightlog.capabilities.starts_still`,
    over the observer's ``init_s`` with its ``gravity`` (one rule for the map and ``aio run``)."""
    from flightlog.capabilities import starts_still

    config = config or ObserverConfig()
    return starts_still(flight, config.init_s, config.gravity)


def _start_state(flight: Flight, config: ObserverConfig, origin: np.ndarray, rest: bool):
    """The observer's initial state on a log without a magnetometer, and how it was obtained:
    roll, pitch, gyro and accelerometer bias from the first ``init_s`` s when the log starts at
    rest (as :func:`observer.initial_state` does); the heading from the reference attitude's first
    sample (the odometry starts at a known pose, as it starts at the known origin), else 0 (north:
    no reference and no magnetometer). A log starting in flight takes its whole attitude from the
    reference, with zero biases; without a reference attitude it has no initial state (None)."""
    from scipy.spatial.transform import Rotation

    from observer import InitialState, initial_attitude

    imu = flight["imu"]
    t = np.asarray(imu.t, np.float64)
    sel = t <= t[0] + config.init_s
    a_mean = np.asarray(imu["accel"], np.float64)[sel].mean(axis=0)
    att = _attitude_reference(flight)
    q_ref0 = None if att is None else np.asarray(att[1].resample(t[:1])["q"][0], np.float64)
    if rest:
        tilt = initial_attitude(a_mean, np.array([1.0, 0.0, 0.0]))
        _, pitch, roll = Rotation.from_quat(tilt, scalar_first=True).as_euler("ZYX")
        yaw = 0.0 if q_ref0 is None else Rotation.from_quat(q_ref0, scalar_first=True).as_euler("ZYX")[0]
        q0 = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat(scalar_first=True)
        bg0 = np.asarray(imu["gyro"], np.float64)[sel].mean(axis=0)
        ba0 = a_mean * (1.0 - config.gravity / np.linalg.norm(a_mean))
        how = f"roll, pitch and biases from the first {config.init_s:g} s at rest, heading from " + (
            att[0] if att else "nowhere (no magnetometer, no reference attitude: 0, north)"
        )
    elif q_ref0 is not None:
        q0, bg0, ba0 = q_ref0, np.zeros(3), np.zeros(3)
        how = f"attitude from {att[0]} at the first sample (the log starts in flight), biases 0"
    else:
        return None, "the log starts in flight and has no reference attitude to start from"
    q0 = np.asarray(q0, np.float64) * (1.0 if q0[0] >= 0 else -1.0)
    return InitialState(q0, bg0, ba0, np.zeros(3), None, None, np.asarray(origin, np.float64)), how


def _imu_only(flight: Flight, config: ObserverConfig, origin: np.ndarray, name: str, rest: bool):
    """The observer in dead-reckoning mode (IMU only, the attitude filter unchanged) on a real log:
    ``(stream or None, how it started)``. With a magnetometer and a rest start, the observer's own
    initial state; else :func:`_start_state`'s, and without a magnetometer the heading is left to
    the gyro (``alpha10 = 0``, a zero field)."""
    from observer.aio import run_observer_rows, state_fields

    cfg = dataclasses.replace(config, dead_reckoning=True, use_baro=False)
    has_mag = "mag" in flight and "field" in flight["mag"]
    if has_mag and rest:
        return run_observer(flight, cfg, None, origin, name), "initial state from the first samples at rest"
    init, how = _start_state(flight, cfg, origin, rest)
    if init is None:
        return None, how
    imu = flight["imu"]
    if has_mag:
        fl = flight
    else:
        mag = Stream("mag", imu.t, {"field": np.zeros((len(imu.t), 3))}, {"field": "gauss"})
        fl = Flight([imu, mag], dict(flight.metadata))
        cfg = dataclasses.replace(cfg, attitude=dataclasses.replace(cfg.attitude, alpha10=0.0))
        how += "; no magnetometer: the heading follows the gyro alone"
    t, rows, _ = run_observer_rows(fl, cfg, None, origin, init)
    return Stream(name, t, state_fields(rows), ESTIMATE_SPECS), how


def _pressure_altitude(flight: Flight, origin: np.ndarray) -> Stream:
    """Height above the mean pressure of the first ``init_s`` s (the observer's reference;
    :func:`flightlog.pressure_altitude.altitude_from_pressure`, with the baro's temperature where it
    has one) and the down-position it gives from the origin."""
    from flightlog.pressure_altitude import altitude_from_pressure

    baro = flight["baro"]
    p = np.asarray(baro["pressure"], np.float64)
    sel = baro.t <= baro.t[0] + ObserverConfig().init_s
    t1 = 288.15  # K, the standard atmosphere's, without a temperature reading
    if "temperature" in baro:
        t1 = float(np.mean(np.asarray(baro["temperature"], np.float64)[sel])) + 273.15
    h = altitude_from_pressure(p, p1=float(np.mean(p[sel])), t1=t1)
    return Stream(
        PRESSURE_ALTITUDE_STREAM,
        baro.t.copy(),
        {"height": h, "down": float(origin[2]) - h},
        {"height": "m", "down": {"unit": "m", "frame": "ned"}},
    )


def run_supported(
    flight: Flight, estimator=None, config: OdometryConfig | None = None
) -> tuple[Flight, list[tuple[str, str]]]:
    """``aio run`` on a real log (no simulator ``truth``): the parts of :func:`run_odometry` the
    log's streams support, and ``(part, reason)`` for each part skipped.

    * each network of ``estimator`` whose inputs the log has (the ``network`` stream holds their
      outputs); the others are skipped, naming what they lack;
    * the full AIO (``estimate``) and the baselines as in :func:`run_odometry`, each where its
      inputs are there (the observer needs the three networks' outputs, the IMU and the
      magnetometer, the full AIO and ``no_accel`` the barometer too; ``truth_network`` simulator
      truth, which a real log never has);
    * without a magnetometer (no public real log has one), the IMU-only dead reckoning
      (``estimate_imu``) with the heading left to the gyro, from :func:`_start_state`'s initial
      state; a log recorded in flight only (DIDO) has no rest period to start the dead reckoning
      from (its initial velocity is unknown to the observer), so only the attitude filter runs;
    * where the full AIO does not run, the attitude filter alone: :data:`ATTITUDE_STREAM` (field
      ``q``; the dead reckoning's own attitude, which is the filter's);
    * with a barometer, :data:`PRESSURE_ALTITUDE_STREAM`.

    How the dead reckoning and the attitude filter started (and that the heading follows the gyro
    alone without a magnetometer, as the capability map's "dead reckoning" row says) is the
    result's ``metadata["run_notes"]``.
    """
    from flightlog.capabilities import has

    config = config or OdometryConfig()
    obs = config.observer
    skipped: list[tuple[str, str]] = []
    out = flight
    if estimator is not None:
        from estimators import Estimator

        ok = {}
        for name, net in estimator.networks.items():
            needs = [f"{c['stream']}.{c['field']}" for c in net.definition["inputs"]]
            why = _needs_reason(flight, needs)
            if why:
                skipped.append((f"{name} network", why))
            else:
                ok[name] = net
        if ok:
            out = Estimator(ok).predict(out)
    net_fields = ("velocity_body", "acceleration", "on_ground_probability")
    net_missing = [f for f in net_fields if not has(out, f"network.{f}")]
    if "network" in out:
        net_why = f"the network stream lacks {', '.join(net_missing)}"
    else:
        net_why = "no network outputs (" + ("no models" if estimator is None else "networks skipped") + ")"
    imu_why = _needs_reason(out, ("imu.accel", "imu.gyro"))
    mag_why = _needs_reason(out, ("mag.field",))
    baro_why = _needs_reason(out, ("baro.pressure",))
    p0 = known_origin(out)

    def why_of(*parts: str) -> str:
        return "; ".join(p for p in parts if p)

    observer_why = why_of(net_why if net_missing else "", imu_why, mag_why)
    result = out
    est = None
    full_why = why_of(observer_why, baro_why)
    if full_why:
        skipped.append(("AIO observer (estimate)", full_why))
    else:
        est = run_observer(out, obs, "network", position=p0, name="estimate")
        result = result.with_stream(est)
    rest = not imu_why and starts_at_rest(out, obs)
    filt: dict[str, tuple] = {}

    def imu_only() -> tuple:
        """The dead reckoning (its attitude is the attitude filter's), computed once."""
        if "run" not in filt:
            filt["run"] = (None, imu_why) if imu_why else _imu_only(out, obs, p0, "estimate_imu", rest)
        return filt["run"]

    for b in config.baselines:
        name = f"estimate_{b}"
        label = f"baseline {name} ({BASELINE_TITLES[b]})"
        if b == "truth_network":
            skipped.append((label, "no simulator truth (a real log)"))
            continue
        if b in ("no_baro", "no_accel"):
            why = why_of(observer_why, baro_why if b == "no_accel" else "")
            if why:
                skipped.append((label, why))
                continue
            cfg = (
                dataclasses.replace(obs, use_baro=False)
                if b == "no_baro"
                else dataclasses.replace(obs, gains=dataclasses.replace(obs.gains, alpha=1.0))
            )
            s = run_observer(out, cfg, "network", p0, name)
        elif b == "velocity":
            if not has(out, "network.velocity_body"):
                skipped.append((label, "no velocity network output"))
                continue
            att, why = (est, "") if est is not None else imu_only()
            if att is None:
                skipped.append((label, f"no attitude: {why}"))
                continue
            s = integrate_velocity(out, att, p0, name)
        else:  # imu
            s, why = imu_only()
            if s is None or not rest:
                why = why if s is None else "the log starts moving; the observer starts at zero velocity"
                skipped.append((label, why))
                continue
        result = result.with_stream(s)
    if est is None:
        s, why = imu_only()
        if s is None:
            skipped.append(("attitude filter", why))
        else:
            result = result.with_stream(_attitude_only(s))
    if baro_why:
        skipped.append(("pressure altitude", baro_why))
    else:
        result = result.with_stream(_pressure_altitude(out, p0))
    if "run" in filt and filt["run"][0] is not None:
        used = [n for n in ("estimate_imu", ATTITUDE_STREAM) if n in result]
        if used:
            meta = dict(result.metadata)
            meta["run_notes"] = [f"{' and '.join(used)}: {filt['run'][1]}"]
            result = Flight(result.streams, meta)
    return result, skipped


def _attitude_only(s: Stream) -> Stream:
    return Stream(ATTITUDE_STREAM, s.t.copy(), {"q": s["q"]}, {"q": ESTIMATE_SPECS["q"]})


def run_metadata(result: Flight, source: str | Path, models: str, config: OdometryConfig) -> Flight:
    """``result`` with the metadata ``odometry`` that ``aio run`` records: the input file, the
    models, the observer's configuration (gains) and the baselines computed."""
    meta = dict(result.metadata)
    meta["odometry"] = {
        "input": str(source),
        "models": models,
        "observer": config.observer.to_dict(),
        "baselines": [n for n in result.streams if n.startswith("estimate_")],
    }
    return type(result)(result.streams, meta)


def estimate_names(flight: Flight) -> list[str]:
    """The estimate streams of a result, the full AIO first, then the baselines in table order."""
    names = ["estimate"] if "estimate" in flight else []
    names += [f"estimate_{b}" for b in BASELINES if f"estimate_{b}" in flight]
    names += sorted(n for n in flight.streams if n.startswith("estimate_") and n not in names)
    return names


def posyaw_alignment(p_est: np.ndarray, p_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` minimising ``sum |R p_est + t - p_ref|^2`` with ``R`` a rotation about the vertical
    (NED ``z``): the yaw ``atan2(sum (a x b)_z, sum a . b)`` over the horizontal components of the
    centred points ``a = p_est - mean``, ``b = p_ref - mean`` (Umeyama's least squares restricted to
    yaw, scale 1), then ``t = mean(p_ref) - R mean(p_est)``."""
    me, mr = p_est.mean(axis=0), p_ref.mean(axis=0)
    a, b = p_est[:, :2] - me[:2], p_ref[:, :2] - mr[:2]
    yaw = math.atan2(
        np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])
    )
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rot, mr - rot @ me


def _thin(t: np.ndarray) -> np.ndarray:
    """Indices of every k-th sample, k such that the rate is at most ``TRAJECTORY_RATE_HZ``."""
    if len(t) < 2:
        return np.arange(len(t))
    rate = 1.0 / float(np.median(np.diff(t)))
    return np.arange(0, len(t), max(1, math.ceil(rate / TRAJECTORY_RATE_HZ - 1e-9)))


def _rpe_frames(t: np.ndarray) -> int:
    """``RPE_DELTA_S`` in frames of the (uniform) clock ``t``."""
    return max(1, int(round(RPE_DELTA_S / float(np.median(np.diff(t))))))


def trajectory_errors(t: np.ndarray, p: np.ndarray, q: np.ndarray, ref: Stream) -> dict:
    """ATE (none, posyaw) and RPE (inertial, SE(3)) of the estimate samples ``(t, p, q)`` against
    the reference stream, with evo (module docstring). ``t`` within the reference's span."""
    import copy
    import logging

    from evo.core import lie_algebra, sync
    from evo.core import metrics as evo_metrics
    from evo.core.sync_method import SyncMethod
    from evo.core.trajectory import PoseTrajectory3D

    logging.getLogger("evo").setLevel(logging.WARNING)
    k = _thin(t)
    t, p, q = t[k], np.asarray(p[k], np.float64), np.asarray(q[k], np.float64)
    ident = np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
    q_ref = np.asarray(ref["q"], np.float64) if "q" in ref else np.tile([1.0, 0, 0, 0], (len(ref.t), 1))
    traj_ref = PoseTrajectory3D(
        positions_xyz=np.asarray(ref["position"], np.float64), orientations_quat_wxyz=q_ref, timestamps=ref.t
    )
    traj_est = PoseTrajectory3D(positions_xyz=p, orientations_quat_wxyz=q, timestamps=t)
    max_diff = max(0.01, 1.5 * float(np.max(np.diff(ref.t)))) if len(ref.t) > 1 else 0.01
    traj_ref, traj_est = sync.associate_trajectories(
        traj_ref, traj_est, sync_method=SyncMethod.interpolation, max_diff=max_diff
    )
    pr, pe = traj_ref.positions_xyz, traj_est.positions_xyz
    rmse = evo_metrics.StatisticsType.rmse

    def ape(est_traj) -> float:
        m = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        m.process_data((traj_ref, est_traj))
        return float(m.get_statistic(rmse))

    out = {"ate_m": ape(traj_est)}
    aligned = copy.deepcopy(traj_est)
    aligned.transform(lie_algebra.se3(*posyaw_alignment(pe, pr)))
    out["ate_posyaw_m"] = ape(aligned)
    d = _rpe_frames(traj_est.timestamps)
    if d < len(pe):
        pos_ref = PoseTrajectory3D(
            positions_xyz=pr, orientations_quat_wxyz=ident[: len(pr)], timestamps=traj_ref.timestamps
        )
        pos_est = PoseTrajectory3D(
            positions_xyz=pe, orientations_quat_wxyz=ident[: len(pe)], timestamps=traj_est.timestamps
        )
        for key, pair in (("rpe_m", (pos_ref, pos_est)), ("rpe_se3_m", (traj_ref, traj_est))):
            m = evo_metrics.RPE(
                evo_metrics.PoseRelation.translation_part,
                delta=d,
                delta_unit=evo_metrics.Unit.frames,
                all_pairs=True,
            )
            m.process_data(pair)
            out[key] = float(m.get_statistic(rmse))
    return out


def trajectory_errors_numpy(t: np.ndarray, p: np.ndarray, q: np.ndarray, ref: Stream) -> dict:
    """:func:`trajectory_errors` in numpy (the reference resampled by the project's own
    interpolation at the same thinned samples): the cross-check of the evo figures."""
    k = _thin(t)
    t, p, q = t[k], np.asarray(p[k], np.float64), np.asarray(q[k], np.float64)
    r = ref.resample(t)
    pr = np.asarray(r["position"], np.float64)
    out = {"ate_m": float(_rmse(np.linalg.norm(p - pr, axis=1)))}
    rot, tr = posyaw_alignment(p, pr)
    out["ate_posyaw_m"] = float(_rmse(np.linalg.norm(p @ rot.T + tr - pr, axis=1)))
    d = _rpe_frames(t)
    if d < len(t):
        dp, dr = p[d:] - p[:-d], pr[d:] - pr[:-d]
        out["rpe_m"] = float(_rmse(np.linalg.norm(dp - dr, axis=1)))
        q_ref = np.asarray(r["q"], np.float64) if "q" in r else np.tile([1.0, 0, 0, 0], (len(t), 1))
        e = rotate_to_body(q[:-d], dp) - rotate_to_body(q_ref[:-d], dr)
        out["rpe_se3_m"] = float(_rmse(np.linalg.norm(e, axis=1)))
    return out


def _rmse(x: np.ndarray, axis=None) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def metrics(
    est: Stream, ref: Stream, truth: Stream | None = None, attitude_ref: tuple[str, Stream] | None = None
) -> dict:
    """Drift, ATE, RPE, velocity and attitude errors of one estimate stream against ``ref``; an
    estimate without ``position`` (the attitude filter alone) gets its attitude errors only.
    ``attitude_ref``: ``(stream.field, stream)`` of the attitude to compare with where ``ref`` has
    none (e.g. PX4's ``attitude.q``: the flight controller's estimate, which the result says)."""
    lo, hi = max(est.t[0], ref.t[0]), min(est.t[-1], ref.t[-1])
    sel = (est.t >= lo) & (est.t <= hi)
    t = est.t[sel]
    r = ref.resample(t)
    out: dict = {"duration_s": float(t[-1] - t[0])}
    if "position" in est:
        p, pr = est["position"][sel], r["position"]
        err = np.linalg.norm(p - pr, axis=1)
        flown = float(np.sum(np.linalg.norm(np.diff(pr, axis=0), axis=1)))
        out.update(
            {
                "distance_flown_m": flown,
                "final_drift_m": float(err[-1]),
                "max_drift_m": float(err.max()),
                "final_drift_pct": float(100.0 * err[-1] / flown) if flown > 0 else float("nan"),
                "final_drift_ned_m": (p[-1] - pr[-1]).tolist(),
            }
        )
        out.update(trajectory_errors(t, p, est["q"][sel], ref))
    if "velocity" in r and "velocity" in est:
        v, vr = est["velocity"][sel], r["velocity"]
        out["velocity_rmse_ned"] = _rmse(v - vr, axis=0).tolist()
        if "q" in r:
            out["velocity_rmse_body"] = _rmse(
                rotate_to_body(r["q"], v) - rotate_to_body(r["q"], vr), axis=0
            ).tolist()
    if "q" in r:
        out["attitude_rmse_deg"] = _rmse(attitude_errors_deg(est["q"][sel], r["q"]), axis=0).tolist()
    elif attitude_ref is not None:
        src, att = attitude_ref
        qa = att.resample(np.clip(t, att.t[0], att.t[-1]))["q"]
        out["attitude_rmse_deg"] = _rmse(attitude_errors_deg(est["q"][sel], qa), axis=0).tolist()
        out["attitude_reference"] = src
    for key in ("accel_bias", "velocity_bias"):
        if key in est:
            out[f"{key}_final"] = est[key][sel][-1].tolist()
    if "baro_bias" in est:
        out["baro_bias_final_m"] = float(est["baro_bias"][sel][-1])
    if truth is not None and "imu_accel_bias" in truth:
        out["accel_bias_truth_final"] = truth.resample(t[-1:])["imu_accel_bias"][0].tolist()
    if truth is not None and "baro_bias" in truth and "air_density" in truth:
        out["baro_bias_truth_final_m"] = float(truth_baro_bias_m(truth, t[-1:])[0])
    return out


def truth_baro_bias_m(truth: Stream, t: np.ndarray | None = None) -> np.ndarray:
    """The simulator's barometer pressure bias since the first sample (the observer's reference),
    as the down-position error it causes, ``(b(t) - b(t0)) / (rho(t) g)`` (m, positive down like
    the estimate's ``baro_bias``), at ``t`` (default: the truth's own samples)."""
    s = truth if t is None else truth.resample(np.clip(t, truth.t[0], truth.t[-1]))
    b0 = float(truth["baro_bias"][0])
    return (np.asarray(s["baro_bias"], np.float64) - b0) / (np.asarray(s["air_density"], np.float64) * G0)


def evaluate(flight: Flight, names: Iterable[str] | None = None) -> dict[str, dict]:
    """:func:`metrics` of every estimate stream of a result flight against its reference."""
    ref = reference(flight)
    if ref is None:
        raise MissingStreamError(
            f"{flight.metadata.get('source', 'flight')}: no reference trajectory (stream 'truth' or 'mocap')"
        )
    names = estimate_names(flight) if names is None else list(names)
    if not names and PRESSURE_ALTITUDE_STREAM not in flight:
        raise MissingStreamError(
            f"{flight.metadata.get('source', 'flight')}: no stream 'estimate' (run 'aio run' first)"
        )
    truth = flight["truth"] if "truth" in flight else None
    att = _attitude_reference(flight)
    out = {n: metrics(flight[n], ref, truth, att) for n in names}
    if PRESSURE_ALTITUDE_STREAM in flight:
        out[PRESSURE_ALTITUDE_STREAM] = pressure_altitude_metrics(flight[PRESSURE_ALTITUDE_STREAM], ref)
    return out


def pressure_altitude_metrics(alt: Stream, ref: Stream) -> dict:
    """RMSE and final error (m) of the pressure altitude's down-position against the reference's."""
    lo, hi = max(alt.t[0], ref.t[0]), min(alt.t[-1], ref.t[-1])
    sel = (alt.t >= lo) & (alt.t <= hi)
    e = np.asarray(alt["down"], np.float64)[sel] - ref.resample(alt.t[sel])["position"][:, 2]
    return {
        "duration_s": float(hi - lo),
        "height_rmse_m": float(_rmse(e)),
        "height_final_error_m": float(abs(e[-1])),
    }


def summarise(per_flight: dict[str, dict[str, dict]]) -> dict[str, dict]:
    """Median and worst over flights of the headline figures, per estimate stream."""
    names: list[str] = []
    for m in per_flight.values():
        names += [n for n in m if n not in names]
    out = {}
    for n in names:
        rows = [m[n] for m in per_flight.values() if n in m]
        s = {"flights": len(rows)}
        for key in (
            "final_drift_m",
            "max_drift_m",
            "final_drift_pct",
            "ate_m",
            "ate_posyaw_m",
            "rpe_m",
            "height_rmse_m",
        ):
            vals = np.array([r[key] for r in rows if key in r], dtype=np.float64)
            if vals.size:
                s[f"median_{key}"] = float(np.median(vals))
                s[f"worst_{key}"] = float(np.max(vals))
        att = np.array([r["attitude_rmse_deg"] for r in rows if "attitude_rmse_deg" in r], np.float64)
        if att.size:
            s["median_attitude_rmse_deg"] = np.median(att, axis=0).tolist()
            s["worst_attitude_rmse_deg"] = np.max(att, axis=0).tolist()
        refs = sorted({r["attitude_reference"] for r in rows if "attitude_reference" in r})
        if refs:
            s["attitude_reference"] = ", ".join(refs)
        out[n] = s
    return out


#: the line under the table saying how ATE and RPE were computed
TABLE_NOTE = (
    f"ATE/RPE: evo APE/RPE (translation, RMSE) on <= {TRAJECTORY_RATE_HZ:g} Hz samples; ATE with no "
    "alignment (known origin) and posyaw (best yaw about the vertical + translation); RPE of the NED "
    f"displacement over {RPE_DELTA_S:g} s windows, every sample a start."
)


def format_table(summary: dict[str, dict]) -> str:
    """The baseline table printed by ``aio eval``."""
    head = (
        "estimate",
        "flights",
        "final drift m (median/worst)",
        "% of distance",
        "max drift m",
        "ATE m",
        "ATE posyaw m",
        "RPE 10 s m",
        "attitude RMSE r/p/y deg (median)",
    )
    with_height = any("median_height_rmse_m" in s for s in summary.values())
    if with_height:
        head += ("height RMSE m",)
    rows = [head]

    def mw(s, key, fmt="{:.2f}"):
        if f"median_{key}" not in s:
            return "-"
        return f"{fmt.format(s[f'median_{key}'])} / {fmt.format(s[f'worst_{key}'])}"

    for n, s in summary.items():
        title = BASELINE_TITLES.get(n.removeprefix("estimate_"), OTHER_TITLES.get(n, n))
        rows.append(
            (
                title,
                str(s["flights"]),
                mw(s, "final_drift_m"),
                mw(s, "final_drift_pct", "{:.1f}"),
                mw(s, "max_drift_m"),
                mw(s, "ate_m"),
                mw(s, "ate_posyaw_m"),
                mw(s, "rpe_m"),
                "/".join(f"{x:.2f}" for x in s["median_attitude_rmse_deg"])
                if "median_attitude_rmse_deg" in s
                else "-",
            )
            + ((mw(s, "height_rmse_m"),) if with_height else ())
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = [
        "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))
        )
        for r in rows
    ]
    lines.insert(1, "-" * len(lines[0]))
    lines.append(TABLE_NOTE)
    refs = sorted({s["attitude_reference"] for s in summary.values() if "attitude_reference" in s})
    if refs:
        lines.append(f"Attitude against {', '.join(refs)} where the reference trajectory has no attitude.")
    return "\n".join(lines)
