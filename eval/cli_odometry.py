"""``aio run``: the estimators and the AIO observer over flights, with the baselines
(:func:`eval.odometry.run_odometry`; on a real log without simulator truth the parts its streams
support, :func:`eval.odometry.run_supported`, with one line per part skipped); ``aio eval``: their
drift table against the reference trajectory (:func:`eval.odometry.evaluate`); ``aio report``: the
paper's figures and the table as HTML and Markdown (:func:`eval.report.write_report`).

Registered in :data:`eval.cli.SUBCOMMANDS` by :func:`add_run_parser`, :func:`add_eval_parser` and
:func:`add_report_parser`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_run_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "run",
        help="run the estimators and the AIO observer over flights (with the baselines)",
        description="For each flight: the networks of the model folder (default: the shipped models) add the "
        "stream 'network', the AIO observer (Table I's gains) the stream 'estimate' (position, velocity NED, "
        "q, accel_bias, velocity_bias, baro_bias, on_ground), and the baselines 'estimate_<name>' with the "
        "same fields (imu, velocity, no_baro, no_accel, and truth_network for simulated flights). Writes "
        "DIR/<flight name>.h5 with the input streams too. On a real log (no simulator truth) only the parts "
        "its streams support run (the capability map of 'aio info --capabilities'): one line per part "
        "skipped, the attitude filter alone as 'estimate_attitude' where the observer cannot run, the "
        "IMU-only dead reckoning from a start at rest or still (heading from the reference's first "
        "attitude without a magnetometer), and 'pressure_altitude' with a barometer.",
    )
    p.add_argument(
        "flights", metavar="FLIGHT", nargs="+", help="flight files (HDF5 flights or logs the readers know)"
    )
    p.add_argument("--models", metavar="M", default=None, help="model folder (default: the shipped models)")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument(
        "--truth-network",
        action="store_true",
        help="use truth-derived network outputs instead of the networks (simulated flights; no models)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from eval.odometry import OdometryConfig, run_metadata, run_odometry, run_supported
    from flightlog.errors import FlightLogError
    from flightlog.readers import read_flight
    from flightlog.storage import make_folder, save_flight
    from observer import truth_network

    estimator = None
    models = "truth-derived network outputs"
    if not args.truth_network:
        from estimators import Estimator

        estimator = Estimator(args.models)  # a bad model folder fails before any flight is read
        models = str(Path(args.models).resolve()) if args.models else "shipped default models"
    out = Path(args.out)
    inputs = [Path(f) for f in args.flights]
    names = result_names(inputs)
    if len(set(names)) != len(names):
        raise FlightLogError(f"{out}: two input flights share a name ({', '.join(sorted(names))})")
    for f, name in zip(inputs, names, strict=True):
        if (out / f"{name}.h5").resolve() == f.resolve():
            raise FlightLogError(f"{f}: the output would overwrite the input flight")
    make_folder(out)
    cfg = OdometryConfig()
    written = []
    nothing: list[str] = []
    bar = tqdm(inputs, unit="flight", desc="run", disable=args.no_progress)
    for f, name in zip(bar, names, strict=True):
        flight = read_flight(f)
        if "truth" in flight:  # a simulated flight: every part, or one error naming what is missing
            if args.truth_network:
                flight = flight.with_stream(truth_network(flight))
            result = run_metadata(run_odometry(flight, estimator, cfg), f, models, cfg)
        else:  # a real log: the parts its streams support, one line per part skipped
            result, skipped = run_supported(flight, estimator, cfg)
            if args.truth_network:
                skipped.insert(0, ("truth-derived network outputs", "no simulator truth (a real log)"))
            for part, why in skipped:
                bar.write(f"aio run: skipped {part} on {name}: {why}")
            notes = result.metadata.get("run_notes", [])
            for note in notes:
                bar.write(f"aio run: {name}: {note}")
            new = [n for n in result.streams if n not in flight.streams]
            if not new:
                bar.write(f"aio run: {name}: no part of the pipeline runs on it, nothing written")
                nothing.append(str(f))
                continue
            result = run_metadata(result, f, models, cfg)
            meta = dict(result.metadata)
            meta["odometry"] = {
                **meta["odometry"],
                "skipped": [f"{p}: {w}" for p, w in skipped],
                "notes": list(notes),
            }
            meta.pop("run_notes", None)
            result = type(result)(result.streams, meta)
        path = out / f"{name}.h5"
        save_flight(result, path)
        written.append(path)
    for path in written:
        print(f"wrote {path}")
    if not written:
        raise FlightLogError(f"{', '.join(nothing)}: no part of the pipeline runs on these flights")
    return 0


def result_names(inputs: list[Path]) -> list[str]:
    """The result name of each input: its stem; inputs whose stems clash take their folder's name
    (DIDO's sequences are each a ``data.hdf5`` in a folder named after the sequence)."""
    stems = [f.stem for f in inputs]
    return [f.resolve().parent.name if stems.count(f.stem) > 1 else f.stem for f in inputs]


def add_eval_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "eval",
        help="drift, ATE/RPE, velocity and attitude errors of 'aio run' results, with the baselines",
        description="Against the reference trajectory (truth, else mocap): final and maximum position drift, "
        "drift as % of the distance flown, ATE (evo APE: no alignment, and posyaw: best yaw + translation), "
        "RPE over 10 s (evo, NED displacement), velocity RMSE "
        "(NED, body), attitude RMSE and final biases beside the truth biases; median and worst over the "
        "flights, the full AIO beside each baseline.",
    )
    p.add_argument("results", metavar="RESULT", nargs="+", help="result files written by 'aio run'")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=cmd_eval)


def cmd_eval(args: argparse.Namespace) -> int:
    from eval.odometry import evaluate, format_table, summarise
    from flightlog.errors import MissingStreamError
    from flightlog.storage import load_flight

    per_flight = {}
    failed: list[str] = []
    for r in args.results:
        try:
            per_flight[str(r)] = evaluate(load_flight(r))
        except MissingStreamError as exc:
            if len(args.results) == 1:
                raise MissingStreamError(f"{r}: {exc}") from None
            failed.append(f"{r}: {exc}")
            print(f"aio eval: skipped {r}: {exc}", file=sys.stderr)
    if not per_flight:
        raise MissingStreamError("; ".join(failed))
    summary = summarise(per_flight)
    if args.json:
        print(json.dumps({"flights": per_flight, "summary": summary}, indent=2))
    else:
        print(format_table(summary))
    return 0


def add_report_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "report",
        help="HTML and Markdown report with the paper's figures for 'aio run' results",
        description="Writes DIR/index.html (self-contained: PNG figures embedded) and DIR/report.md (PNG "
        "files beside it): network predictions vs truth, velocity error of the network alone vs fused, "
        "position vs truth per axis, bias estimates vs truth, the trajectory in two halves, and the "
        "baseline table; and DIR/<result>.rrd, the rerun recording of each result (estimate vs truth), "
        "linked from both pages. A result of a real log (no 'estimate': the parts the log supports) gets "
        "its reference and provenance, one line per part that ran with its error against the reference "
        "(attitude RMSE beside the log's onboard estimate, dead-reckoning drift, height RMSE), one line "
        "per part skipped with the reason, and the figures of what ran; every section ends with the "
        "capability map of 'aio info --capabilities'.",
    )
    p.add_argument("results", metavar="RESULT", nargs="+", help="result files written by 'aio run'")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument(
        "--no-rerun", action="store_true", help="do not write the rerun recording (.rrd) of each result"
    )
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from eval.report import write_report

    rrds: list[Path] = []
    html_path, md_path = write_report(args.results, args.out, rerun=not args.no_rerun, recordings=rrds)
    print(f"wrote {html_path}\nwrote {md_path}")
    for rrd in rrds:
        print(f"wrote {rrd}  (open with: rerun {rrd})")
    return 0
