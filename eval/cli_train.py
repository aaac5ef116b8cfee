"""``aio train``: train the estimators' networks on a dataset (the library is :mod:`estimators.train`).

Real logs: ``--features NAME=CHOICE,...`` picks the substitutes of
:data:`estimators.features.SUBSTITUTES` (saved in each model's feature definition), ``--init MODELS``
fine-tunes from a model folder (same definition and architecture, else one error, exit 2) and
``--train-fraction F`` trains on the first fraction of each train flight. For DIDO::

    aio dataset make --from ../shared/data/real/dido --out dido-ds --splits 0.6,0.15,0.25
    aio train dido-ds --out dido-models --nets acceleration \
        --features motors=rpm,attitude=mocap,anemometer=none,battery=none

Several seeds (:mod:`eval.train_seeds`): ``aio train DATASET --out MODELS --seeds 0,1,2
[--workers W] [--backend ray [--address ADDR]]`` trains each seed as a job into ``MODELS/seed_<k>/``
and writes ``MODELS/seeds.json`` with the spread of every figure across the seeds.

``aio predict``: add the networks' ``network`` stream to a flight file (:class:`estimators.Estimator`).
Registered in :data:`eval.cli.SUBCOMMANDS` by :func:`add_train_parser` and :func:`add_predict_parser`.
"""

from __future__ import annotations

import argparse

from .cli_backend import add_backend_arguments


def add_train_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the velocity, acceleration and status networks on a dataset",
        description="Train the paper's three networks on the train/val splits of a dataset (features cached "
        "beside it), write them to a model folder with metrics.json (test split, beside the baselines) and "
        "loss_curves.png, and print the figures.",
    )
    p.add_argument("dataset", metavar="DATASET", help="dataset folder (manifest.json)")
    p.add_argument("--out", metavar="MODELS", required=True, help="model folder to write")
    p.add_argument(
        "--nets",
        metavar="LIST",
        default="velocity,acceleration,status",
        help="comma-separated networks (default velocity,acceleration,status)",
    )
    p.add_argument(
        "--epochs", metavar="N", type=int, default=60, help="maximum epochs per network (default 60)"
    )
    p.add_argument("--seed", metavar="K", type=int, default=None, help="seed (default 0)")
    p.add_argument(
        "--seeds",
        metavar="LIST",
        default=None,
        help="train the same configuration once per seed (e.g. 0,1,2 or 0-4), each a job, into "
        "MODELS/seed_<k>/, then write MODELS/seeds.json and print the spread across the seeds; "
        "a re-run trains only the seeds whose folder is not complete",
    )
    p.add_argument(
        "--workers",
        metavar="W",
        type=int,
        default=1,
        help="with --seeds: seeds trained at once (local processes, or the CPUs of a local Ray "
        "instance; default 1: one after another in this process)",
    )
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="torch device (default cpu)")
    p.add_argument(
        "--stride",
        metavar="S",
        type=float,
        default=0.1,
        help="seconds between training windows (default 0.1)",
    )
    p.add_argument(
        "--patience", metavar="N", type=int, default=12, help="early-stopping patience, epochs (default 12)"
    )
    p.add_argument(
        "--threads",
        metavar="N",
        type=int,
        default=None,
        help="torch and BLAS threads (per seed with --seeds; default: every core, or 1 per seed "
        "when several seeds train at once); the weights' last bits depend on it, so compare runs or "
        "backends at the same --threads",
    )
    p.add_argument(
        "--no-cache", action="store_true", help="recompute the features instead of using the cache"
    )
    p.add_argument(
        "--features",
        metavar="NAME=CHOICE,...",
        action="append",
        default=None,
        help="substitutes for inputs a real log lacks, saved in the model's feature definition: "
        "motors=command|rpm|pwm, attitude=attitude|mocap|truth, anemometer=yes|none, "
        "battery=yes|none|VOLTS:AMPERES (declared constants), baro=yes|none, imu=yes|none; e.g. DIDO: "
        "motors=rpm,attitude=mocap,anemometer=none,battery=none (may be repeated)",
    )
    p.add_argument(
        "--init",
        metavar="MODELS",
        default=None,
        help="fine-tune: start every network from the same network in this model folder (its feature "
        "definition, architecture and normalisers are kept; --features must agree with it)",
    )
    p.add_argument(
        "--train-fraction",
        metavar="F",
        type=float,
        default=1.0,
        help="use only the first fraction F of every train flight (learning curves; default 1)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_backend_arguments(p, "seeds (--seeds)")
    p.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    from estimators.features import parse_substitutes
    from estimators.train import TrainConfig, train
    from flightlog.errors import ValidationError

    if args.seeds is not None and args.seed is not None:
        raise ValidationError("give --seed K (one model) or --seeds LIST (one model per seed), not both")
    if args.seeds is None and (args.backend != "local" or args.address is not None or args.workers != 1):
        raise ValidationError(
            "--backend, --address and --workers run several seeds as jobs: they need --seeds LIST"
        )
    nets = tuple(n.strip() for n in args.nets.split(",") if n.strip())
    cfg = TrainConfig(
        nets=nets,
        epochs=args.epochs,
        seed=0 if args.seed is None else args.seed,
        device=args.device,
        stride_s=args.stride,
        patience=args.patience,
        cache=not args.no_cache,
        threads=args.threads,
        features=parse_substitutes(args.features),
        init=args.init,
        train_fraction=args.train_fraction,
    )
    if args.seeds is not None:
        from .train_seeds import parse_seeds, train_seeds

        seeds = parse_seeds(args.seeds)
        train_seeds(
            args.dataset,
            args.out,
            cfg,
            seeds,
            backend=args.backend,
            workers=args.workers,
            address=args.address,
            log=print,
            progress=not args.no_progress,
        )
        return 0
    from .train_seeds import blas_threads

    with blas_threads(args.threads):  # --threads: numpy's and scipy's BLAS threads too
        train(args.dataset, args.out, cfg, log=print, progress=not args.no_progress)
    return 0


def add_predict_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "predict",
        help="run the trained networks on a flight and write it with the 'network' stream",
        description="Windowed inference of the networks of a model folder (default: the models shipped "
        "with the package) on one flight; writes the flight with the stream 'network' (velocity_body m/s "
        "FRD, acceleration m/s^2 NED, on_ground_probability).",
    )
    p.add_argument("flight", metavar="FLIGHT", help="flight file (HDF5 flight or a log the readers know)")
    p.add_argument("--models", metavar="MODELS", default=None, help="model folder (default: shipped models)")
    p.add_argument("--out", metavar="OUT.h5", required=True, help="flight file to write")
    p.set_defaults(func=cmd_predict)


def cmd_predict(args: argparse.Namespace) -> int:
    from pathlib import Path

    from estimators import Estimator
    from flightlog.readers import read_flight
    from flightlog.storage import save_flight

    est = Estimator(args.models)  # a bad model folder fails before the flight is read
    if Path(args.out).resolve() == Path(args.flight).resolve():
        from flightlog.errors import FlightLogError

        raise FlightLogError(f"{args.out}: the output would overwrite the input flight")
    flight = est.predict(read_flight(args.flight))
    save_flight(flight, args.out)
    s = flight["network"]
    print(
        f"wrote {args.out}: stream 'network' ({', '.join(s.fields)}), {len(s)} samples at {s.rate_hz:.0f} Hz"
    )
    return 0
