"""The ``aio`` command line: a thin layer that parses, calls the library and prints.

Each subcommand is two functions: ``add_<name>_parser(subparsers)`` registers its arguments and
sets ``func`` to ``cmd_<name>(args) -> int``. :data:`SUBCOMMANDS` lists the registration
functions; a new subcommand adds its own pair and one entry there.

Errors on bad input (any :class:`~flightlog.errors.FlightLogError`, and ``OSError``) print one line
``aio: error: <message>`` on stderr and exit with status 2; the message names the file. Output
files are written atomically (:func:`flightlog.storage.save_flight`), so a failed command leaves
no partial file.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from flightlog.errors import FlightLogError

EXIT_OK = 0
EXIT_ERROR = 2
PROG = "aio"


class CliError(FlightLogError):
    """A usage problem found after parsing (e.g. output path equals input path)."""


# ------------------------------------------------------------------------------------------ info
def add_info_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "info",
        help="list the streams of a flight file (HDF5 flight or PX4 ULog)",
        description="Show each stream of a flight: samples, mean rate, duration, fields and gaps.",
    )
    p.add_argument(
        "path", metavar="PATH", help="HDF5 flight (.h5), PX4 ULog (.ulg) or a dataset folder (manifest.json)"
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_info)


def _format_fields(stream: dict[str, Any]) -> str:
    parts = []
    for name in stream["fields"]:
        shape = stream["shapes"].get(name, [])
        dims = "[" + "x".join(str(d) for d in shape) + "]" if shape else ""
        parts.append(f"{name}{dims} {stream['units'][name]}")
    return ", ".join(parts)


def _format_gaps(gaps: list[list[float]]) -> str:
    if not gaps:
        return "-"
    a, b = gaps[0]
    more = f" (+{len(gaps) - 1} more)" if len(gaps) > 1 else ""
    return f"{len(gaps)}: {a:.3f}-{b:.3f} s{more}"


def format_info_table(summary: dict[str, Any]) -> str:
    """The human-readable table printed by ``aio info``."""
    streams = summary["streams"]
    head = (
        f"{summary['source']}  ({summary.get('format') or 'flight'}, {len(streams)} streams, "
        f"{summary['duration_s']:.3f} s from t = {summary['t_start_s']:.3f} s)"
    )
    rows = [("stream", "samples", "rate Hz", "duration s", "fields", "gaps")]
    for name, s in streams.items():
        rows.append(
            (
                name,
                str(s["n"]),
                f"{s['rate_hz']:.1f}",
                f"{s['duration_s']:.3f}",
                _format_fields(s),
                _format_gaps(s["gaps"]),
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    right = {1, 2, 3}
    lines = [head]
    for r in rows:
        cells = [
            c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        lines.append("  ".join(cells).rstrip())
    return "\n".join(lines)


def dataset_summary(root: Path) -> dict[str, Any]:
    """Summary of a dataset folder; opening it verifies every flight's sha256 against the manifest."""
    from flightlog.dataset import Dataset

    ds = Dataset.open(root, verify=True)
    return {
        "source": str(root),
        "format": "aio-dataset",
        "duration_s": float(sum(e["duration_s"] for e in ds.entries)),
        "n_flights": len(ds.entries),
        "splits": {k: len(v) for k, v in ds.splits.items()},
        "flights": {e["id"]: {"split": e["split"], "duration_s": e["duration_s"]} for e in ds.entries},
        "config": ds.config,
    }


def format_dataset_table(summary: dict[str, Any]) -> str:
    splits = ", ".join(f"{k} {n}" for k, n in summary["splits"].items()) or "no flights"
    lines = [
        f"{summary['source']}  (dataset, {summary['n_flights']} flights, "
        f"{summary['duration_s']:.1f} s in all; {splits}; checksums verified)"
    ]
    for fid, e in summary["flights"].items():
        lines.append(f"  {fid:<24} {e['split']:<6} {e['duration_s']:9.2f} s")
    return "\n".join(lines)


def cmd_info(args: argparse.Namespace) -> int:
    from flightlog.readers import read_flight, summarize

    path = Path(args.path)
    if path.is_dir() and (path / "manifest.json").exists():
        summary = dataset_summary(path)
        print(json.dumps(summary, indent=2, allow_nan=False) if args.json else format_dataset_table(summary))
        return EXIT_OK
    summary = summarize(read_flight(args.path))
    if args.json:
        print(json.dumps(summary, indent=2, allow_nan=False))
    else:
        print(format_info_table(summary))
    return EXIT_OK


# --------------------------------------------------------------------------------------- convert
def add_convert_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "convert",
        help="convert a log (PX4 ULog, or an HDF5 flight) to an HDF5 flight file",
        description="Read a log into the Flight data model and write it as one HDF5 flight file.",
    )
    p.add_argument("log", metavar="LOG", help="input log (.ulg or .h5)")
    p.add_argument("out", metavar="OUT.h5", help="output HDF5 flight file (written atomically)")
    p.add_argument("--anemometer-topic", metavar="TOPIC", help="ULog topic holding anemometer readings")
    p.add_argument(
        "--anemometer-fields",
        metavar="A,B,C",
        help="comma-separated fields of TOPIC, one flow column each (m/s after --anemometer-scale)",
    )
    p.add_argument(
        "--anemometer-scale", metavar="K", type=float, default=1.0, help="flow = K * value (default 1)"
    )
    p.set_defaults(func=cmd_convert, _parser=p)


def cmd_convert(args: argparse.Namespace) -> int:
    from flightlog.readers import read_flight
    from flightlog.storage import save_flight

    if (args.anemometer_topic is None) != (args.anemometer_fields is None):
        args._parser.error("--anemometer-topic and --anemometer-fields go together")
    options: dict[str, Any] = {}
    if args.anemometer_topic is not None:
        fields = [f.strip() for f in args.anemometer_fields.split(",") if f.strip()]
        if not fields:
            args._parser.error("--anemometer-fields needs at least one field name")
        options["anemometer_topic"] = {
            "topic": args.anemometer_topic,
            "fields": fields,
            "scale": args.anemometer_scale,
        }
    src, out = Path(args.log), Path(args.out)
    if out.exists() and src.exists() and out.resolve() == src.resolve():
        raise CliError(f"{out}: output would overwrite the input log")
    if out.is_dir():
        raise CliError(f"{out}: is a directory, expected an output file name")
    flight = read_flight(src, **options)
    written = save_flight(flight, out)
    names = ", ".join(f"{name} ({len(s)})" for name, s in flight.streams.items())
    print(f"wrote {written}: {len(flight.streams)} streams, {flight.duration:.3f} s: {names}")
    return EXIT_OK


# ------------------------------------------------------------------------------------------ view
def add_view_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "view",
        help="write a rerun recording (.rrd) of one or more flights",
        description="Write a rerun recording with a layout: 3D trajectory and pose, anemometer and "
        "induced-flow arrows, every stream as time series, on-ground periods; flights side by side.",
    )
    p.add_argument("flights", metavar="FLIGHT", nargs="+", help="HDF5 flight or PX4 ULog files")
    p.add_argument("--out", metavar="FILE.rrd", required=True, help="recording to write")
    p.add_argument("--spawn", action="store_true", help="open the rerun viewer on the recording")
    p.add_argument("--png", metavar="FILE.png", help="also write a one-page summary plot of the first flight")
    p.set_defaults(func=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    from eval.plots import plot_flight_summary
    from eval.view import write_recording
    from flightlog.readers import read_flight

    flights = [read_flight(f) for f in args.flights]
    out = write_recording(flights, Path(args.out), spawn=args.spawn)
    print(f"wrote {out}")
    if args.png:
        print(f"wrote {plot_flight_summary(flights[0], Path(args.png))}")
    return EXIT_OK


# -------------------------------------------------------------------------------------- generate
def add_generate_parser(subparsers: argparse._SubParsersAction) -> None:
    from sim.dataset import PLANS

    p = subparsers.add_parser(
        "generate",
        help="simulate a dataset of flights (parallel, reproducible, resumable)",
        description="Simulate N flights from the floor to the floor with every sensor and write them "
        "as a dataset (manifest with splits and checksums). Re-running the same command resumes.",
    )
    p.add_argument("--out", metavar="DIR", required=True, help="dataset folder")
    p.add_argument("--flights", metavar="N", type=int, default=4, help="number of flights (default 4)")
    p.add_argument(
        "--duration", metavar="S", type=float, default=180.0, help="plan duration per flight, s (default 180)"
    )
    p.add_argument("--seed", metavar="K", type=int, default=0, help="dataset seed (default 0)")
    p.add_argument("--workers", metavar="W", type=int, default=1, help="worker processes (default 1)")
    p.add_argument(
        "--batch",
        metavar="B",
        type=int,
        default=1,
        help="fly B flights together in one MuJoCo model per worker (default 1: one by one; "
        "not with randomised parameters)",
    )
    p.add_argument("--plan", choices=PLANS, default="manual", help="pilot (default manual)")
    p.add_argument(
        "--effects",
        metavar="SPEC",
        default=None,
        help="switch effects on/off, e.g. -ground_effect,+wind (see aio effects)",
    )
    p.add_argument("--config", metavar="FILE", help="TOML/JSON: effects, vehicle overrides, randomize ranges")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_generate)


def _generate_config(args: argparse.Namespace) -> Any:
    from sim.dataset import GenerateConfig, read_config_file

    file_cfg = read_config_file(args.config) if args.config else {}
    effects = args.effects if args.effects is not None else str(file_cfg.get("effects", ""))
    extra = {k: file_cfg[k] for k in ("vehicle", "randomize") if k in file_cfg}
    if "arena" in file_cfg:
        extra["arena"] = tuple(float(x) for x in file_cfg["arena"])
    if "splits" in file_cfg:
        extra["splits"] = tuple(float(x) for x in file_cfg["splits"])
    return GenerateConfig(
        flights=args.flights,
        duration=args.duration,
        seed=args.seed,
        plan=args.plan,
        effects=effects,
        batch=args.batch,
        **extra,
    )


def cmd_generate(args: argparse.Namespace) -> int:
    from sim.dataset import generate

    cfg = _generate_config(args)
    ds = generate(args.out, cfg, workers=args.workers, progress=not args.no_progress, log=print)
    splits = ", ".join(f"{k} {len(v)}" for k, v in ds.splits.items())
    print(
        f"wrote {args.out}: {len(ds.entries)} flights ({splits}), manifest {Path(args.out) / 'manifest.json'}"
    )
    return EXIT_OK


# ----------------------------------------------------------------------------------------- check
def add_check_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "check",
        help="check simulated flights: whole lifetime, inside the arena, no crash",
        description="For every flight of a dataset (or one flight file): finite, inside the arena, "
        "took off and landed, on the floor at both ends, one airborne period, no crash.",
    )
    p.add_argument("path", metavar="PATH", help="dataset folder or flight file")
    p.add_argument("--json", action="store_true", help="print every flight's figures as JSON")
    p.set_defaults(func=cmd_check)


def cmd_check(args: argparse.Namespace) -> int:
    from eval.checks import check_dataset, check_flight
    from flightlog.readers import read_flight

    path = Path(args.path)
    if path.is_dir():
        results = check_dataset(path)
    else:
        results = {path.stem: check_flight(read_flight(path))}
    if args.json:
        print(json.dumps(results, indent=2))
    n_ok = sum(r["ok"] for r in results.values())
    if not args.json:
        for fid, r in results.items():
            if not r["ok"]:
                print(f"FAIL {fid}: {r}")
        h = [r["max_height_m"] for r in results.values()]
        g0 = [r["ground_start_s"] for r in results.values()]
        g1 = [r["ground_end_s"] for r in results.values()]
        tilt = [r["max_tilt_deg"] for r in results.values()]
        print(
            f"{n_ok} of {len(results)} flights pass: max height {min(h):.2f}-{max(h):.2f} m, "
            f"on the floor {min(g0):.1f}+ s before and {min(g1):.1f}+ s after, max tilt {max(tilt):.1f} deg"
        )
    return EXIT_OK if n_ok == len(results) else 1


# ------------------------------------------------------------------------------------------ demo
def add_demo_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the main job on embedded defaults: simulate flights, write a dataset, a rerun file, a PNG",
        description="Simulate a few short manual flights from the floor to the floor with every sensor, "
        "write them as a dataset, a rerun recording and a PNG summary, and print where they are.",
    )
    p.add_argument("--out", metavar="DIR", default="aio-demo", help="output folder (default aio-demo)")
    p.add_argument("--flights", metavar="N", type=int, default=3, help="number of flights (default 3)")
    p.add_argument("--duration", metavar="S", type=float, default=20.0, help="plan duration, s (default 20)")
    p.add_argument("--workers", metavar="W", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--seed", metavar="K", type=int, default=0)
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    from eval.plots import plot_flight_summary
    from eval.view import write_recording
    from flightlog.storage import make_folder
    from sim.dataset import GenerateConfig, generate

    out = make_folder(args.out)  # before the simulation: a bad --out is said at once
    data = out / "dataset"
    cfg = GenerateConfig(flights=args.flights, duration=args.duration, seed=args.seed, plan="manual")
    print(f"simulating {cfg.flights} manual flights of {cfg.duration:g} s (plus ground, takeoff, landing)")
    ds = generate(data, cfg, workers=args.workers, log=print)
    flights = [ds.load(fid) for fid in ds.ids()]
    rrd = write_recording(flights, out / "demo.rrd", names=ds.ids())
    png = plot_flight_summary(flights[0], out / "summary.png")
    print(f"dataset:   {data} ({len(flights)} flights, manifest {data / 'manifest.json'})")
    print(f"rerun:     {rrd}  (open with: rerun {rrd})")
    print(f"summary:   {png}")
    return EXIT_OK


# ------------------------------------------------------------------------------------------- main
#: Registration functions of every subcommand, in the order ``aio --help`` lists them.
SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    add_info_parser,
    add_convert_parser,
    add_view_parser,
    add_generate_parser,
    add_check_parser,
    add_demo_parser,
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Airflow-inertial odometry testbed: flights, simulation, estimation."
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if isinstance(exc, OSError) and exc.filename is not None and str(exc.filename) not in text:
        text = f"{exc.filename}: {text}"
    return text or type(exc).__name__


#: options whose value may begin with "-" (an effects spec such as ``-ground_effect,+wind``),
#: which argparse would otherwise take for an option of its own
_DASH_VALUE_OPTIONS = ("--effects",)


def _join_dash_values(argv: list[str]) -> list[str]:
    """``--effects -ground_effect`` as ``--effects=-ground_effect``, the form argparse accepts."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if tok in _DASH_VALUE_OPTIONS and nxt and nxt.startswith("-") and not nxt.startswith("--"):
            out.append(f"{tok}={nxt}")
            i += 2
        else:
            out.append(tok)
            i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``aio`` with ``argv`` (default ``sys.argv[1:]``) and return the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(_join_dash_values(list(sys.argv[1:] if argv is None else argv)))
    except SystemExit as exc:  # --help (0) or a usage error (2), already printed by argparse
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR
    try:
        return int(args.func(args))
    except SystemExit as exc:  # parser.error() inside a subcommand
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR
    except (FlightLogError, OSError) as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
