"""Rerun recordings of flights: 3D pose and airflow arrows, every stream as time series.

:func:`write_recording` turns one or several :class:`flightlog.Flight` objects (simulated, real or
with ``estimate*`` streams; any subset of streams) into a ``.rrd`` file with a default blueprint,
and optionally opens the Rerun viewer on it (``aio view FLIGHT --out FILE.rrd [--spawn]``).

Entity layout (``<f>`` is the flight name, one subtree per flight)::

    /flights                                  ViewCoordinates RIGHT_HAND_Z_UP (static)
    /flights/<f>/world/trajectory/<source>    LineStrips3D, ENU (static): truth, mocap, reference,
                                              estimate* positions
    /flights/<f>/world/body                   Transform3D (translation ENU, quaternion body FRD ->
                                              ENU) over time, TransformAxes3D (static)
    /flights/<f>/world/body/frame             Boxes3D, the airframe (static)
    /flights/<f>/world/body/anemometer_sites  Points3D at the sensor sites, labelled A0.. (static)
    /flights/<f>/world/body/anemometer        Arrows3D: reading_i * axis_i at site i (body FRD)
    /flights/<f>/world/body/induced_flow      Arrows3D: truth.induced_flow at each site (body FRD)
    /flights/<f>/world/body/air_velocity      Arrows3D: truth.air_velocity from the centre
    /flights/<f>/world/estimate/<stream>      Transform3D + Points3D: the estimated position
    /flights/<f>/truth/<field>/<component>    Scalars, the ``truth`` stream
    /flights/<f>/estimates/<stream>/<field>/<component>   Scalars, ``estimate*`` streams
    /flights/<f>/sensors/<stream>/<field>/<component>     Scalars, every other stream
    /flights/<f>/derived/altitude/<source>    Scalars, altitude (up) from positions and barometers
    /flights/<f>/status/on_ground             Scalars 0/1 at the start, each transition, the end
    /flights/<f>/status/phase                 StateChange "on ground" / "in air"
    /flights/<f>/events                       TextLog "take-off" / "landing" at the transitions
    /flights/<f>/overlay/<quantity>/<source>/<component>   Scalars: an estimate and the truth it
                                              estimates, side by side (below)

Components: a scalar field is one entity ``.../<field>``; a 3-vector has ``x, y, z`` (in the
field's own frame: NED for positions and velocities, FRD for body quantities); a quaternion
``w, x, y, z``; per-rotor columns ``m0..``; per-sensor columns ``a0..``; an ``(n, A, 3)`` field
``a0/x ...``. The series are sent with ``send_columns`` (one call per entity, no per-sample loop).

Frames in 3D. The data model is NED / FRD; the viewer is set to z up with
``ViewCoordinates.RIGHT_HAND_Z_UP`` at ``/flights``, and world positions are converted NED -> ENU
(``x_enu = east, y_enu = north, z_enu = -down``, :func:`flightlog.frames.enu_from_ned`). The body
entity keeps body FRD coordinates (so anemometer sites, axes and flows from the metadata and the
truth stream are logged as they are, and the drawn axes are forward (red), right (green), down
(blue)); its transform is the rotation body FRD -> ENU, ``R_enu_frd = T_enu_ned R_ned_frd(q)``,
a proper rotation because ``T_enu_ned`` (the swap of x and y with z negated) has determinant +1.

Rates. Sensor streams are sent at every sample (``ViewOptions.sensor_rate_hz`` can cap them); the
``truth`` time series are decimated to ``truth_rate_hz`` (100 Hz by default: truth is at the
simulator step, 1 kHz), the pose to ``pose_rate_hz`` and the arrows to ``arrow_rate_hz``, always by
keeping every k-th sample (no interpolation), so every row is a recorded sample; the one exception
is a pose whose attitude comes from another stream than its position (e.g. ``reference`` +
``attitude`` in a ULog), where the attitude is slerped onto the position clock. Arrows are drawn
``arrow_scale_s`` metres long per m/s of flow (0.05 m per m/s by default).

Blueprint (the default layout saved in the file): on the left the 3D view of every flight, the
on-ground / in-air state timeline and the event log (each only when some flight has the data); on
the right one tab per sensor stream with one time-series view per field, and a ``state`` tab with
the truth and ``estimate*`` fields (a truth field and an estimate field of the same name, unit and
frame share a view, so estimates overlay the truth) and the altitude of every source. Each view
holds that quantity for every flight, so several flights overlay in the same plots.

Estimate against truth (``overlay``, a tab ``estimate vs truth`` of its own, one view per
quantity, for flights with the simulator's ``truth``): the ``network`` stream against what each
network estimates (``velocity_body`` against the truth velocity rotated into body FRD,
``acceleration`` against the truth kinematic acceleration NED, ``on_ground_probability`` against
``truth.on_ground``), and the observer's bias estimates of every ``estimate*`` stream that has any
against the truth biases the simulator records (``accel_bias`` against ``truth.imu_accel_bias``
body FRD; ``baro_bias`` in m down against the truth pressure bias since the first sample over
``rho g``, :func:`eval.odometry.truth_baro_bias_m`). Position and velocity of the estimates already
share their views with the truth in the ``state`` tab, and their trajectories are 3D lines beside
the truth's.

The timeline is ``"time"``, a duration in seconds of the flight clock (``align_starts`` shifts each
flight to start at 0, to compare logs whose clocks differ).

Simulated and real flights side by side (``aio view REAL SIM --align takeoff``): a real log has no
``truth``; its reference is the ``mocap`` stream (motion capture, or the onboard estimate a log
carries, as its metadata ``mocap_provenance`` says), which draws the 3D trajectory and pose in
place of the truth, and whose fields share the ``state`` tab's views with the truth fields of the
same name, unit and frame (``position``, ``velocity``, ``q`` ... of both flights in one view; the
entities stay under ``sensors/mocap``). Streams a log lacks are simply absent from its subtree; a
stream both flights have (``imu``, ``esc``, ``battery``) shares its views across them. Without an
on-ground flag (``truth.on_ground``, a land detector) the status timeline shows the labels from
motors and height (:func:`flightlog.status_labels.status_labels`). ``ViewOptions.align``:
``"none"`` (the logs' own clocks), ``"start"`` (each flight from 0, = ``align_starts``) or
``"takeoff"`` (each flight's first take-off at 0, by its on-ground track; its start where it has
none); with ``"start"`` or ``"takeoff"`` the 3D world of each flight is also shifted horizontally so
that its reference position is at the origin at that instant (the time series keep the recorded
values).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial.transform import Rotation

from flightlog import Flight, FlightLogError, FormatError, Stream, ValidationError
from flightlog.frames import T_NED_ENU, enu_from_ned, rotate_to_body, rotation_from_wxyz
from flightlog.resample import resample_field

from .plots import (
    anemometer_geometry,
    baro_altitude,
    base_stream_name,
    estimate_streams,
    flight_label,
    ground_transitions,
    on_ground_track,
    streams_of_kind,
)

TIMELINE = "time"
_R_ENU_NED = Rotation.from_matrix(T_NED_ENU)  # NED <-> ENU is its own inverse

_RGB_COMPONENTS = (
    (230, 60, 60),
    (60, 180, 75),
    (60, 110, 230),
    (160, 90, 200),
    (245, 130, 48),
    (70, 190, 190),
)
_TAB10 = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)


#: time (and 3D) alignments of the flights of a recording (module docstring)
ALIGN_MODES = ("none", "start", "takeoff")


@dataclass(frozen=True)
class ViewOptions:
    """What the recording holds and at which rates (Hz, seconds, metres)."""

    truth_rate_hz: float | None = 100.0  # truth time series; None: every sample
    sensor_rate_hz: float | None = None  # every other stream; None: every sample
    pose_rate_hz: float = 100.0  # body transform
    arrow_rate_hz: float = 50.0  # anemometer / induced-flow / air-velocity arrows
    arrow_scale_s: float = 0.05  # arrow length per flow speed: metres per (m/s)
    trajectory_max_points: int = 20000
    body_half_size_m: tuple[float, float, float] = (0.12, 0.12, 0.025)
    axes_length_m: float = 0.2
    align_starts: bool = False
    align: str = "none"  # "none", "start" or "takeoff" (module docstring); align_starts = "start"

    def __post_init__(self) -> None:
        for key in ("truth_rate_hz", "sensor_rate_hz", "pose_rate_hz", "arrow_rate_hz"):
            v = getattr(self, key)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValidationError(f"ViewOptions.{key} must be a positive rate in Hz, got {v!r}")
        if not (np.isfinite(self.arrow_scale_s) and self.arrow_scale_s > 0):
            raise ValidationError(f"ViewOptions.arrow_scale_s must be positive, got {self.arrow_scale_s!r}")
        if self.trajectory_max_points < 2:
            raise ValidationError("ViewOptions.trajectory_max_points must be >= 2")
        if self.align not in ALIGN_MODES:
            raise ValidationError(
                f"ViewOptions.align must be one of {', '.join(ALIGN_MODES)}, got {self.align!r}"
            )

    @property
    def alignment(self) -> str:
        """The alignment in force (``align_starts`` is ``"start"``)."""
        return "start" if self.align_starts and self.align == "none" else self.align


# ---------------------------------------------------------------------------------------- frames
def zup_position(position_ned: np.ndarray) -> np.ndarray:
    """NED positions (n, 3) in the viewer's z-up world (ENU)."""
    return enu_from_ned(position_ned)


def zup_quaternion_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """Body FRD -> NED quaternions (w,x,y,z) as body FRD -> ENU quaternions in Rerun's (x,y,z,w)."""
    return (_R_ENU_NED * rotation_from_wxyz(np.atleast_2d(q_wxyz))).as_quat()


# ---------------------------------------------------------------------------------------- naming
_UNSAFE = re.compile(r"[^A-Za-z0-9_.\-]")


def _safe(part: str) -> str:
    s = _UNSAFE.sub("_", str(part)).strip(".")
    return s or "_"


def flight_names(flights: Sequence[Flight], names: Sequence[str] | None = None) -> list[str]:
    """Entity-path-safe, unique names for ``flights`` (given ones, else from the metadata)."""
    if names is not None:
        names = list(names)
        if len(names) != len(flights):
            raise ValidationError(f"write_recording: {len(names)} names given for {len(flights)} flights")
        out = [_safe(n) for n in names]
        if len(set(out)) != len(out):
            raise ValidationError(f"write_recording: flight names are not unique: {names}")
        return out
    out = []
    for i, f in enumerate(flights):
        base = _safe(flight_label(f, default=f"flight{i}"))
        name, k = base, 1
        while name in out:
            name, k = f"{base}_{k}", k + 1
        out.append(name)
    return out


def component_names(values_shape: tuple[int, ...], frame: str, interp: str) -> list[str]:
    """Names of the flattened columns of a field with per-sample shape ``values_shape``.

    ``()`` -> ``[""]`` (the field is one entity); 3-vector -> x, y, z; quaternion -> w, x, y, z;
    per-rotor -> m0..; per-sensor -> a0..; ``(A, 3)`` -> a0/x, ...; otherwise c0...
    """
    if values_shape == ():
        return [""]
    if len(values_shape) == 1:
        k = values_shape[0]
        if interp == "quat" and k == 4:
            return ["w", "x", "y", "z"]
        if frame == "rotor":
            return [f"m{i}" for i in range(k)]
        if frame == "sensor":
            return [f"a{i}" for i in range(k)]
        if k == 3:
            return ["x", "y", "z"]
        return [f"c{i}" for i in range(k)]
    if len(values_shape) == 2 and values_shape[1] == 3:
        return [f"a{i}/{c}" for i in range(values_shape[0]) for c in "xyz"]
    grids = np.indices(values_shape).reshape(len(values_shape), -1).T
    return ["c" + "_".join(str(int(i)) for i in idx) for idx in grids]


# ---------------------------------------------------------------------------------------- planning
@dataclass
class _Series:
    entity: str
    stream: str
    field: str
    column: int | None  # None: the field is a scalar
    label: str
    color: tuple[int, int, int]


@dataclass
class _Group:
    tab: str
    title: str
    contents: list[str] = field(default_factory=list)


@dataclass
class _FlightPlan:
    name: str
    index: int
    flight: Flight
    series: list[_Series]
    t_offset: float
    world_offset_ned: np.ndarray  # subtracted from the 3D positions (horizontal alignment)
    has_world: bool
    has_status: bool
    has_altitude: bool


def _shade(rgb: tuple[int, int, int], variant: int) -> tuple[int, int, int]:
    """A lighter or darker variant of a colour to tell flights and estimates apart."""
    f = (0.0, -0.35, 0.45, -0.6, 0.7)[variant % 5]
    c = np.asarray(rgb, dtype=np.float64)
    c = c + (255.0 - c) * f if f > 0 else c * (1.0 + f)
    return tuple(int(round(v)) for v in np.clip(c, 0, 255))


def _stream_base(fname: str, stream: str) -> tuple[str, str]:
    """(entity base, tab) of a stream."""
    if stream == "truth":
        return f"/flights/{fname}/truth", "state"
    if stream.startswith("estimate"):
        return f"/flights/{fname}/estimates/{_safe(stream)}", "state"
    return f"/flights/{fname}/sensors/{_safe(stream)}", _safe(stream)


def _plan_flight(
    flight: Flight, fname: str, index: int, groups: dict[tuple, _Group], many: bool, opts: ViewOptions
) -> _FlightPlan:
    series: list[_Series] = []
    prefix = f"{fname}:" if many else ""
    ordered = (
        (["truth"] if "truth" in flight else [])
        + [s.name for s in estimate_streams(flight)]
        + [n for n in flight.streams if n != "truth" and not n.startswith("estimate")]
    )
    n_est = 0
    for sname in ordered:
        s = flight[sname]
        base, tab = _stream_base(fname, sname)
        if base_stream_name(sname) == "mocap":
            tab = "state"  # a real log's reference: in the views of the truth (module docstring)
        variant = index
        if sname.startswith("estimate"):
            n_est += 1
            variant = index + n_est
        for fld, values in s.fields.items():
            spec = s.specs[fld]
            comps = component_names(tuple(values.shape[1:]), spec.frame, spec.interp)
            key = (tab, fld, spec.unit, spec.frame) if tab == "state" else (tab, fld)
            if key not in groups:
                frame = f", {spec.frame}" if spec.frame else ""
                title = (
                    f"{fld} [{spec.unit}{frame}]" if tab == "state" else f"{sname}.{fld} [{spec.unit}{frame}]"
                )
                groups[key] = _Group(tab, title)
            groups[key].contents.append(f"{base}/{_safe(fld)}/**")
            for j, comp in enumerate(comps):
                entity = f"{base}/{_safe(fld)}" + (f"/{comp}" if comp else "")
                palette = _RGB_COMPONENTS if len(comps) <= 4 and spec.interp != "quat" else _TAB10
                color = _shade(palette[j % len(palette)], variant)
                label = f"{prefix}{sname}.{fld}" + (f".{comp.replace('/', '.')}" if comp else "")
                series.append(_Series(entity, sname, fld, None if comp == "" else j, label, color))
    pos_s, att_s = _pose_sources(flight)
    t_offset, world_offset = _alignment(flight, opts.alignment, pos_s)
    altitude = bool(_altitude_sources(flight)) or any(
        "pressure" in b for b in streams_of_kind(flight, "baro")
    )
    return _FlightPlan(
        fname,
        index,
        flight,
        series,
        t_offset,
        world_offset,
        has_world=pos_s is not None or att_s is not None or bool(_altitude_sources(flight)),
        has_status=status_track(flight) is not None,
        has_altitude=altitude,
    )


def status_track(flight: Flight) -> tuple[np.ndarray, np.ndarray, str] | None:
    """``(t, on_ground, source)``: :func:`eval.plots.on_ground_track` (``truth.on_ground``, a land
    detector), else the labels from motors and height of a real log
    (:func:`flightlog.status_labels.status_labels`), else None."""
    track = on_ground_track(flight)
    if track is not None or "truth" in flight:
        return track
    from flightlog.status_labels import status_labels

    try:
        lab = status_labels(flight)
    except ValueError:
        return None
    return lab.t, lab.on_ground, f"labels from {lab.source}"


def _alignment(flight: Flight, mode: str, pos_s: Stream | None) -> tuple[float, np.ndarray]:
    """(time offset, NED offset of the 3D world) of a flight for the alignment ``mode``."""
    if mode == "none":
        return 0.0, np.zeros(3)
    t0 = flight.t_start
    if mode == "takeoff":
        track = status_track(flight)
        if track is not None:
            t, g, _ = track
            up = np.flatnonzero(g[:-1] & ~g[1:])
            if up.size:
                t0 = float(t[up[0] + 1])
    off = np.zeros(3)
    if pos_s is not None:
        p = resample_field(pos_s.t, np.asarray(pos_s["position"], np.float64), np.array([t0]), "linear")
        off[:2] = np.asarray(p, np.float64).reshape(-1)[:2]
    return t0, off


def _altitude_sources(flight: Flight) -> list[tuple[str, Stream]]:
    out = []
    if "truth" in flight and "position" in flight["truth"]:
        out.append(("truth", flight["truth"]))
    for kind in ("mocap", "reference"):
        out += [(s.name, s) for s in streams_of_kind(flight, kind) if "position" in s]
    out += [(s.name, s) for s in estimate_streams(flight) if "position" in s]
    return out


def _blueprint(
    plans: list[_FlightPlan], groups: dict[tuple, _Group], overlays: dict[str, list] | None = None
) -> rrb.Blueprint:
    """3D view, on-ground timeline and events on the left (when there is something to show),
    one tab of time series per sensor stream (plus ``state``: truth, estimates, altitude) on the
    right. Each view holds the same quantity of every flight, so flights and estimates overlay."""
    tabs: dict[str, list[rrb.View]] = {}
    alt = [f"/flights/{p.name}/derived/altitude/**" for p in plans if p.has_altitude]
    alt += [f"/flights/{p.name}/status/on_ground" for p in plans if p.has_status]
    if alt:
        tabs["state"] = [
            rrb.TimeSeriesView(origin="/flights", contents=alt, name="altitude (up) [m] and on ground")
        ]
    for g in groups.values():
        tabs.setdefault(g.tab, []).append(
            rrb.TimeSeriesView(origin="/flights", contents=g.contents, name=g.title)
        )
    by_key: dict[str, tuple[str, list[str]]] = {}
    for fname, ovs in (overlays or {}).items():
        for ov in ovs:
            by_key.setdefault(ov.key, (ov.title, []))[1].append(f"/flights/{fname}/overlay/{ov.key}/**")
    for title, contents in by_key.values():
        tabs.setdefault("estimate vs truth", []).append(
            rrb.TimeSeriesView(origin="/flights", contents=contents, name=title)
        )
    containers = []
    for tab, views in tabs.items():
        cols = 1 if len(views) <= 3 else 2
        containers.append(rrb.Grid(*views, grid_columns=cols, name=tab))
    left: list[rrb.View] = []
    shares: list[float] = []
    if any(p.has_world for p in plans):
        left.append(
            rrb.Spatial3DView(
                origin="/flights",
                contents=[f"/flights/{p.name}/world/**" for p in plans if p.has_world],
                name="3D (ENU, z up; body axes FRD)",
            )
        )
        shares.append(5.0)
    if any(p.has_status for p in plans):
        status = [p.name for p in plans if p.has_status]
        left.append(
            rrb.StateTimelineView(
                origin="/flights",
                contents=[f"/flights/{n}/status/phase" for n in status],
                name="on ground / in air",
            )
        )
        left.append(
            rrb.TextLogView(
                origin="/flights", contents=[f"/flights/{n}/events" for n in status], name="events"
            )
        )
        shares += [1.0, 1.0]
    right = rrb.Tabs(*containers)
    root = (
        rrb.Horizontal(rrb.Vertical(*left, row_shares=shares), right, column_shares=[2, 3]) if left else right
    )
    return rrb.Blueprint(root, rrb.TimePanel(timeline=TIMELINE), collapse_panels=False)


# ---------------------------------------------------------------------------------------- sending
def _stride(s: Stream, rate_hz: float | None) -> int:
    if rate_hz is None or s.rate_hz <= rate_hz:
        return 1
    return int(np.ceil(s.rate_hz / rate_hz))


def _times(t: np.ndarray, offset: float) -> rr.TimeColumn:
    ns = np.round((np.asarray(t, dtype=np.float64) - offset) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


def _send_series(rec: rr.RecordingStream, plan: _FlightPlan, opts: ViewOptions) -> None:
    by_stream: dict[str, list[_Series]] = {}
    for s in plan.series:
        by_stream.setdefault(s.stream, []).append(s)
    for sname, items in by_stream.items():
        stream = plan.flight[sname]
        k = _stride(stream, opts.truth_rate_hz if sname == "truth" else opts.sensor_rate_hz)
        tcol = _times(stream.t[::k], plan.t_offset)
        flat: dict[str, np.ndarray] = {}
        for item in items:
            if item.field not in flat:
                v = np.asarray(stream[item.field][::k])
                flat[item.field] = v.reshape(v.shape[0], -1).astype(np.float64)
            col = flat[item.field][:, 0 if item.column is None else item.column]
            rec.log(item.entity, rr.SeriesLines(colors=[item.color], names=[item.label]), static=True)
            rec.send_columns(item.entity, indexes=[tcol], columns=rr.Scalars.columns(scalars=col))


def _send_status(rec: rr.RecordingStream, plan: _FlightPlan) -> None:
    track = status_track(plan.flight)
    if track is None:
        return
    t, flag, source = track
    root = f"/flights/{plan.name}"
    changes = ground_transitions(t, flag)
    rows_t = np.array([t[0]] + [c[0] for c in changes] + ([t[-1]] if t[-1] > t[0] else []))
    rows_v = np.array(
        [float(flag[0])] + [float(c[1]) for c in changes] + ([float(flag[-1])] if t[-1] > t[0] else [])
    )
    rec.log(
        f"{root}/status/on_ground",
        rr.SeriesLines(
            names=[f"{plan.name}: on ground ({source})"],
            colors=[(90, 90, 90)],
            interpolation_mode="StepAfter",
        ),
        static=True,
    )
    rec.send_columns(
        f"{root}/status/on_ground",
        indexes=[_times(rows_t, plan.t_offset)],
        columns=rr.Scalars.columns(scalars=rows_v),
    )
    rec.log(
        f"{root}/status/phase",
        rr.StateConfiguration(values=["on ground", "in air"], colors=[0x9E9E9EFF, 0x42A5F5FF]),
        static=True,
    )
    states = ["on ground" if flag[0] else "in air"] + ["on ground" if g else "in air" for _, g in changes]
    st = np.array([t[0]] + [c[0] for c in changes])
    rec.send_columns(
        f"{root}/status/phase",
        indexes=[_times(st, plan.t_offset)],
        columns=rr.StateChange.columns(state=states),
    )
    texts = [f"log starts {states[0]} ({source})"] + [
        ("landing: on ground" if g else "take-off: in air") + f" ({source})" for _, g in changes
    ]
    rec.send_columns(
        f"{root}/events",
        indexes=[_times(st, plan.t_offset)],
        columns=rr.TextLog.columns(text=texts, level=["INFO"] * len(texts)),
    )


def _pose_sources(flight: Flight) -> tuple[Stream | None, Stream | None]:
    """(position stream, attitude stream) for the body pose, best first."""
    pos = None
    for cand in [
        flight.streams.get("truth"),
        *streams_of_kind(flight, "mocap"),
        *streams_of_kind(flight, "reference"),
    ]:
        if cand is not None and "position" in cand:
            pos = cand
            break
    att = None
    for cand in [
        flight.streams.get("truth"),
        *streams_of_kind(flight, "mocap"),
        *streams_of_kind(flight, "attitude"),
    ]:
        if cand is not None and "q" in cand and cand.specs["q"].interp == "quat":
            att = cand
            break
    return pos, att


def _send_world(rec: rr.RecordingStream, plan: _FlightPlan, opts: ViewOptions) -> None:
    flight, root = plan.flight, f"/flights/{plan.name}/world"
    base_color = _TAB10[plan.index % len(_TAB10)]
    # trajectories (static line strips)
    for j, (src, s) in enumerate(_altitude_sources(flight)):
        p = np.asarray(s["position"], dtype=np.float64)
        k = max(1, int(np.ceil(len(s) / opts.trajectory_max_points)))
        enu = zup_position(p[::k] - plan.world_offset_ned)
        color = base_color if src == "truth" else _shade(_TAB10[(plan.index + j) % len(_TAB10)], 2)
        rec.log(
            f"{root}/trajectory/{_safe(src)}",
            rr.LineStrips3D([enu], colors=[color], radii=0.005, labels=[f"{plan.name}:{src}"]),
            static=True,
        )
    # body pose
    pos_s, att_s = _pose_sources(flight)
    clock_s = pos_s if pos_s is not None else att_s
    if clock_s is not None:
        k = _stride(clock_s, opts.pose_rate_hz)
        tp = clock_s.t[::k]
        cols = {}
        if pos_s is not None:
            cols["translation"] = zup_position(
                np.asarray(pos_s["position"], dtype=np.float64)[::k] - plan.world_offset_ned
            )
        else:
            cols["translation"] = np.zeros((tp.size, 3))
        if att_s is not None:
            q = att_s["q"][::k] if att_s is clock_s else resample_field(att_s.t, att_s["q"], tp, "quat")
            cols["quaternion"] = zup_quaternion_xyzw(q)
        rec.log(f"{root}/body", rr.TransformAxes3D(opts.axes_length_m), static=True)
        rec.log(
            f"{root}/body/frame",
            rr.Boxes3D(half_sizes=[opts.body_half_size_m], colors=[base_color], fill_mode="MajorWireframe"),
            static=True,
        )
        rec.send_columns(
            f"{root}/body", indexes=[_times(tp, plan.t_offset)], columns=rr.Transform3D.columns(**cols)
        )
        _send_arrows(rec, plan, opts)
    # estimated positions as moving markers
    for s in estimate_streams(flight):
        if "position" not in s:
            continue
        k = _stride(s, opts.pose_rate_hz)
        ent = f"{root}/estimate/{_safe(s.name)}"
        rec.log(
            ent,
            rr.Points3D([[0.0, 0.0, 0.0]], radii=0.04, colors=[_shade(base_color, 2)], labels=[s.name]),
            static=True,
        )
        rec.send_columns(
            ent,
            indexes=[_times(s.t[::k], plan.t_offset)],
            columns=rr.Transform3D.columns(
                translation=zup_position(
                    np.asarray(s["position"], dtype=np.float64)[::k] - plan.world_offset_ned
                )
            ),
        )


def _arrow_columns(sites: np.ndarray, vectors: np.ndarray) -> rr.ComponentColumnList:
    """Arrows3D columns with one batch of ``A`` arrows per row; ``vectors`` is (m, A, 3)."""
    m, a = vectors.shape[:2]
    origins = np.broadcast_to(sites, (m, a, 3)).reshape(m * a, 3)
    return rr.Arrows3D.columns(vectors=vectors.reshape(m * a, 3), origins=origins).partition([a] * m)


def _send_arrows(rec: rr.RecordingStream, plan: _FlightPlan, opts: ViewOptions) -> None:
    flight, body = plan.flight, f"/flights/{plan.name}/world/body"
    sites, axes = anemometer_geometry(flight)
    n_sites = sites.shape[0]
    labels = [f"A{i}" for i in range(n_sites)]
    anem = [s for s in streams_of_kind(flight, "anemometer") if "flow" in s]
    truth = flight.streams.get("truth")
    if anem or (truth is not None and "induced_flow" in truth):
        rec.log(
            f"{body}/anemometer_sites",
            rr.Points3D(sites, radii=0.008, labels=labels, colors=[(40, 40, 40)] * n_sites),
            static=True,
        )
    if anem:
        s = anem[0]
        flow = np.asarray(s["flow"], dtype=np.float64).reshape(len(s), -1)
        if flow.shape[1] != n_sites:
            raise ValidationError(
                f"stream '{s.name}' field 'flow' has {flow.shape[1]} sensors but the anemometer mounting "
                f"(metadata['anemometer'] or the default) has {n_sites} sites"
            )
        k = _stride(s, opts.arrow_rate_hz)
        vec = opts.arrow_scale_s * flow[::k, :, None] * axes[None, :, :]
        colors = [_TAB10[i % len(_TAB10)] for i in range(n_sites)]
        rec.log(
            f"{body}/anemometer",
            rr.Arrows3D.from_fields(colors=colors, labels=labels, radii=0.004),
            static=True,
        )
        rec.send_columns(
            f"{body}/anemometer",
            indexes=[_times(s.t[::k], plan.t_offset)],
            columns=_arrow_columns(sites, vec),
        )
    if truth is not None and "induced_flow" in truth:
        ind = np.asarray(truth["induced_flow"], dtype=np.float64)
        if ind.ndim != 3 or ind.shape[1:] != (n_sites, 3):
            raise ValidationError(
                f"stream 'truth' field 'induced_flow' has shape {ind.shape}, expected (n, {n_sites}, 3) "
                f"for the {n_sites} anemometer sites"
            )
        k = _stride(truth, opts.arrow_rate_hz)
        rec.log(
            f"{body}/induced_flow",
            rr.Arrows3D.from_fields(colors=[(220, 50, 180)] * n_sites, radii=0.003),
            static=True,
        )
        rec.send_columns(
            f"{body}/induced_flow",
            indexes=[_times(truth.t[::k], plan.t_offset)],
            columns=_arrow_columns(sites, opts.arrow_scale_s * ind[::k]),
        )
    if truth is not None and "air_velocity" in truth:
        k = _stride(truth, opts.arrow_rate_hz)
        va = np.asarray(truth["air_velocity"], dtype=np.float64)[::k, None, :]
        rec.log(
            f"{body}/air_velocity",
            rr.Arrows3D.from_fields(colors=[(255, 160, 0)], labels=["air velocity"], radii=0.005),
            static=True,
        )
        rec.send_columns(
            f"{body}/air_velocity",
            indexes=[_times(truth.t[::k], plan.t_offset)],
            columns=_arrow_columns(np.zeros((1, 3)), opts.arrow_scale_s * va),
        )


def _send_altitude(rec: rr.RecordingStream, plan: _FlightPlan, opts: ViewOptions) -> None:
    flight, root = plan.flight, f"/flights/{plan.name}/derived/altitude"
    ref = None
    for j, (src, s) in enumerate(_altitude_sources(flight)):
        k = _stride(s, opts.truth_rate_hz if src == "truth" else opts.sensor_rate_hz)
        up = -np.asarray(s["position"], dtype=np.float64)[:, 2]
        if ref is None:
            ref = (s.t, up, src)
        ent = f"{root}/{_safe(src)}"
        color = (0, 0, 0) if src == "truth" else _TAB10[(j + 1) % len(_TAB10)]
        rec.log(
            ent,
            rr.SeriesLines(names=[f"{plan.name}: {src} (-d)"], colors=[_shade(color, plan.index)]),
            static=True,
        )
        rec.send_columns(
            ent, indexes=[_times(s.t[::k], plan.t_offset)], columns=rr.Scalars.columns(scalars=up[::k])
        )
    for b in streams_of_kind(flight, "baro"):
        if "pressure" not in b:
            continue
        h = baro_altitude(b)
        label = f"{plan.name}: {b.name} pressure altitude"
        if ref is not None:
            h = h + float(np.interp(b.t[0], ref[0], ref[1]))
            label += f" (offset to {ref[2]} at start)"
        k = _stride(b, opts.sensor_rate_hz)
        ent = f"{root}/{_safe(b.name)}"
        rec.log(ent, rr.SeriesLines(names=[label], colors=[_shade((214, 39, 40), plan.index)]), static=True)
        rec.send_columns(
            ent, indexes=[_times(b.t[::k], plan.t_offset)], columns=rr.Scalars.columns(scalars=h[::k])
        )


# ---------------------------------------------------------------------------------------- overlay
@dataclass
class _Overlay:
    """One quantity and its truth: ``tracks`` are (source, t, values (n, k), component names)."""

    key: str
    title: str
    tracks: list[tuple[str, np.ndarray, np.ndarray, list[str]]]


def _overlays(flight: Flight, opts: ViewOptions) -> list[_Overlay]:
    """The estimate-against-truth pairs of a flight (module docstring); none without ``truth``."""
    from .odometry import truth_baro_bias_m

    truth = flight.streams.get("truth")
    if truth is None:
        return []
    kt = _stride(truth, opts.truth_rate_hz)
    tt = truth.t[::kt]
    xyz = ["x", "y", "z"]
    out: list[_Overlay] = []
    net = flight.streams.get("network")
    if net is not None:
        kn = _stride(net, opts.sensor_rate_hz)

        def add(key: str, title: str, fld: str, ref: np.ndarray | None, comps: list[str]) -> None:
            if fld in net and ref is not None:
                v = np.asarray(net[fld], np.float64)[::kn].reshape(-1, len(comps))
                out.append(
                    _Overlay(
                        key,
                        title,
                        [("truth", tt, ref.reshape(len(tt), -1), comps), ("network", net.t[::kn], v, comps)],
                    )
                )

        vb = None
        if "velocity" in truth and "q" in truth:
            vb = rotate_to_body(truth["q"][::kt], np.asarray(truth["velocity"], np.float64)[::kt])
        add("network_velocity_body", "network velocity_body vs truth [m/s, frd]", "velocity_body", vb, xyz)
        acc = np.asarray(truth["acceleration"], np.float64)[::kt] if "acceleration" in truth else None
        add("network_acceleration", "network acceleration vs truth [m/s^2, ned]", "acceleration", acc, xyz)
        og = np.asarray(truth["on_ground"], np.float64)[::kt] if "on_ground" in truth else None
        add(
            "network_on_ground", "on-ground probability vs truth.on_ground", "on_ground_probability", og, [""]
        )
    biases = []
    if "imu_accel_bias" in truth:
        ref = np.asarray(truth["imu_accel_bias"], np.float64)[::kt]
        biases.append(("accel_bias", "accelerometer bias vs truth [m/s^2, frd]", ref, xyz))
    if "baro_bias" in truth and "air_density" in truth:
        ref = truth_baro_bias_m(truth)[::kt]
        biases.append(("baro_bias", "barometer bias vs truth [m, down]", ref, [""]))
    for fld, title, ref, comps in biases:
        tracks = [("truth", tt, ref.reshape(len(tt), -1), comps)]
        for s in estimate_streams(flight):
            if fld in s and np.any(np.asarray(s[fld]) != 0):
                k = _stride(s, opts.sensor_rate_hz)
                tracks.append(
                    (s.name, s.t[::k], np.asarray(s[fld], np.float64)[::k].reshape(-1, len(comps)), comps)
                )
        if len(tracks) > 1:
            out.append(_Overlay(fld, title, tracks))
    return out


def _send_overlays(rec: rr.RecordingStream, plan: _FlightPlan, overlays: list[_Overlay], many: bool) -> None:
    prefix = f"{plan.name}:" if many else ""
    for ov in overlays:
        for j, (source, t, values, comps) in enumerate(ov.tracks):
            for c, comp in enumerate(comps):
                ent = f"/flights/{plan.name}/overlay/{ov.key}/{_safe(source)}" + (f"/{comp}" if comp else "")
                base = _RGB_COMPONENTS[c % len(_RGB_COMPONENTS)] if len(comps) > 1 else (60, 110, 230)
                # the truth darkest, each estimate a lighter shade of the component's colour
                color = _shade(base, 3) if source == "truth" else _shade(base, 2 * j)
                label = f"{prefix}{source}" + (f".{comp}" if comp else "")
                rec.log(ent, rr.SeriesLines(colors=[color], names=[label]), static=True)
                rec.send_columns(
                    ent, indexes=[_times(t, plan.t_offset)], columns=rr.Scalars.columns(scalars=values[:, c])
                )


# ---------------------------------------------------------------------------------------- public
def write_recording(
    flights: list[Flight] | Flight,
    out: Path,
    names: list[str] | None = None,
    spawn: bool = False,
    options: ViewOptions | None = None,
) -> Path:
    """Write ``flights`` to the Rerun recording ``out`` (``.rrd``) with a default blueprint.

    Each flight becomes the subtree ``/flights/<name>`` (``names``, else the metadata ``name`` /
    ``id`` / source file stem, made unique). The file is written to a temporary name and renamed.
    With ``spawn`` the Rerun viewer is started on the file (detached; tests never do this).
    Returns ``out``. Bad input raises :class:`~flightlog.FlightLogError` subclasses.
    """
    opts = options or ViewOptions()
    flist = [flights] if isinstance(flights, Flight) else list(flights)
    if not flist:
        raise ValidationError("write_recording: no flights given")
    for i, f in enumerate(flist):
        if not isinstance(f, Flight):
            raise ValidationError(f"write_recording: item {i} is a {type(f).__name__}, not a Flight")
        if not f.streams:
            raise ValidationError(f"write_recording: flight {i} has no streams")
    fnames = flight_names(flist, names)
    groups: dict[tuple, _Group] = {}
    plans = [
        _plan_flight(f, n, i, groups, len(flist) > 1, opts)
        for i, (f, n) in enumerate(zip(flist, fnames, strict=True))
    ]
    overlays = {p.name: _overlays(p.flight, opts) for p in plans}
    blueprint = _blueprint(plans, groups, overlays)

    out = Path(out)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FormatError(f"{out}: cannot create the folder: {exc.strerror or exc}") from None
    rec = rr.RecordingStream("aio", recording_id=str(uuid.uuid4()), send_properties=False)
    done = False
    try:
        rec.save(tmp, default_blueprint=blueprint)
        rec.send_recording_name(", ".join(fnames))
        rec.log("/flights", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for plan in plans:
            _send_world(rec, plan, opts)
            _send_altitude(rec, plan, opts)
            _send_status(rec, plan)
            _send_series(rec, plan, opts)
            _send_overlays(rec, plan, overlays[plan.name], len(plans) > 1)
        rec.flush()
        rec.disconnect()
        os.replace(tmp, out)
        done = True
    except FlightLogError:
        raise
    except OSError as exc:
        raise FormatError(f"{out}: cannot write the recording: {exc.strerror or exc}") from None
    except (ValueError, TypeError) as exc:  # rerun rejects data it cannot encode
        raise ValidationError(f"{out}: could not write the recording: {exc}") from None
    finally:
        if not done:
            rec.disconnect()
            if tmp.exists():
                tmp.unlink()
    if spawn:
        spawn_viewer(out)
    return out


def spawn_viewer(rrd: Path) -> subprocess.Popen:
    """Start the Rerun viewer on ``rrd`` in its own process and return it (not waited for)."""
    return subprocess.Popen([sys.executable, "-m", "rerun", str(rrd)], start_new_session=True)
