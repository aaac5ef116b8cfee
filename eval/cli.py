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
import contextlib
import json
import shutil
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from flightlog.errors import FlightLogError

from .cli_backend import add_backend_arguments
from .cli_dataset import add_dataset_parser
from .cli_gap import add_gap_parser
from .cli_odometry import add_eval_parser, add_report_parser, add_run_parser
from .cli_train import add_predict_parser, add_train_parser
from .cli_validate import add_validate_parser

EXIT_OK = 0
EXIT_ERROR = 2
PROG = "aio"


class CliError(FlightLogError):
    """A usage problem found after parsing (e.g. output path equals input path)."""


@contextlib.contextmanager
def naming_file(path: str | Path, flight: Any) -> Iterator[None]:
    """Errors about ``flight`` (read from ``path``) name ``path``: a converted flight's messages
    start with its metadata ``source``, the log it was converted from, which is not the file the
    user gave. Wrap what a subcommand does with a flight it read in this."""
    try:
        yield
    except FlightLogError as exc:
        source = str(getattr(flight, "metadata", {}).get("source", ""))
        text = str(exc)
        given = str(path)
        if source and source != given and text.startswith(f"{source}:"):
            rest = text[len(source) + 1 :].lstrip()
            raise type(exc)(f"{given}: {rest} (converted from {source})") from None
        raise


# ------------------------------------------------------------------------------------------ info
def add_info_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "info",
        help="list the streams of a flight file or real log (any format read_flight reads)",
        description="Show each stream of a flight: samples, mean rate, duration, fields and gaps. "
        "Reads HDF5 flights, PX4 ULog, PX4 ulog2csv exports (a folder or one of its CSVs), DIDO "
        "data.hdf5, Neural-Fly CSV and Crazyflie uSD CSV, chosen by content.",
    )
    p.add_argument(
        "path",
        metavar="PATH",
        help="flight file or real log (.h5, .ulg, DIDO .hdf5, Neural-Fly/Crazyflie .csv, ulog2csv "
        "folder), or a dataset folder (manifest.json)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument(
        "--capabilities",
        action="store_true",
        help="list which parts of the pipeline the flight supports and the inputs it lacks",
    )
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


def format_info_table(summary: dict[str, Any], width: int | None = None) -> str:
    """The human-readable table printed by ``aio info``; the fields column is wrapped to fit
    ``width`` characters (default: the terminal's width)."""
    streams = summary["streams"]
    name = summary.get("file") or summary["source"]
    source = f"; source {summary['source']}" if summary["source"] not in ("", name) else ""
    head = (
        f"{name}  ({summary.get('format') or 'flight'}, {len(streams)} streams, "
        f"{summary['duration_s']:.3f} s from t = {summary['t_start_s']:.3f} s{source})"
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
    return head + "\n" + _wrapped_table(rows, wrap=4, right={1, 2, 3}, width=width)


def _wrapped_table(rows: list[tuple[str, ...]], wrap: int, right: set[int], width: int | None = None) -> str:
    """Aligned columns; column ``wrap`` (a comma-separated list) is wrapped at its commas so the
    table fits ``width`` characters (default: the terminal's), continuation lines indented."""
    if width is None:
        width = shutil.get_terminal_size((100, 24)).columns
    n = len(rows[0])
    widths = [max(len(r[i]) for r in rows) for i in range(n)]
    others = sum(w for i, w in enumerate(widths) if i != wrap) + 2 * (n - 1)
    room = max(width - others, 24)

    def pieces(text: str) -> list[str]:
        lines, cur = [], ""
        for part in text.split(", "):
            cand = f"{cur}, {part}" if cur else part
            if cur and len(cand) > room:
                lines.append(cur + ",")
                cur = "  " + part
            else:
                cur = cand
        return [*lines, cur]

    wrapped = [pieces(r[wrap]) for r in rows]
    widths[wrap] = min(widths[wrap], max(len(x) for w in wrapped for x in w))
    out = []
    for r, parts in zip(rows, wrapped, strict=True):
        for k, part in enumerate(parts):
            cells = []
            for i, (c, w) in enumerate(zip(r, widths, strict=True)):
                c = part if i == wrap else (c if k == 0 else "")
                cells.append(c.rjust(w) if i in right else c.ljust(w))
            out.append("  ".join(cells).rstrip())
    return "\n".join(out)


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
    flight = read_flight(args.path)
    if getattr(args, "capabilities", False):
        from flightlog.capabilities import capabilities, format_capabilities

        rows = capabilities(flight)
        print(json.dumps(rows, indent=2) if args.json else format_capabilities(rows, str(args.path)))
        return EXIT_OK
    with naming_file(args.path, flight):
        summary = summarize(flight)
    summary["file"] = str(args.path)  # the source may be the log a converted file came from
    if args.json:
        print(json.dumps(summary, indent=2, allow_nan=False))
    else:
        print(format_info_table(summary))
    return EXIT_OK


# --------------------------------------------------------------------------------------- convert
def add_convert_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "convert",
        help="convert a log (PX4 ULog or ulog2csv export, DIDO, Neural-Fly or Crazyflie CSV, or an "
        "HDF5 flight) to an HDF5 flight file",
        description="Read a log into the Flight data model and write it as one HDF5 flight file.",
    )
    p.add_argument(
        "log",
        metavar="LOG",
        help="input log, chosen by content: .ulg, .h5, DIDO .hdf5, Neural-Fly or Crazyflie .csv, "
        "a ulog2csv folder or one of its CSVs",
    )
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
    p.add_argument("--force", action="store_true", help="replace OUT.h5 if it exists")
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
    if out.exists() and not args.force:
        raise CliError(f"{out}: exists already (use --force to replace it)")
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
    p.add_argument(
        "--align",
        choices=("none", "start", "takeoff"),
        default="none",
        help="time axis of each flight: its own clock (default), from its start, or from its first "
        "take-off (e.g. a real log beside a simulated flight); start/takeoff also shift each 3D "
        "trajectory horizontally to the origin at that instant",
    )
    p.set_defaults(func=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    from eval.plots import plot_flight_summary
    from eval.view import ViewOptions, write_recording
    from flightlog.readers import read_flight

    flights = [read_flight(f) for f in args.flights]
    with contextlib.ExitStack() as names:
        for path, flight in zip(args.flights, flights, strict=True):
            names.enter_context(naming_file(path, flight))
        opts = ViewOptions(align=getattr(args, "align", "none"))
        out = write_recording(flights, Path(args.out), spawn=args.spawn, options=opts)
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
        help="switch effects on/off, e.g. -ground_effect,+wind,-imu_vibration: any effect that "
        "aio effects lists, dynamics or sensor",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="TOML/JSON: effects, [vehicle] overrides, [randomize] ranges, [pilot] (the manual pilot's "
        "ManualLimits) and [approach] (the final approach's FinalApproach) settings, SI units",
    )
    p.add_argument(
        "--vehicle",
        metavar="NAME",
        default="paper",
        help="vehicle preset: paper (default, the paper's 500 g quadrotor) or one of assets/vehicles/ "
        "(crazyflie, dido, neural-fly, neuromhe); --config vehicle overrides apply on top",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_backend_arguments(p, "flights")
    p.set_defaults(func=cmd_generate)


def _generate_config(args: argparse.Namespace) -> Any:
    from sim.dataset import GenerateConfig, read_config_file

    file_cfg = read_config_file(args.config) if args.config else {}
    effects = args.effects if args.effects is not None else str(file_cfg.get("effects", ""))
    extra = {k: file_cfg[k] for k in ("vehicle", "randomize", "pilot", "approach") if k in file_cfg}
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
        vehicle_preset=getattr(args, "vehicle", "paper"),
        **extra,
    )


def cmd_generate(args: argparse.Namespace) -> int:
    from sim.dataset import generate

    cfg = _generate_config(args)
    ds = generate(
        args.out,
        cfg,
        workers=args.workers,
        progress=not args.no_progress,
        log=print,
        backend=args.backend,
        address=args.address,
    )
    splits = ", ".join(f"{k} {len(v)}" for k, v in ds.splits.items())
    print(
        f"wrote {args.out}: {len(ds.entries)} flights ({splits}), manifest {Path(args.out) / 'manifest.json'}"
    )
    return EXIT_OK


# ----------------------------------------------------------------------------------------- check
def add_check_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "check",
        help="check simulated flights (not real logs): whole lifetime, inside the arena, no crash",
        description="For every simulated flight of a dataset (or one simulated flight file): finite, "
        "inside the arena, took off and landed, on the floor at both ends, one airborne period, no crash. "
        "It reads the simulator's truth stream, so it is for simulated flights only; a real log "
        "(PX4 ULog, a converted log) has none: see aio info for those.",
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
        flight = read_flight(path)
        if flight.metadata.get("source") != "sim" or "truth" not in flight:
            what = flight.metadata.get("format") or flight.metadata.get("source") or "flight"
            raise CliError(
                f"{path}: not a simulated flight ({what}, no simulator truth stream): aio check checks "
                "simulated flights only (use aio info for a real log)"
            )
        with naming_file(path, flight):
            results = {path.stem: check_flight(flight)}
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
    from eval.demo import DemoConfig

    d = DemoConfig()
    p = subparsers.add_parser(
        "demo",
        help="the whole chain on embedded defaults: flights, networks, odometry, drift table, report, rerun",
        description="Simulate a few short manual flights as a dataset, run the networks (the shipped default "
        "models; with --train, or when none are installed, trained briefly on the dataset first) and the AIO "
        "observer with its baselines on the held-back test flight, print the drift table of aio eval, write "
        "the report of aio report and the rerun recording of estimate vs truth, and print where each is.",
    )
    p.add_argument("--out", metavar="DIR", default="aio-demo", help="output folder (default aio-demo)")
    p.add_argument(
        "--flights", metavar="N", type=int, default=d.flights, help=f"number of flights (default {d.flights})"
    )
    p.add_argument(
        "--duration",
        metavar="S",
        type=float,
        default=d.duration,
        help=f"plan duration, s (default {d.duration:g})",
    )
    p.add_argument(
        "--workers", metavar="W", type=int, default=d.workers, help=f"worker processes (default {d.workers})"
    )
    p.add_argument("--seed", metavar="K", type=int, default=d.seed)
    p.add_argument("--train", action="store_true", help="train the networks briefly first and use those")
    p.add_argument(
        "--epochs",
        metavar="N",
        type=int,
        default=d.epochs,
        help=f"training epochs with --train (default {d.epochs})",
    )
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    from eval.demo import DemoConfig, format_outputs, run_demo

    cfg = DemoConfig(
        flights=args.flights,
        duration=args.duration,
        seed=args.seed,
        workers=args.workers,
        train=args.train,
        epochs=args.epochs,
    )
    print(format_outputs(run_demo(args.out, cfg, log=print)))
    return EXIT_OK


# --------------------------------------------------------------------------------------- effects
def add_effects_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "effects",
        help="list the simulator's effects: name, group, default, description, parameters",
        description="The registry of effects that aio generate --effects and --config switch: every "
        "physical and sensor effect with its group, default (on/off), description and the parameters "
        "of its dataclass with units and default values.",
    )
    p.add_argument("names", metavar="NAME", nargs="*", help="only these effects (default: all)")
    p.add_argument("--group", metavar="G", help="only effects of group G (e.g. dynamics, sensor:imu)")
    p.add_argument("--json", action="store_true", help="print the registry as JSON")
    p.set_defaults(func=cmd_effects)


def effects_listing(names: Sequence[str] = (), group: str | None = None) -> list[dict[str, Any]]:
    """The registry entries (``sim.effects.registry.describe_effect``) as ``aio effects`` lists them."""
    from sim.effects import registry
    from sim.vehicle import dynamics_effects

    dynamics_effects()  # imports every effect module (registry.import_effect_modules)
    unknown = [n for n in names if n not in registry.EFFECTS]
    if unknown:
        raise CliError(f"unknown effect(s) {', '.join(unknown)} (known: {', '.join(registry.EFFECTS)})")
    groups = sorted({i.group for i in registry.EFFECTS.values()})
    if group is not None and group not in groups:
        raise CliError(f"unknown effect group '{group}' (known: {', '.join(groups)})")
    return [
        registry.describe_effect(info)
        for name, info in registry.EFFECTS.items()
        if (not names or name in names) and (group is None or info.group == group)
    ]


def _format_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_format_value(x) for x in v) + "]"
    return json.dumps(v) if isinstance(v, str) else str(v)


def format_effects(entries: list[dict[str, Any]]) -> str:
    """The text ``aio effects`` prints: one line per effect by group, then the parameters of each
    parameter class once (``name = default unit``; ``?`` where the unit is not declared)."""
    lines = [
        f"{len(entries)} effects; switch with aio generate --effects -name,+name (or 'effects' in --config)"
    ]
    width = max((len(e["name"]) for e in entries), default=0)
    group = None
    for e in entries:
        if e["group"] != group:
            group = e["group"]
            lines.append(f"{group}:")
        state = "on " if e["default_on"] else "off"
        lines.append(f"  {e['name']:<{width}}  {state}  {e['description']}")
    by_class: dict[str, tuple[list[str], list[dict[str, Any]]]] = {}
    for e in entries:
        if e["params_class"] is not None:
            by_class.setdefault(e["params_class"], ([], e["params"]))[0].append(e["name"])
    for cls, (users, params) in by_class.items():
        lines.append("")
        lines.append(f"{cls} (parameters of {', '.join(users)}):")
        pw = max((len(q["name"]) for q in params), default=0)
        for q in params:
            unit = "?" if q["unit"] is None else q["unit"]
            lines.append(f"  {q['name']:<{pw}} = {_format_value(q['default'])} {unit}".rstrip())
    return "\n".join(lines)


def cmd_effects(args: argparse.Namespace) -> int:
    entries = effects_listing(args.names, args.group)
    if args.json:
        print(json.dumps({"effects": entries}, indent=2, allow_nan=False))
    else:
        print(format_effects(entries))
    return EXIT_OK


# ------------------------------------------------------------------------------------------- main
#: Registration functions of every subcommand, in the order ``aio --help`` lists them.
SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    add_info_parser,
    add_convert_parser,
    add_view_parser,
    add_generate_parser,
    add_dataset_parser,
    add_effects_parser,
    add_check_parser,
    add_demo_parser,
    add_train_parser,
    add_predict_parser,
    add_run_parser,
    add_eval_parser,
    add_report_parser,
    add_validate_parser,
    add_gap_parser,
]


def version_string() -> str:
    """What ``aio --version`` prints: the package version, the software version every written
    flight records (``flightlog.storage.software_version``) and, for a source checkout, its commit."""
    from importlib.metadata import PackageNotFoundError, version

    from flightlog.storage import PACKAGE_NAME, software_version

    try:
        package = version(PACKAGE_NAME)
    except PackageNotFoundError:
        package = "not installed"
    text = f"{PROG} {package} ({PACKAGE_NAME}; software_version {software_version()!r} in written files"
    commit = _source_commit()
    if commit:
        text += f"; source commit {commit[:12]}"
    return text + f"; Python {sys.version.split()[0]})"


class _VersionAction(argparse.Action):
    """``--version`` printed as one line (argparse's own action re-wraps it to the terminal)."""

    def __call__(self, parser, namespace, values, option_string=None):  # noqa: ANN001
        print(version_string())
        parser.exit()


def _source_commit() -> str | None:
    """The commit of the git checkout this package runs from (read from ``.git``), if any."""
    git = Path(__file__).resolve().parents[1] / ".git"
    try:
        head = (git / "HEAD").read_text().strip()
        if head.startswith("ref: "):
            ref = head[5:]
            path = git / ref
            if path.is_file():
                return path.read_text().strip()
            for line in (git / "packed-refs").read_text().splitlines():
                if line.endswith(" " + ref):
                    return line.split()[0]
            return None
        return head or None
    except OSError:
        return None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Airflow-inertial odometry testbed: flights, simulation, estimation."
    )
    parser.add_argument(
        "--version", action=_VersionAction, nargs=0, help="print the package and software version and exit"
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
    except BrokenPipeError:  # the reader of the output went away (``aio effects | head``)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except (FlightLogError, OSError) as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
