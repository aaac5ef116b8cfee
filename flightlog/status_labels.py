"""Flight-status labels (on the ground / in the air) of a real log, from its motors and its height.

A simulated flight has ``truth.on_ground`` (contact with the floor); a real log does not, so its
labels come from what it records (issue 16, "labels from motors and height"):

* **height above the floor**: ``-mocap.position`` z above the *floor level* where the vehicle
  stands. With a motor stream, every *standing* run of the log (motors off and vertically still,
  the vertical speed averaged over :data:`STILL_WINDOW_S` below :data:`STILL_SPEED_M_S`, for at
  least :data:`STAND_MIN_S`) gives a floor level, its median height, and each instant is measured
  from the standing run nearest in time: CrazyPAD's vehicles, cut at 0.19 m, come to rest at
  0.099 m after their first flight (11.7-16.5 s of ``normal_flight/E8_log00``, against 0.000 m
  before take-off: a second floor level in the Lighthouse frame) and take off again from there.
  Without a motor stream (NeuroMHE's PX4 exports), the log's first or last :data:`END_WINDOW_S`
  seconds where vertically still and among the lowest parts of the log (median within
  :data:`HEIGHT_MARGIN_M` of the :data:`LOWEST_PERCENTILE` th percentile of the height: NeuroMHE
  spends 16-50 % of its logs on the floor; a log that starts hovering still, as DIDO's do, is not
  on the floor), the higher of the two where both qualify (the lower end is then on the ground
  either way);
* **motors**: the mean over the rotors of ``esc.command``, else ``esc.rpm``, else ``esc.pwm``;
  *running* where above :data:`MOTOR_RUNNING_FRACTION` of the running level (the median of the
  samples above 5 % of the largest value: the in-flight level).

Rule: **on the ground** where the height is within :data:`HEIGHT_MARGIN_M` of the floor level, or
the motors are off and the vehicle vertically still; in the air elsewhere. Motors spinning up on
the floor before lift-off are therefore on the ground until the vehicle has risen by the margin,
and a fall after the motors are cut in the air is in the air until it comes to rest. Runs of
either state shorter than :data:`MIN_RUN_S` are merged into their neighbours (motion-capture
drop-outs, a bounce at touchdown). What a log lacks decides the labels' source
(:attr:`StatusLabels.source`): motors and height; height alone (no motor stream: NeuroMHE's PX4
exports, CrazyPAD's ``E9`` files of ``cut_propeller_M3_2mm``); without a position, motors off
and the IMU at rest (the arpl Crazyflie logs, whose pilot cuts the motors in the air, a free fall
at 2-5 m/s^2 of specific force, and restarts them falling; these labels miss the spin-up on the
floor before lift-off, which only a height shows), or motors alone without an IMU; a log with
neither, or with a height but no floor level and no motors, has no labels (``ValueError``).

The thresholds, from the shared logs (``../shared/data/real``; ``python bench/real_status.py``
prints the labels per flight):

* :data:`HEIGHT_MARGIN_M` = 0.03 m: the height at rest varies by < 2 mm over the first second
  (CrazyPAD's Lighthouse estimate, NeuroMHE's EKF + motion capture); NeuroMHE's landing spot lies
  up to 1.9 cm below its take-off spot (floor 0.072 m at the start, 0.053 m at the end of
  ``Baseline_same_gain``: the higher end is the floor level, so the lower one is on the ground);
  under the other drone's downwash ``Baseline_samegain_downwash`` flies, moving, 4-6 cm above its
  floor level (0.14-0.19 m against 0.099 m, 13-17 s), which a 5 cm margin would call the ground;
  CrazyPAD hovers at 0.5 m. The label changes when the vehicle crosses the margin: at the climb
  and descent rates of these logs (0.1 to 2 m/s) that is 15 to 300 ms from the contact itself.
* :data:`MOTOR_RUNNING_FRACTION` = 0.2: the Crazyflies' motors are exactly 0 on the floor before
  take-off and after landing (arpl, CrazyPAD) and 0.55-0.8 of full scale in flight (median
  0.61-0.65); any fraction between 0.01 and 0.8 separates them, 0.2 leaves room for a log whose
  motors idle when armed (PX4's idle is ~0.1-0.15 of full scale against a hover of 0.4-0.6).
* :data:`STILL_SPEED_M_S` = 0.1 m/s: at rest the logs' vertical speed is below 0.01 m/s; DIDO's
  sequences start hovering at under 0.04 m/s, which the motors (running) tell from the floor.
* IMU at rest (no height): :data:`REST_ACCEL_DEV` = 1.5 m/s^2 and :data:`REST_GYRO` = 0.5 rad/s over
  :data:`REST_WINDOW_S` = 0.1 s: on the floor with the motors off arpl's specific force stays
  within 0.31 m/s^2 of ``g`` and its rate below 0.29 rad/s (the airframe rocking after an
  impact); a free fall reads 2-5 m/s^2, the impact spikes of 20-130 m/s^2 follow for ~0.3 s.
* :data:`MIN_RUN_S` = 0.2 s, :data:`STAND_MIN_S` = 0.5 s and :data:`END_WINDOW_S` = 1 s: CrazyPAD
  stands 3 s on the floor before take-off and ~5 s between its flights, NeuroMHE 3-5 s at each
  end; an impact's bounce lasts ~0.3 s.

Nothing here imports the rest of the project (the layer rule of :mod:`flightlog`), so the
estimators' training on real logs and the evaluation can share it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .flight import Flight

#: height above the floor level below which the vehicle is on the ground (m; module docstring)
HEIGHT_MARGIN_M = 0.03
#: motors run above this fraction of their in-flight level (module docstring)
MOTOR_RUNNING_FRACTION = 0.2
#: vertically still below this vertical speed (m/s)
STILL_SPEED_M_S = 0.1
#: without motors, length of the log's ends the floor level is taken from (s)
END_WINDOW_S = 1.0
#: runs of either state shorter than this are merged into their neighbours (s)
MIN_RUN_S = 0.2
#: without motors, a still end is the floor when within the margin of this percentile of the height
LOWEST_PERCENTILE = 10.0
#: with motors, a standing run (motors off, vertically still) lasts at least this (s)
STAND_MIN_S = 0.5
#: the vertical speed is averaged over this window for the stillness test (s)
STILL_WINDOW_S = 0.1
#: standard gravity (m/s^2)
G = 9.80665
#: without a height, the IMU is at rest when, over this window (s) ...
REST_WINDOW_S = 0.1
#: ... every specific force is within this of g (m/s^2) ...
REST_ACCEL_DEV = 1.5
#: ... and every angular rate below this (rad/s)
REST_GYRO = 0.5
#: motor fields, in order of preference
MOTOR_FIELDS = ("command", "rpm", "pwm")


@dataclass
class StatusLabels:
    """On-ground labels at times ``t`` and what they were derived from."""

    t: np.ndarray
    on_ground: np.ndarray  # bool
    source: str  # "motors and height", "height alone (no motor stream)", "motors alone (no position)"
    height: np.ndarray | None = None  # m above the floor level (None without position)
    floor_level_m: float | None = None  # the first floor level in the log's frame (m up)
    motor: np.ndarray | None = None  # mean motor input (units of its field)
    motor_source: str | None = None  # e.g. "esc.command"
    motor_threshold: float | None = None  # running above this
    notes: list[str] = field(default_factory=list)
    #: the standing runs the floor levels come from: (t start, t end, level m up)
    floors: list[tuple[float, float, float]] = field(default_factory=list)

    def transitions(self) -> tuple[list[float], list[float]]:
        """(take-off times, touchdown times): :func:`transitions` of the labels."""
        return transitions(self.t, self.on_ground)


def transitions(t: np.ndarray, on_ground: np.ndarray) -> tuple[list[float], list[float]]:
    """(take-off times, touchdown times): the first sample in the air after the ground, and the
    first on the ground after the air."""
    d = np.diff(np.asarray(on_ground, bool).astype(int))
    return [float(t[i + 1]) for i in np.flatnonzero(d == -1)], [
        float(t[i + 1]) for i in np.flatnonzero(d == 1)
    ]


def _motor(flight: Flight) -> tuple[str, np.ndarray, np.ndarray] | None:
    if "esc" not in flight:
        return None
    esc = flight["esc"]
    for name in MOTOR_FIELDS:
        if name in esc.fields:
            v = np.asarray(esc.fields[name], np.float64).reshape(len(esc.t), -1)
            return f"esc.{name}", esc.t, v.mean(axis=1)
    return None


def _merge_short_runs(mask: np.ndarray, n: int) -> np.ndarray:
    """``mask`` with runs (of either value) shorter than ``n`` samples flipped to their
    neighbours' value, shortest first, the log's first and last runs kept."""
    m = np.asarray(mask, bool).copy()
    if n <= 1 or len(m) < 3:
        return m
    while True:
        edges = np.flatnonzero(np.diff(m.astype(int))) + 1
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [len(m)]])
        inner = [(e - s, s, e) for s, e in zip(starts[1:-1], ends[1:-1], strict=True) if e - s < n]
        if not inner:
            return m
        _, s, e = min(inner)
        m[s:e] = ~m[s]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` index pairs of the runs of True."""
    d = np.diff(np.concatenate([[0], np.asarray(mask, int), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def _moving_mean(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1 or len(x) < n:
        return x
    c = np.concatenate([[0.0], np.cumsum(x)])
    lo = np.clip(np.arange(len(x)) - n // 2, 0, len(x))
    hi = np.clip(lo + n, 0, len(x))
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)


def _nearest_floor(t: np.ndarray, floors: list[tuple[float, float, float]]) -> np.ndarray:
    """At each ``t`` the level of the standing run nearest in time (0 s inside it)."""
    t0 = np.array([f[0] for f in floors])
    t1 = np.array([f[1] for f in floors])
    lv = np.array([f[2] for f in floors])
    dist = np.maximum(t0[None, :] - t[:, None], 0.0) + np.maximum(t[:, None] - t1[None, :], 0.0)
    return lv[np.argmin(dist, axis=1)]


def _imu_still(flight: Flight, t: np.ndarray) -> np.ndarray:
    """At ``t``: the IMU at rest over the surrounding :data:`REST_WINDOW_S` (every sample's specific
    force within :data:`REST_ACCEL_DEV` of ``g``, its angular rate below :data:`REST_GYRO`)."""
    imu = flight["imu"]
    dev = np.abs(np.linalg.norm(np.asarray(imu["accel"], np.float64), axis=1) - G)
    bad = (dev > REST_ACCEL_DEV) | (np.linalg.norm(np.asarray(imu["gyro"], np.float64), axis=1) > REST_GYRO)
    c = np.concatenate([[0], np.cumsum(bad)])
    lo = np.searchsorted(imu.t, t - 0.5 * REST_WINDOW_S)
    hi = np.searchsorted(imu.t, t + 0.5 * REST_WINDOW_S, side="right")
    return (c[hi] - c[lo]) == 0


def status_labels(
    flight: Flight,
    t: np.ndarray | None = None,
    *,
    height_margin_m: float = HEIGHT_MARGIN_M,
    motor_fraction: float = MOTOR_RUNNING_FRACTION,
    still_speed_m_s: float = STILL_SPEED_M_S,
    end_window_s: float = END_WINDOW_S,
    min_run_s: float = MIN_RUN_S,
) -> StatusLabels:
    """On-ground labels at ``t`` (default: the position's clock, else the motors') by the rule of
    the module docstring. ``ValueError`` when the log has nothing to label from."""
    src = str(flight.metadata.get("source", "flight"))
    mot = _motor(flight)
    has_pos = "mocap" in flight and "position" in flight["mocap"].fields
    if not has_pos and mot is None:
        raise ValueError(f"{src}: no on-ground labels: neither mocap.position nor a motor stream (esc)")
    if t is None:
        t = flight["mocap"].t if has_pos else mot[1]
    t = np.asarray(t, np.float64)
    notes: list[str] = []

    motor = running = threshold = None
    if mot is not None:
        name, mt, mv = mot
        on = mv[mv > 0.05 * max(float(mv.max()), 1e-12)]
        level = float(np.median(on)) if len(on) else 0.0
        threshold = motor_fraction * level
        motor = np.interp(t, mt, mv)
        running = motor > threshold if level > 0 else np.zeros(len(t), bool)
        # the motors at the log's own samples, for the floor test of its ends
        running_own = mv > threshold if level > 0 else np.zeros(len(mv), bool)

    height = floor_level = vstill = None
    floors: list[tuple[float, float, float]] = []
    if has_pos:
        m = flight["mocap"]
        h = -np.asarray(m["position"], np.float64)[:, 2]
        vz = (
            -np.asarray(m["velocity"], np.float64)[:, 2]
            if "velocity" in m.fields
            else np.gradient(h, m.t)
            if len(m.t) > 2
            else np.zeros_like(h)
        )
        fs_m = (len(m.t) - 1) / (m.t[-1] - m.t[0]) if len(m.t) > 1 and m.t[-1] > m.t[0] else 1.0
        still = _moving_mean(np.abs(vz), int(round(STILL_WINDOW_S * fs_m))) < still_speed_m_s
        if mot is not None:
            # standing: motors off and vertically still for at least STAND_MIN_S, anywhere in the log
            off = ~running_own[np.clip(np.searchsorted(mot[1], m.t), 0, len(mot[1]) - 1)]
            for i0, i1 in _runs(off & still):
                if m.t[i1 - 1] - m.t[i0] >= STAND_MIN_S:
                    floors.append((float(m.t[i0]), float(m.t[i1 - 1]), float(np.median(h[i0:i1]))))
        else:
            low = float(np.percentile(h, LOWEST_PERCENTILE))
            for sel in (m.t <= m.t[0] + end_window_s, m.t >= m.t[-1] - end_window_s):
                if not np.any(sel) or np.median(np.abs(vz[sel])) >= still_speed_m_s:
                    continue
                if np.median(h[sel]) > low + height_margin_m:
                    continue
                idx = np.flatnonzero(sel)
                floors.append((float(m.t[idx[0]]), float(m.t[idx[-1]]), float(np.median(h[sel]))))
            # both ends on one floor: the higher level (the lower end is on the ground either way)
            floors = [(a, b, max(f[2] for f in floors)) for a, b, _ in floors]
        if floors:
            floor_level = floors[0][2]
            height = np.interp(t, m.t, h) - _nearest_floor(t, floors)
            vstill = np.interp(t, m.t, still.astype(float)) > 0.5
        else:
            notes.append(
                "no floor level: the vehicle never stands on the floor in this log (recorded in flight)"
            )
    if height is None and running is None:
        raise ValueError(f"{src}: no on-ground labels: no floor level in the position and no motor stream")

    on_ground = np.zeros(len(t), bool)
    imu_still = None
    if height is not None:
        on_ground |= height < height_margin_m
        if running is not None:  # motors off and still: standing (a fall with the motors off is not)
            on_ground |= ~running & vstill
    elif running is not None:
        on_ground |= ~running
        if "imu" in flight and {"accel", "gyro"} <= set(flight["imu"].fields):
            # no height: motors off is the ground only where the IMU is at rest too (not a free fall
            # after the motors are cut in the air, nor the bounce of the impact)
            imu_still = _imu_still(flight, t)
            on_ground &= imu_still
    fs = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else 1.0
    on_ground = _merge_short_runs(on_ground, int(round(min_run_s * fs)))
    if height is not None and running is not None:
        source = "motors and height"
    elif height is not None:
        source = "height alone (no motor stream)"
    else:
        source = "motors" + (" and IMU rest" if imu_still is not None else " alone")
        source += " (no position)" if not has_pos else " (no floor level)"
    return StatusLabels(
        t,
        on_ground,
        source,
        height,
        floor_level,
        motor,
        mot[0] if mot else None,
        threshold,
        notes,
        floors,
    )
