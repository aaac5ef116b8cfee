"""The gap diagnosis report: ``DIR/report.md``, ``DIR/report.html`` (self-contained: figures
embedded as data URIs, and also written beside it), ``DIR/summary.json`` and the figures.

:func:`render` turns a :class:`eval.gap.diagnose.Diagnosis` into ``{file name: bytes}`` in memory
(figures included), and :func:`write_report` writes them with
:func:`flightlog.storage.write_bytes_atomic`, ``summary.json`` last: nothing is written before
everything has been rendered, and each file is complete or absent.

Sections: inputs and split; the calibration of the nominal model (value, bootstrap standard error
and 5-95 % interval, per-flight spread, what could not be fitted and why; noise levels); rotor
labels (simulator index -> the log's label); localisation (heat map
:func:`eval.gap.localise.heatmap`, ranked cells, departure spans); attribution (effect, parameters
with their interval, rotor, held-out explained, confidence, decided-by channels, runner-up; every
candidate tried); the unexplained flag; the shrink; skipped channels with their reasons; notes.
"""

from __future__ import annotations

import base64
import html
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from flightlog.storage import write_bytes_atomic

from .localise import heatmap

TOP_CELLS = 25
TOP_SPANS = 15
TOP_TRIED = 12


def _f(x: Any, digits: int = 4) -> str:
    if x is None:
        return "-"
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_f(v, digits) for v in x) + "]"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not np.isfinite(v):
        return "-"
    return f"{v:.{digits}g}"


# -------------------------------------------------------------------------------------- figures
def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
    return buf.getvalue()


def _heatmap_png(diag) -> bytes | None:
    if diag.localisation is None or not diag.localisation.cells:
        return None
    with tempfile.TemporaryDirectory(prefix="aio-gap-") as tmp:
        path = heatmap(
            diag.localisation, Path(tmp) / "heatmap.png", title="gap localisation: |score| per cell"
        )
        return path.read_bytes()


def _residual_png(diag) -> bytes | None:
    """Top localised channels along the first held-out flight: residual, with the claims'
    deltas subtracted when there are claims, and the departure spans shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not diag.heldout or diag.localisation is None:
        return None
    r = diag.heldout[0]
    chans = []
    for c in diag.localisation.cells:
        if c.channel in r.channels and c.channel not in chans:
            chans.append(c.channel)
        if len(chans) == 3:
            break
    if not chans:
        return None
    after = None
    if diag.attribution is not None and diag.attribution.claims:
        try:
            from .attribute import subtract

            after = subtract([r], diag.attribution.claims, diag.calibration.model)[0]
        except Exception:  # the figure is an aid; the numbers are in the tables
            after = None
    fig, axes = plt.subplots(len(chans), 1, figsize=(10, 2.2 * len(chans) + 0.6), squeeze=False, sharex=True)
    t0 = r.flight.t_start
    for ax, cname in zip(axes[:, 0], chans, strict=True):
        ch = r.channels[cname]
        ax.plot(ch.t - t0, np.where(ch.valid, ch.residual, np.nan), lw=0.5, color="0.3", label="residual")
        if after is not None and cname in after.channels:
            ca = after.channels[cname]
            ax.plot(
                ca.t - t0, np.where(ca.valid, ca.residual, np.nan), lw=0.5, color="C1", label="after claims"
            )
        for s in diag.localisation.spans:
            if s.flight == r.name and s.channel == cname:
                ax.axvspan(s.t_start - t0, s.t_end - t0, color="C3", alpha=0.15)
        ax.set_ylabel(f"{cname}\n[{ch.unit}]", fontsize=7)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("s from the log's first sample", fontsize=8)
    fig.suptitle(f"held-out flight {r.name}: residual (departure spans shaded)", fontsize=9)
    return _png(fig)


def _signature_png(diag) -> bytes | None:
    """The span attribution's signature (logs without motors, :mod:`eval.gap.signature`): per
    channel and band, the measured rise inside the span beside each tried candidate's simulated
    one."""
    at = diag.attribution
    tried = [t for t in (at.tried if at is not None else []) if t.get("cells")]
    if not tried:
        return None
    import matplotlib.pyplot as plt

    cells = tried[0]["cells"]
    # the cells are the raw sensors (the channels' measured side): the accelerometer, not its residual
    labels = [
        f"{c.replace('imu_kinematic_', 'accel ').replace('gyro_', 'gyro ')} {b} Hz" for c, b, _, _ in cells
    ]
    x = np.arange(len(cells))
    width = 0.8 / (1 + len(tried))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.55 * len(cells) + 2), 3.4))
    ax.bar(
        x,
        [m for _, _, m, _ in cells],
        width,
        color="0.35",
        label=f"measured ({Path(str(tried[0]['cells_flight'])).name})",
    )
    for j, t in enumerate(tried):
        ps = ", ".join(f"{k} {v:.3g}" for k, v in t["params"].items())
        ax.bar(x + (j + 1) * width, [s for _, _, _, s in t["cells"]], width, label=f"{t['effect']} ({ps})")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xticks(x + 0.4 - width / 2, labels, rotation=45, ha="right", fontsize=7)
    ax.set_ylabel("band RMS excess inside the span\n(units of its RMS outside)", fontsize=8)
    ax.legend(fontsize=7)
    ax.set_title("span signature: measured and simulated", fontsize=9)
    return _png(fig)


# --------------------------------------------------------------------------------------- blocks
def _blocks(diag, figures: dict[str, bytes]) -> list[tuple]:
    b: list[tuple] = []
    b.append(("h1", "Sim-to-real gap diagnosis"))
    b.append(
        (
            "ul",
            [
                f"diagnosed (--real): {', '.join(diag.real) or '-'}",
                f"reference (--reference): {', '.join(diag.reference) or 'none'}",
                f"vehicle: {diag.vehicle or '-'}",
                f"split: {diag.split.note}",
                "fit split: " + ", ".join(r.name for r in diag.fit),
                "held-out split: " + ", ".join(r.name for r in diag.heldout),
            ]
            + [f"excluded {k}: {v}" for k, v in diag.split.excluded.items()]
            + (
                [f"files skipped (not a flight log): {', '.join(diag.skipped_files)}"]
                if diag.skipped_files
                else []
            )
            + [f"note: {n}" for n in diag.notes]
            + (
                ["seconds per stage: " + ", ".join(f"{k} {v:.1f}" for k, v in diag.stage_seconds.items())]
                if getattr(diag, "stage_seconds", None)
                else []
            ),
        )
    )
    # calibration
    cal = diag.calibration
    b.append(("h2", "Calibration of the nominal model"))
    b.append(
        (
            "p",
            f"Fitted on {len(cal.fitted_on)} flight(s) before any gap is claimed; uncertainty: {cal.method}.",
        )
    )
    rows = []
    for name, p in cal.params.items():
        rows.append(
            [
                name,
                _f(p.get("value")),
                p.get("unit", ""),
                _f(p.get("std")),
                _f(p.get("ci")),
                _f(p.get("per_flight_std")),
                p.get("note", ""),
            ]
        )
    if rows:
        b.append(
            (
                "table",
                ["parameter", "value", "unit", "bootstrap std", "5-95 %", "per-flight std", "note"],
                rows,
            )
        )
    if cal.not_fitted:
        b.append(("table", ["not fitted", "why"], [[k, v] for k, v in cal.not_fitted.items()]))
    if cal.noise:
        b.append(
            (
                "table",
                ["noise level", "std", "unit", "from"],
                [[k, _f(v.get("std")), v.get("unit", ""), v.get("source", "")] for k, v in cal.noise.items()],
            )
        )
    if diag.rotors is not None:
        b.append(("h2", "Rotor labels"))
        rm = diag.rotors
        b.append(
            (
                "table",
                ["simulator rotor", "position", "esc column", "log label"],
                [
                    [str(k), str(rm.positions[k]), str(rm.columns[k]), rm.labels[k]]
                    for k in range(len(rm.labels))
                ],
            )
        )
        b.append(("p", f"Mapping from: {rm.source}. " + " ".join(rm.notes)))
    # localisation
    loc = diag.localisation
    b.append(("h2", "Localisation"))
    if loc is None:
        b.append(("p", "Not localised: no reference to compare with."))
    else:
        claimed = loc.claimed()
        b.append(
            (
                "p",
                f"{len(loc.cells)} cells scored on channels {', '.join(loc.channels)}; {len(claimed)} above "
                f"the threshold {loc.threshold:g} (score = standardised difference to the reference).",
            )
        )
        if "heatmap.png" in figures:
            b.append(("img", "heatmap.png", "heat map of |score| per channel x phase, one panel per band"))
        b.append(
            (
                "table",
                ["score", "channel", "phase", "regime", "band", "statistic", "diagnosed", "reference"],
                [
                    [
                        f"{c.score:+.1f}",
                        c.channel,
                        c.phase,
                        c.regime,
                        c.band,
                        c.statistic,
                        _f(c.diagnosed),
                        _f(c.reference),
                    ]
                    for c in loc.cells[:TOP_CELLS]
                ],
            )
        )
        if loc.spans:
            b.append(("h3", "Departure spans (CUSUM)"))
            rows = []
            for s in loc.spans[:TOP_SPANS]:
                t0 = next((r.flight.t_start for r in diag.fit + diag.heldout if r.name == s.flight), 0.0)
                rows.append(
                    [
                        s.flight,
                        s.channel,
                        s.band,
                        f"{s.t_start - t0:.1f}",
                        f"{s.t_end - t0:.1f}",
                        f"{s.peak:.0f}",
                        s.direction,
                    ]
                )
            b.append(("table", ["flight", "channel", "band", "from s", "to s", "peak", "direction"], rows))
        if "residuals.png" in figures:
            b.append(("img", "residuals.png", "residual of the top localised channels on a held-out flight"))
    # attribution
    b.append(("h2", "Attribution"))
    at = diag.attribution
    if at is None:
        reason = next((n for n in diag.notes if n.startswith("attribution")), "attribution not run")
        b.append(("p", f"{reason}: no effect is claimed."))
    else:
        if at.claims:
            rows = []
            for c in at.claims:
                params = ", ".join(
                    f"{k} = {_f(v)}"
                    + (f" [{_f(c.param_ci[k][0])}, {_f(c.param_ci[k][1])}]" if k in c.param_ci else "")
                    for k, v in c.params.items()
                )
                rows.append(
                    [
                        c.effect,
                        params,
                        c.rotor or "-",
                        _f(c.heldout_explained, 3),
                        _f(c.confidence, 3),
                        ", ".join(c.decided_by) or "-",
                        c.runner_up or "-",
                    ]
                )
            b.append(
                (
                    "table",
                    [
                        "effect",
                        "params (5-95 %)",
                        "rotor",
                        "held-out explained",
                        "confidence",
                        "decided by",
                        "runner-up",
                    ],
                    rows,
                )
            )
            for c in at.claims:
                if getattr(c, "rotor_decided_by", None):
                    b.append(("p", f"{c.effect}: rotor {c.rotor} told from {c.rotor_runner_up} by "
                              f"{', '.join(c.rotor_decided_by)}."))  # fmt: skip
                for cf in getattr(c, "rotor_confounded", None) or []:
                    b.append(
                        (
                            "p",
                            f"{c.effect}: rotor {c.rotor} is not told apart from {cf['rotor']} once "
                            f"{cf['with']} is fitted with each: {cf['rotor']} with it explains "
                            f"{cf['ratio']:.2f} of what {c.rotor} with it does on the held-out flights.",
                        )
                    )
        else:
            b.append(
                ("p", "No candidate effect explains enough of the held-out residual: nothing is claimed.")
            )
        b.append(("p", f"Candidates tried on channels: {', '.join(at.channels) or '-'}."))
        tried = sorted(at.tried, key=lambda d: -(d.get("heldout_explained") or -np.inf))[:TOP_TRIED]
        if tried:
            b.append(
                (
                    "table",
                    ["tried", "rotor", "params", "fit explained", "held-out explained"],
                    [
                        [
                            str(d.get("effect")),
                            str(d.get("rotor") if d.get("rotor") is not None else "-"),
                            ", ".join(f"{k} = {_f(v)}" for k, v in (d.get("params") or {}).items()),
                            _f(d.get("fit_explained"), 3),
                            _f(d.get("heldout_explained"), 3),
                        ]
                        for d in tried
                    ],
                )
            )
        if getattr(at, "skipped", None):
            b.append(("table", ["candidate not tried", "why"], [[k, v] for k, v in at.skipped.items()]))
        if "signature.png" in figures:
            b.append(("img", "signature.png", "span signature: measured and simulated, per channel and band"))
    unexplained = diag.summary()["unexplained"]
    b.append(("p", f"**Unexplained: {'yes' if unexplained else 'no'}**"))
    # shrink
    sh = diag.shrink
    b.append(("h2", "Shrink on the held-out flights"))
    b.append(
        (
            "table",
            ["metric", "before", "after", "ratio (after / before)"],
            [[str(sh.get("metric")), _f(sh.get("before")), _f(sh.get("after")), _f(sh.get("ratio"))]],
        )
    )
    per = getattr(diag, "shrink_per_channel", None) or []
    if per:
        acted = [r["channel"] for r in per if r.get("acts") and r["after"] > 1.0]
        untouched = [r["channel"] for r in per if not r.get("acts") and r["before"] > 1.0]
        text = (
            "Per channel (the same metric, one channel at a time, every held-out channel; 1 is the "
            "channel's noise level). Channels the claims act on, left above their noise: "
            + (", ".join(acted) if acted else "none")
            + ". Channels above their noise that the claims do not act on (a departure the claimed "
            "effects do not predict, or a replay input such as the motor shares): "
            + (", ".join(untouched) if untouched else "none")
            + "."
        )
        b.append(("p", text))
        b.append(
            (
                "table",
                ["channel", "claims act on it", "before", "after", "ratio"],
                [
                    [
                        r["channel"],
                        "yes" if r.get("acts") else "no",
                        _f(r["before"]),
                        _f(r["after"]),
                        _f(r["ratio"]),
                    ]
                    for r in per
                ],
            )
        )
    skipped = diag.skipped_channels()
    if skipped:
        b.append(("h2", "Skipped channels"))
        b.append(("table", ["channel", "reason"], [[k, v] for k, v in sorted(skipped.items())]))
    return b


def _md(blocks: list[tuple]) -> str:
    out: list[str] = []
    for blk in blocks:
        kind = blk[0]
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + blk[1])
        elif kind == "p":
            out.append(blk[1])
        elif kind == "ul":
            out.append("\n".join(f"- {x}" for x in blk[1]))
        elif kind == "table":
            head, rows = blk[1], blk[2]

            def cell(x: str) -> str:
                return str(x).replace("|", "\\|").replace("\n", " ")

            lines = ["| " + " | ".join(cell(h) for h in head) + " |", "|" + "---|" * len(head)]
            lines += ["| " + " | ".join(cell(x) for x in r) + " |" for r in rows]
            out.append("\n".join(lines))
        elif kind == "img":
            out.append(f"![{blk[2]}]({blk[1]})")
    return "\n\n".join(out) + "\n"


def _html(blocks: list[tuple], figures: dict[str, bytes]) -> str:
    esc = html.escape
    body: list[str] = []
    for blk in blocks:
        kind = blk[0]
        if kind in ("h1", "h2", "h3"):
            body.append(f"<{kind}>{esc(blk[1])}</{kind}>")
        elif kind == "p":
            text = esc(blk[1])
            if text.startswith("**") and text.endswith("**"):
                text = f"<strong>{text[2:-2]}</strong>"
            body.append(f"<p>{text}</p>")
        elif kind == "ul":
            body.append("<ul>" + "".join(f"<li>{esc(x)}</li>" for x in blk[1]) + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{esc(str(h))}</th>" for h in blk[1])
            rows = "".join("<tr>" + "".join(f"<td>{esc(str(x))}</td>" for x in r) + "</tr>" for r in blk[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "img":
            data = base64.b64encode(figures[blk[1]]).decode("ascii")
            body.append(
                f'<figure><img alt="{esc(blk[2])}" src="data:image/png;base64,{data}">'
                f"<figcaption>{esc(blk[2])} ({esc(blk[1])})</figcaption></figure>"
            )
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto;font-size:14px}"
        "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #bbb;padding:2px 6px;"
        "font-size:12px;text-align:left}th{background:#eee}img{max-width:100%}"
    )
    return (
        "<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>aio gap report</title>"
        f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )


def render(diag) -> dict[str, bytes]:
    """Every output file of a diagnosis, as bytes (module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    figures: dict[str, bytes] = {}
    hm = _heatmap_png(diag)
    if hm is not None:
        figures["heatmap.png"] = hm
    rp = _residual_png(diag)
    if rp is not None:
        figures["residuals.png"] = rp
    sg = _signature_png(diag)
    if sg is not None:
        figures["signature.png"] = sg
    blocks = _blocks(diag, figures)
    files = dict(figures)
    files["report.md"] = _md(blocks).encode("utf-8")
    files["report.html"] = _html(blocks, figures).encode("utf-8")
    files["summary.json"] = (json.dumps(diag.summary(), indent=2, allow_nan=False) + "\n").encode("utf-8")
    return files


def write_report(diag, out: str | os.PathLike[str]) -> list[Path]:
    """Render, then write every file into ``out`` (created), ``summary.json`` last."""
    files = render(diag)
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    order = [k for k in files if k != "summary.json"] + ["summary.json"]
    return [write_bytes_atomic(root / k, files[k]) for k in order]
