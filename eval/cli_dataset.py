"""``aio dataset make --from DIR --out DATASET``: a dataset of real flights from a folder of logs.

The library is :func:`flightlog.real_dataset.dataset_from_logs` (every log a reader knows, one
flight each, split by whole flight deterministically). Registered in :data:`eval.cli.SUBCOMMANDS`
by :func:`add_dataset_parser`.
"""

from __future__ import annotations

import argparse


def add_dataset_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "dataset",
        help="build a dataset (manifest, splits by flight) from a folder of real logs",
        description="Dataset tools. 'aio dataset make --from DIR --out DATASET' reads every log under DIR "
        "that the readers know (converted HDF5 flights, DIDO, ULog, ulog2csv exports, Neural-Fly and "
        "Crazyflie CSV), writes each as a flight of a new dataset and splits them by whole flight, "
        "deterministically; 'aio train DATASET' then trains on it (targets from the logs' mocap).",
    )
    sub = p.add_subparsers(dest="dataset_command", metavar="ACTION", required=True)
    m = sub.add_parser("make", help="convert a folder of logs into a dataset with a manifest")
    m.add_argument(
        "--from", dest="src", metavar="DIR", required=True, help="folder of logs (searched recursively)"
    )
    m.add_argument("--out", metavar="DATASET", required=True, help="dataset folder to create")
    m.add_argument(
        "--splits",
        metavar="TR,VA,TE",
        default="0.5,0.25,0.25",
        help="fractions of the flights for train, val, test (default 0.5,0.25,0.25)",
    )
    m.add_argument("--seed", metavar="K", type=int, default=0, help="seed of the split (default 0)")
    m.add_argument("--skip-bad", action="store_true", help="leave out logs that fail to read (reported)")
    m.add_argument(
        "--require",
        metavar="S.F,...",
        default="",
        help="keep only flights with these streams or fields (e.g. esc.command,mocap.position)",
    )
    m.set_defaults(func=cmd_dataset_make, _parser=m)


def cmd_dataset_make(args: argparse.Namespace) -> int:
    from flightlog.real_dataset import dataset_from_logs

    try:
        fractions = [float(x) for x in args.splits.split(",")]
    except ValueError:
        args._parser.error(f"--splits: {args.splits!r} is not three numbers")
    if len(fractions) != 3:
        args._parser.error(f"--splits: need three fractions (train, val, test), got {len(fractions)}")
    require = [r.strip() for r in args.require.split(",") if r.strip()]
    ds = dataset_from_logs(
        args.src, args.out, fractions, args.seed, args.skip_bad, log=print, require=require
    )
    splits = ", ".join(f"{k} {len(v)}" for k, v in sorted(ds.splits.items()))
    minutes = sum(e["duration_s"] for e in ds.entries) / 60.0
    manifest = ds.root / "manifest.json"
    print(f"wrote {args.out}: {len(ds)} flights ({splits}), {minutes:.1f} min, manifest {manifest}")
    return 0
