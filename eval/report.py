"""``aio report``: an HTML page (PNG figures embedded, so the one file is self-contained) and a
Markdown page (PNG files beside it) from results of ``aio run``, with the paper's figures:

1. network predictions against truth over the whole lifetime: body-frame velocity, inertial
   acceleration, on-ground probability (paper Figs. of Sec. V-D);
2. inertial velocity error of the velocity network alone (grey) and of the fused estimate (blue)
   (paper Fig. fusion a);
3. position per axis: fused estimate (blue), integrated velocity network (grey), reference (red)
   (Fig. fusion b);
4. bias estimates against the truth biases the simulator records: accelerometer bias (body),
   barometer bias (m, down; the truth pressure bias since the first samples over ``rho g``), and
   the velocity estimator's vertical bias (Fig. fusion c, d);
5. the trajectory in two halves, from start (orange) to end (green) (Fig. traj);
6. the baseline table of ``aio eval`` (:mod:`eval.odometry`);

and beside the pages the rerun recording of each result (``<name>.rrd``, estimate against truth:
:mod:`eval.view`), linked from both.

Panels are drawn only for what the result holds (a real log has no ``truth``; its reference is
``mocap``). Every file is written to a temporary name and renamed.

A result of ``aio run`` on a real log holds only what the log supports (issue 16): the attitude
filter alone (``estimate_attitude``), the IMU-only dead reckoning from a still start
(``estimate_imu``), the pressure altitude (``pressure_altitude``), and in its metadata
``odometry.skipped`` (one ``part: reason`` per part skipped) and ``odometry.notes`` (how the filter
started). Its section (:func:`real_log_section`) gives the reference and its provenance
(``metadata["mocap_provenance"]``: motion capture, or an onboard estimate, never simulator truth),
one line per part that ran with its error against the reference where the log has one (attitude
RMSE roll/pitch/yaw, and beside it the onboard attitude estimate the log carries; dead-reckoning
drift and ATE; height RMSE), one line per part skipped with the reason, the capability map of the
input streams (:func:`flightlog.capabilities.capabilities`, the table of ``aio info
--capabilities``), and the figures of what ran: attitude against the reference
(:func:`figure_attitude`), dead-reckoning position per axis (:func:`figure_dead_reckoning`),
pressure altitude (:func:`figure_pressure_altitude`). Every section, simulated or real, ends with
the flight's capability map.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from flightlog import Flight, Stream
from flightlog.errors import FormatError, MissingStreamError
from flightlog.frames import rotate_to_body, rotate_to_inertial
from flightlog.storage import load_flight, make_folder, write_bytes_atomic

from .odometry import (
    ATTITUDE_STREAM,
    BASELINE_TITLES,
    OTHER_TITLES,
    PRESSURE_ALTITUDE_STREAM,
    evaluate,
    format_table,
    reference,
    summarise,
    truth_baro_bias_m,
)

BLUE, GREY, RED = "tab:blue", "0.55", "tab:red"
#: rates of the report's recordings: every stream at most 100 Hz (``aio view`` keeps every sensor
#: sample); a 93 s result with its six estimate streams is 117 MB at full rate, 47 MB so
REPORT_VIEW_RATE_HZ = 100.0
AXES = ("x (N / F)", "y (E / R)", "z (D)")


def _figure(n_rows: int, n_cols: int, title: str, height: float = 2.4):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(max(5.0 * n_cols, 8.0), 0.8 + height * n_rows), dpi=90, layout="constrained")
    FigureCanvasAgg(fig)
    fig.suptitle(title, fontsize=11, fontweight="bold")
    axes = fig.subplots(n_rows, n_cols, squeeze=False, sharex=False)
    for ax in axes.flat:
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.tick_params(labelsize=8)
    return fig, axes


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _shade_ground(ax, t: np.ndarray, on_ground: np.ndarray) -> None:
    g = np.asarray(on_ground, bool)
    edges = np.flatnonzero(np.diff(np.r_[0, g.astype(np.int8), 0]))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t[a], t[min(b, len(t)) - 1], color="0.6", alpha=0.2, lw=0)


def figure_network(flight: Flight) -> bytes | None:
    """Network predictions against truth: body velocity, NED acceleration, on-ground probability."""
    if "network" not in flight or "truth" not in flight:
        return None
    net, tr = flight["network"], flight["truth"]
    ref = tr.resample(np.clip(net.t, tr.t[0], tr.t[-1]))
    fig, axes = _figure(3, 3, f"{_name(flight)}: network outputs (blue) vs truth (red)")
    if "velocity_body" in net:
        truth_vb = rotate_to_body(ref["q"], ref["velocity"])
        for i in range(3):
            ax = axes[0, i]
            ax.plot(net.t, truth_vb[:, i], color=RED, lw=0.8, label="truth")
            ax.plot(net.t, net["velocity_body"][:, i], color=BLUE, lw=0.6, label="network")
            ax.set_title(f"body velocity {('x F', 'y R', 'z D')[i]} [m/s]", fontsize=9)
    if "acceleration" in net:
        for i in range(3):
            ax = axes[1, i]
            ax.plot(net.t, ref["acceleration"][:, i], color=RED, lw=0.8)
            ax.plot(net.t, net["acceleration"][:, i], color=BLUE, lw=0.6)
            ax.set_title(f"acceleration {AXES[i]} [m/s^2]", fontsize=9)
    if "on_ground_probability" in net:
        ax = axes[2, 0]
        ax.plot(net.t, ref["on_ground"].astype(float), color=RED, lw=1.0)
        ax.plot(net.t, np.asarray(net["on_ground_probability"]).reshape(-1), color=BLUE, lw=0.6)
        ax.set_title("on-ground probability", fontsize=9)
    for ax in axes[2, 1:]:
        ax.set_visible(False)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    return _png(fig)


def figure_velocity_error(flight: Flight) -> bytes | None:
    """Inertial velocity error: the velocity network alone (grey) vs the fused estimate (blue)."""
    ref_s = reference(flight)
    if "estimate" not in flight or ref_s is None or "velocity" not in ref_s:
        return None
    est = flight["estimate"]
    ref = ref_s.resample(np.clip(est.t, ref_s.t[0], ref_s.t[-1]))
    fig, axes = _figure(3, 1, f"{_name(flight)}: velocity error, network alone (grey) vs fused (blue)")
    if "network" in flight and "velocity_body" in flight["network"]:
        net = flight["network"]
        q = est.resample(np.clip(net.t, est.t[0], est.t[-1]))["q"]
        v_net = rotate_to_inertial(q, net["velocity_body"])
        rn = ref_s.resample(np.clip(net.t, ref_s.t[0], ref_s.t[-1]))
        for i in range(3):
            axes[i, 0].plot(net.t, v_net[:, i] - rn["velocity"][:, i], color=GREY, lw=0.6)
    for i in range(3):
        ax = axes[i, 0]
        ax.plot(est.t, est["velocity"][:, i] - ref["velocity"][:, i], color=BLUE, lw=0.8)
        ax.set_title(f"velocity error {AXES[i]} [m/s]", fontsize=9)
        _shade_ground(ax, est.t, est["on_ground"])
    return _png(fig)


def figure_position(flight: Flight) -> bytes | None:
    """Position per axis: fused (blue), integrated velocity network (grey), reference (red)."""
    ref_s = reference(flight)
    if "estimate" not in flight or ref_s is None:
        return None
    est = flight["estimate"]
    fig, axes = _figure(3, 1, f"{_name(flight)}: position, fused (blue), network alone (grey), truth (red)")
    for i in range(3):
        ax = axes[i, 0]
        ax.plot(ref_s.t, ref_s["position"][:, i], color=RED, lw=1.0)
        if "estimate_velocity" in flight:
            v = flight["estimate_velocity"]
            ax.plot(v.t, v["position"][:, i], color=GREY, lw=0.7)
        ax.plot(est.t, est["position"][:, i], color=BLUE, lw=0.8)
        ax.set_title(f"position {AXES[i]} [m]", fontsize=9)
    return _png(fig)


def figure_biases(flight: Flight) -> bytes | None:
    """Bias estimates (blue) against the simulator's truth biases (red)."""
    if "estimate" not in flight:
        return None
    est = flight["estimate"]
    tr = flight["truth"] if "truth" in flight else None
    fig, axes = _figure(2, 3, f"{_name(flight)}: bias estimates (blue) vs truth (red)")
    for i in range(3):
        ax = axes[0, i]
        if tr is not None and "imu_accel_bias" in tr:
            ax.plot(tr.t, tr["imu_accel_bias"][:, i], color=RED, lw=1.0)
        ax.plot(est.t, est["accel_bias"][:, i], color=BLUE, lw=0.8)
        ax.set_title(f"accelerometer bias {('x F', 'y R', 'z D')[i]} [m/s^2]", fontsize=9)
        _shade_ground(ax, est.t, est["on_ground"])
    ax = axes[1, 0]
    if tr is not None and "baro_bias" in tr and "air_density" in tr:
        ax.plot(tr.t, truth_baro_bias_m(tr), color=RED, lw=1.0)
    ax.plot(est.t, est["baro_bias"], color=BLUE, lw=0.8)
    ax.set_title("barometer bias [m, down]", fontsize=9)
    ax = axes[1, 1]
    ax.plot(est.t, est["velocity_bias"][:, 2], color=BLUE, lw=0.8)
    ax.set_title("velocity-estimator bias z [m/s]", fontsize=9)
    axes[1, 2].set_visible(False)
    return _png(fig)


def figure_trajectory(flight: Flight) -> bytes | None:
    """The horizontal trajectory in two halves: reference (red), estimate (blue)."""
    ref_s = reference(flight)
    if "estimate" not in flight or ref_s is None:
        return None
    est = flight["estimate"]
    t_mid = 0.5 * (est.t[0] + est.t[-1])
    fig, axes = _figure(1, 2, f"{_name(flight)}: trajectory (blue) vs truth (red)", height=4.5)
    for ax, (a, b) in zip(axes[0], ((est.t[0], t_mid), (t_mid, est.t[-1])), strict=True):
        se = (est.t >= a) & (est.t <= b)
        sr = (ref_s.t >= a) & (ref_s.t <= b)
        ax.plot(ref_s["position"][sr, 1], ref_s["position"][sr, 0], color=RED, lw=1.0)
        ax.plot(est["position"][se, 1], est["position"][se, 0], color=BLUE, lw=0.8)
        p = est["position"][se]
        ax.plot(p[0, 1], p[0, 0], "o", color="tab:orange")
        ax.plot(p[-1, 1], p[-1, 0], "o", color="tab:green")
        ax.set_title(f"{a - est.t[0]:.0f}-{b - est.t[0]:.0f} s (east right, north up) [m]", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
    return _png(fig)


FIGURES = (
    ("network", "Network predictions vs truth", figure_network),
    ("velocity_error", "Velocity error: network alone vs fused", figure_velocity_error),
    ("position", "Position vs truth", figure_position),
    ("biases", "Bias estimates vs truth", figure_biases),
    ("trajectory", "Trajectory in two halves", figure_trajectory),
)


def is_output(name: str) -> bool:
    """Whether stream ``name`` is one ``aio run`` adds (the rest of a result is its input flight)."""
    return name in ("network", "estimate", PRESSURE_ALTITUDE_STREAM) or name.startswith(
        ("estimate_", "network_")
    )


def input_flight(flight: Flight) -> Flight:
    """A result without the streams ``aio run`` added: the flight it ran on."""
    return flight.without(*[n for n in flight.streams if is_output(n)])


def outputs(flight: Flight) -> list[str]:
    """The streams ``aio run`` added to a result."""
    return [n for n in flight.streams if is_output(n)]


def attitude_reference(flight: Flight) -> tuple[str, Stream] | None:
    """The attitude a result's filter is compared with, in the capability map's order (simulator
    truth, the log's mocap, the flight controller's ``attitude``): ``(stream.field, stream)``."""
    for name in ("truth", "mocap", "attitude"):
        if name in flight and "q" in flight[name]:
            return f"{name}.q", flight[name]
    return None


def _euler_deg(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (deg, ZYX; yaw unwrapped) of body->NED quaternions (w, x, y, z)."""
    from scipy.spatial.transform import Rotation

    zyx = Rotation.from_quat(np.asarray(q, np.float64), scalar_first=True).as_euler("ZYX")
    zyx[:, 0] = np.unwrap(zyx[:, 0])
    return np.degrees(zyx[:, ::-1])


def figure_attitude(flight: Flight) -> bytes | None:
    """The attitude filter of a real-log result (``estimate_attitude``) against the reference
    attitude (red) and, where the reference is ground truth and the log also carries the flight
    controller's estimate ``attitude.q``, that estimate (grey)."""
    if ATTITUDE_STREAM not in flight:
        return None
    est = flight[ATTITUDE_STREAM]
    ref = attitude_reference(flight)
    fig, axes = _figure(
        3, 1, f"{_name(flight)}: attitude filter (blue) vs {ref[0] if ref else 'nothing'} (red)"
    )
    e = _euler_deg(est["q"])
    others = []
    if ref is not None:
        others.append((ref[1], RED, 1.0))
        if ref[0] != "attitude.q" and "attitude" in flight and "q" in flight["attitude"]:
            others.append((flight["attitude"], GREY, 0.7))
    for s, color, lw in others:
        a = _euler_deg(s["q"])
        # yaw of the reference continued from the estimate's first yaw (both unwrapped)
        i0 = int(np.searchsorted(s.t, est.t[0]).clip(0, len(s.t) - 1))
        a[:, 2] += 360.0 * np.round((e[0, 2] - a[i0, 2]) / 360.0)
        for i in range(3):
            axes[i, 0].plot(s.t, a[:, i], color=color, lw=lw)
    for i, label in enumerate(("roll", "pitch", "yaw")):
        axes[i, 0].plot(est.t, e[:, i], color=BLUE, lw=0.7)
        axes[i, 0].set_title(f"{label} [deg]", fontsize=9)
    return _png(fig)


def figure_dead_reckoning(flight: Flight) -> bytes | None:
    """Position per axis of the IMU-only dead reckoning of a real-log result (blue, where the full
    AIO did not run) against the reference (red)."""
    ref_s = reference(flight)
    if "estimate" in flight or "estimate_imu" not in flight or ref_s is None:
        return None
    est = flight["estimate_imu"]
    fig, axes = _figure(3, 1, f"{_name(flight)}: IMU-only dead reckoning (blue) vs reference (red)")
    for i in range(3):
        ax = axes[i, 0]
        ax.plot(ref_s.t, ref_s["position"][:, i], color=RED, lw=1.0)
        ax.plot(est.t, est["position"][:, i], color=BLUE, lw=0.8)
        ax.set_title(f"position {AXES[i]} [m]", fontsize=9)
    return _png(fig)


def figure_pressure_altitude(flight: Flight) -> bytes | None:
    """The barometer's down-position (blue) against the reference's (red)."""
    if PRESSURE_ALTITUDE_STREAM not in flight:
        return None
    alt = flight[PRESSURE_ALTITUDE_STREAM]
    ref_s = reference(flight)
    fig, axes = _figure(1, 1, f"{_name(flight)}: pressure altitude (blue) vs reference (red)")
    ax = axes[0, 0]
    if ref_s is not None:
        ax.plot(ref_s.t, ref_s["position"][:, 2], color=RED, lw=1.0)
    ax.plot(alt.t, alt["down"], color=BLUE, lw=0.8)
    ax.set_title("down position [m]", fontsize=9)
    return _png(fig)


REAL_FIGURES = (
    ("attitude", "Attitude filter vs reference", figure_attitude),
    ("dead_reckoning", "IMU-only dead reckoning vs reference", figure_dead_reckoning),
    ("pressure_altitude", "Pressure altitude vs reference", figure_pressure_altitude),
)


def _f3(v) -> str:
    return "/".join(f"{x:.2f}" for x in v)


def has_q(flight: Flight, name: str) -> bool:
    return name in flight and "q" in flight[name]


def _attitude_rmse(est: Stream, ref: Stream) -> list[float] | None:
    """RMSE roll, pitch, yaw (deg) of ``est.q`` against ``ref.q`` over their common span."""
    from observer import attitude_errors_deg

    lo, hi = max(est.t[0], ref.t[0]), min(est.t[-1], ref.t[-1])
    sel = (est.t >= lo) & (est.t <= hi)
    if sel.sum() < 2:
        return None
    err = attitude_errors_deg(est["q"][sel], ref.resample(est.t[sel])["q"])
    return np.sqrt(np.mean(err**2, axis=0)).tolist()


def real_log_section(flight: Flight, figures: dict | None) -> list[tuple[str, object]]:
    """The text of a real-log result's section as blocks ``(kind, content)``: ``("p", text)``,
    ``("ul", [items])``, ``("pre", text)`` (see the module docstring). ``figures``: the flight's
    :func:`eval.odometry.evaluate` figures, None without a reference."""
    meta = flight.metadata
    odo = meta.get("odometry", {})
    blocks: list[tuple[str, object]] = []
    src = odo.get("input") or meta.get("source", "")
    ref = reference(flight)
    att = attitude_reference(flight)
    if ref is None and att is None:
        ref_text = "no reference (no ground truth in this log): the parts that ran have no error figures"
    else:
        ref_text = "reference: " + ", ".join(
            x
            for x in (
                f"{ref.name}.position" if ref is not None else "",
                att[0] if att is not None else "",
            )
            if x
        )
        prov = meta.get("mocap_provenance")
        if prov and (ref is not None and ref.name == "mocap" or att is not None and att[0] == "mocap.q"):
            ref_text += f" ({prov})"
        if att is not None and att[0] == "attitude.q":
            ref_text += "; attitude against the flight controller's estimate attitude.q (not ground truth)"
    blocks.append(("p", f"Real log {src}: {ref_text}."))
    ran: list[str] = []
    m = figures or {}
    for name in outputs(flight):
        title = BASELINE_TITLES.get(name.removeprefix("estimate_"), OTHER_TITLES.get(name, name))
        line = f"{title} (`{name}`)"
        f = dict(m.get(name, {}))
        if "attitude_rmse_deg" not in f and att is not None and "q" in flight[name]:
            # no position reference (no drift figures) but an attitude to compare with
            rmse = _attitude_rmse(flight[name], att[1])
            if rmse is not None:
                f["attitude_rmse_deg"], f["attitude_reference"] = rmse, att[0]
        bits = []
        if "final_drift_m" in f:
            bits.append(
                f"final drift {f['final_drift_m']:.2f} m ({f['final_drift_pct']:.0f} % of "
                f"{f['distance_flown_m']:.1f} m flown), ATE {f['ate_m']:.2f} m"
            )
        if "velocity_rmse_ned" in f:
            bits.append(f"velocity RMSE N/E/D {_f3(f['velocity_rmse_ned'])} m/s")
        if "attitude_rmse_deg" in f:
            bits.append(
                f"attitude RMSE roll/pitch/yaw {_f3(f['attitude_rmse_deg'])} deg against "
                + f.get("attitude_reference", att[0] if att else "the reference")
            )
        if "height_rmse_m" in f:
            bits.append(
                f"height RMSE {f['height_rmse_m']:.2f} m, final error {f['height_final_error_m']:.2f} m"
            )
        if "duration_s" in f and bits:
            bits.append(f"over {f['duration_s']:.1f} s")
        if not bits:
            bits.append(
                "no reference to compare with"
                if ref is None and att is None
                else "no reference position to compare with"
                if ref is None
                else "no error figure"
            )
        ran.append(line + (": " + ", ".join(bits) if bits else ""))
    if att is not None and att[0] in ("mocap.q", "truth.q") and has_q(flight, "attitude"):
        rmse = _attitude_rmse(flight["attitude"], att[1])
        if rmse is not None:
            ran.append(
                "beside it, the onboard attitude estimate the log carries (`attitude.q`): RMSE "
                f"roll/pitch/yaw {_f3(rmse)} deg against {att[0]}"
            )
    blocks.append(("p", "Parts that ran:"))
    blocks.append(("ul", ran or ["none"]))
    notes = odo.get("notes") or []
    if notes:
        blocks.append(("p", "How they started:"))
        blocks.append(("ul", list(notes)))
    skipped = odo.get("skipped") or []
    blocks.append(("p", f"Parts skipped ({len(skipped)}), one line each with the reason:"))
    blocks.append(("ul", [f"skipped {s}" for s in skipped] or ["none"]))
    return blocks


def capability_block(flight: Flight) -> tuple[str, object]:
    """The capability map of the flight a result ran on, as ``("pre", table)``."""
    from flightlog.capabilities import capabilities, format_capabilities

    return ("pre", format_capabilities(capabilities(input_flight(flight)), "capability map"))


def _blocks_md(blocks) -> str:
    out = []
    for kind, content in blocks:
        if kind == "p":
            out.append(f"{content}\n")
        elif kind == "ul":
            out.append("\n".join(f"- {x}" for x in content) + "\n")
        else:
            out.append(f"```\n{content}\n```\n")
    return "\n".join(out)


def _blocks_html(blocks) -> str:
    out = []
    for kind, content in blocks:
        if kind == "p":
            out.append(f"<p>{html.escape(str(content))}</p>")
        elif kind == "ul":
            out.append("<ul>" + "".join(f"<li>{html.escape(str(x))}</li>" for x in content) + "</ul>")
        else:
            out.append(f"<pre>{html.escape(str(content))}</pre>")
    return "".join(out)


def report_names(results: list[str | Path]) -> list[str]:
    """A distinct name per result for its section and files: its stem; where stems clash (DIDO's
    ``data`` from several run folders), ``<folder>_<stem>``, numbered if that clashes too."""
    paths = [Path(r) for r in results]
    stems = [p.stem for p in paths]
    names = [p.stem if stems.count(p.stem) == 1 else f"{p.resolve().parent.name}_{p.stem}" for p in paths]
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if names.count(n) == 1 else f"{n}_{seen[n]}")
    return out


def _name(flight: Flight) -> str:
    return str(flight.metadata.get("_report_name", "flight"))


def _write(path: Path, data: bytes) -> None:
    try:
        write_bytes_atomic(path, data)
    except OSError as exc:
        raise FormatError(f"{path}: cannot write: {exc.strerror or exc}") from None


def write_report(
    results: list[str | Path], out: str | Path, rerun: bool = True, recordings: list[Path] | None = None
) -> tuple[Path, Path]:
    """Write ``out/index.html`` and ``out/report.md`` (with PNGs) for the result files and, with
    ``rerun``, the rerun recording of each result beside them (``out/<name>.rrd``, linked from both
    pages, :func:`eval.view.write_recording`); their paths are appended to ``recordings``."""
    out = make_folder(out)
    recordings = [] if recordings is None else recordings
    per_flight: dict[str, dict] = {}
    sections_md: list[str] = []
    sections_html: list[str] = []
    for r, key_name in zip(results, report_names(results), strict=True):
        r = Path(r)
        flight = load_flight(r)
        real = "estimate" not in flight
        if real and not outputs(flight):
            raise MissingStreamError(
                f"{r}: no stream 'estimate' nor any other output of 'aio run' "
                f"({ATTITUDE_STREAM}, estimate_imu, {PRESSURE_ALTITUDE_STREAM}): run 'aio run' first"
            )
        meta = dict(flight.metadata)
        meta["_report_name"] = key_name
        flight = Flight(flight.streams, meta)
        figures = None
        try:
            figures = per_flight[key_name] = evaluate(flight)
        except MissingStreamError:
            pass  # no reference trajectory: figures of what exists, no table row
        sections_md.append(f"## {key_name}\n")
        sections_html.append(f"<h2>{html.escape(key_name)}</h2>")
        if real:
            blocks = real_log_section(flight, figures)
            sections_md.append(_blocks_md(blocks))
            sections_html.append(_blocks_html(blocks))
        if rerun:
            from .view import ViewOptions, write_recording

            rrd = write_recording(
                flight,
                out / f"{key_name}.rrd",
                names=[key_name],
                options=ViewOptions(sensor_rate_hz=REPORT_VIEW_RATE_HZ),
            )
            recordings.append(rrd)
            sections_md.append(
                f"rerun recording (estimate vs truth): [{rrd.name}]({rrd.name}), "
                f"open with `rerun {rrd.name}`\n"
            )
            sections_html.append(
                f'<p>rerun recording (estimate vs truth): <a href="{html.escape(rrd.name)}">'
                f"{html.escape(rrd.name)}</a>, open with <code>rerun {html.escape(rrd.name)}</code></p>"
            )
        for key, title, fn in FIGURES + REAL_FIGURES if real else FIGURES:
            png = fn(flight)
            if png is None:
                continue
            name = f"{key_name}_{key}.png"
            _write(out / name, png)
            sections_md.append(f"### {title}\n\n![{title}]({name})\n")
            b64 = base64.b64encode(png).decode("ascii")
            sections_html.append(
                f"<h3>{html.escape(title)}</h3><img alt='{html.escape(title)}' "
                f"src='data:image/png;base64,{b64}'>"
            )
        cap = capability_block(flight)
        sections_md.append("### Capability map\n\n" + _blocks_md([cap]))
        sections_html.append("<h3>Capability map</h3>" + _blocks_html([cap]))
    table = format_table(summarise(per_flight)) if per_flight else "(no reference trajectory: no table)"
    legend = "\n".join(
        f"- {v}: `{'estimate' if k == 'estimate' else 'estimate_' + k}`" for k, v in BASELINE_TITLES.items()
    ) + "".join(f"\n- {v}: `{k}`" for k, v in OTHER_TITLES.items())
    md = (
        "# Airflow-inertial odometry report\n\n"
        f"{len(results)} flight(s). Drift figures: median / worst over the flights "
        "(`aio eval`; ATE with no alignment and with posyaw alignment, RPE over 10 s).\n\n"
        f"```\n{table}\n```\n\n{legend}\n\n" + "\n".join(sections_md)
    )
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>AIO report</title>"
        "<style>body{font-family:sans-serif;max-width:1200px;margin:auto}img{max-width:100%}"
        "pre{background:#f4f4f4;padding:8px;overflow-x:auto}</style></head><body>"
        "<h1>Airflow-inertial odometry report</h1>"
        f"<p>{len(results)} flight(s). Drift figures: median / worst over the flights.</p>"
        f"<pre>{html.escape(table)}</pre>" + "".join(sections_html) + "</body></html>"
    )
    md_path, html_path = out / "report.md", out / "index.html"
    _write(md_path, md.encode())
    _write(html_path, page.encode())
    return html_path, md_path
