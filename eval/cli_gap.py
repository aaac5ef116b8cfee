"""``aio gap``: the sim-to-real gap diagnosis (issue 17), a thin command over :mod:`eval.gap`.

``aio gap --real PATH... [--reference PATH...] --vehicle NAME --out DIR`` runs
:func:`eval.gap.diagnose.diagnose` and writes :func:`eval.gap.report.write_report`'s
``DIR/report.html``, ``DIR/report.md`` and ``DIR/summary.json`` (keys ``calibration,
localisation, attribution, unexplained, shrink``), with a progress bar over the stages.

``aio gap selftest --out DIR [--seed K] [--flights N]`` runs :func:`eval.gap.selftest.run_selftest`:
pseudo-real flights with one candidate effect withheld, controls and an outside phenomenon;
prints the cases, the confusion matrix and the figures, writes ``DIR/summary.json`` and
``DIR/confusion.png``.
"""

from __future__ import annotations

import argparse
import sys
import time

from flightlog.errors import ValidationError


# ------------------------------------------------------------------------------ aio gap selftest
def add_selftest_parser(gap_subparsers: argparse._SubParsersAction) -> None:
    """Register ``aio gap selftest`` under the ``aio gap`` parser's sub-commands."""
    p = gap_subparsers.add_parser(
        "selftest",
        help="check the diagnosis on simulated flights with one candidate effect withheld",
        description="Simulate pseudo-real flights with each candidate effect withheld (random "
        "strength and rotor from --seed), control flights with nothing withheld and flights with a "
        "phenomenon outside the candidate library; diagnose each case against nominal reference "
        "flights and report the top-1 attribution, the parameter error, the held-out shrink, the "
        "false claims on the controls and whether the outside phenomenon is reported unexplained. "
        "Writes DIR/summary.json and DIR/confusion.png; flights are cached in DIR/flights, so a "
        "re-run resumes.",
    )
    p.add_argument("--out", metavar="DIR", help="output folder (required)")
    p.add_argument(
        "--seed", metavar="K", default="0", help="seed of the strengths, rotors and flights (default 0)"
    )
    p.add_argument(
        "--flights",
        metavar="N",
        default="1",
        help="fit flights and held-out flights per case, each (default 1)",
    )
    p.add_argument(
        "--reference",
        metavar="R",
        default=None,
        help="nominal reference flights (default: the larger of 2 and --flights)",
    )
    p.add_argument(
        "--duration", metavar="S", default="15", help="seconds of pilot plan per flight (default 15)"
    )
    p.add_argument("--vehicle", default="paper", help="vehicle preset (default paper)")
    p.add_argument(
        "--candidates",
        metavar="A,B",
        default=None,
        help="candidates to withhold (default: every candidate of eval.gap.candidates)",
    )
    p.add_argument("--controls", metavar="N", default="2", help="control cases, nothing withheld (default 2)")
    p.add_argument(
        "--outside",
        metavar="A,B",
        default="dryden_turbulence",
        help="phenomena outside the candidate library (default dryden_turbulence; '' for none)",
    )
    p.add_argument("--workers", metavar="N", default="2", help="processes flying and diagnosing (default 2)")
    p.add_argument(
        "--boot", metavar="N", default="10", help="bootstrap resamples of the attribution (default 10)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    from .cli_backend import add_backend_arguments

    add_backend_arguments(p, "flights and the cases' diagnoses")
    p.set_defaults(func=selftest_command)


def _int(value: str | None, option: str) -> int | None:
    if value is None:
        return None
    try:
        return int(value)
    except (TypeError, ValueError):
        raise ValidationError(f"{option} must be an integer, got {value!r}") from None


def _float(value: str, option: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"{option} must be a number, got {value!r}") from None


def _names(value: str | None) -> tuple[str, ...] | None:
    if value is None:
        return None
    return tuple(x.strip() for x in value.split(",") if x.strip())


def selftest_command(args: argparse.Namespace) -> int:
    """``aio gap selftest`` (module docstring); bad arguments raise a one-line ValidationError."""
    from eval.gap.selftest import SelftestConfig, format_report, run_selftest

    if not args.out:
        raise ValidationError("aio gap selftest: --out DIR is required")
    cfg = SelftestConfig(
        seed=_int(args.seed, "--seed"),
        flights=_int(args.flights, "--flights"),
        reference=_int(args.reference, "--reference"),
        duration=_float(args.duration, "--duration"),
        vehicle=args.vehicle,
        candidates=_names(args.candidates),
        controls=_int(args.controls, "--controls"),
        outside=_names(args.outside) or (),
        workers=_int(args.workers, "--workers"),
        n_boot=_int(args.boot, "--boot"),
        backend=args.backend,
        address=args.address,
    )
    from sim.vehicle import vehicle_presets

    if cfg.vehicle not in vehicle_presets():
        raise ValidationError(
            f"--vehicle: unknown preset {cfg.vehicle!r} (known: {', '.join(vehicle_presets())})"
        )
    t0 = time.time()
    summary = run_selftest(
        args.out, cfg, progress=not args.no_progress, log=lambda m: print(m, file=sys.stderr)
    )
    print(format_report(summary))
    print(f"wrote {args.out}/summary.json and {args.out}/confusion.png ({time.time() - t0:.0f} s)")
    return 0


# ------------------------------------------------------------------------------ aio gap
GAP_DESCRIPTION = (
    "Diagnose the sim-to-real gap of real flights: calibrate the nominal model of --vehicle (on the "
    "--reference flights, known nominal; else on a fit split of the diagnosed flights) with its "
    "uncertainty, replay it along every flight, localise the residual per channel x phase x regime "
    "x band, attribute it to the candidate effects (fitted on the fit split, scored on the held-out "
    "flights), and measure the shrink of the held-out residual. A PATH is a log of any format "
    "'aio info' reads or a folder of them. Writes DIR/report.html, DIR/report.md (figures beside "
    "them) and DIR/summary.json. 'aio gap selftest --help': the check on simulated flights."
)


def add_gap_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``aio gap --real PATH... [--reference PATH...] --vehicle NAME --out DIR`` (issue 17
    item 8) with its sub-command ``selftest``."""
    p = subparsers.add_parser("gap", help="sim-to-real gap diagnosis (issue 17)", description=GAP_DESCRIPTION)
    p.add_argument(
        "--real", nargs="+", metavar="PATH", help="the diagnosed flights (logs or folders of logs)"
    )
    p.add_argument("--reference", nargs="+", metavar="PATH", default=[], help="flights known to be nominal")
    p.add_argument("--vehicle", metavar="NAME", help="vehicle preset name or vehicle TOML file")
    p.add_argument("--out", metavar="DIR", help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstraps (default 0)")
    p.add_argument("--boot", type=int, default=100, help="bootstrap resamples, calibration and attribution")
    p.add_argument(
        "--candidates",
        metavar="A,B",
        dest="gap_candidates",
        default=None,
        help="candidate effects the attribution may name (default: every one of eval.gap.candidates)",
    )
    p.add_argument(
        "--sim-config",
        metavar="PLAN",
        default=None,
        help="also write DIR/sim_config.json for aio generate --config: the preset matched to the "
        "calibration on PLAN (its motor KV and linear drag) and the claimed effects switched on "
        "(about 15 s more; needs motor logs and a preset name)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    sub = p.add_subparsers(dest="gap_command", metavar="SUBCOMMAND")
    add_selftest_parser(sub)
    p.set_defaults(func=gap_command)


def claim_text(c: dict) -> str:
    """One claim of ``summary.json`` in a line: effect, rotor, and the share of the held-out
    residual it explains (``heldout_explained`` is null when no flight was held out)."""
    ho = c.get("heldout_explained")
    share = f"{ho:.0%} of the held-out residual" if ho is not None else "no flight held out"
    return c["effect"] + (f" on {c['rotor']}" if c.get("rotor") else "") + f" ({share})"


def gap_command(args: argparse.Namespace) -> int:
    """``aio gap --real ... --vehicle ... --out ...``: every input is read and checked, and the
    whole diagnosis computed and rendered, before anything is written; bad input raises one
    :class:`~flightlog.errors.FlightLogError` line (the CLI prints it and exits 2)."""
    from pathlib import Path

    from tqdm import tqdm

    from eval.gap.diagnose import STAGES, check_vehicle, diagnose, read_paths
    from eval.gap.report import write_report

    given = (("--real", args.real), ("--vehicle", args.vehicle), ("--out", args.out))
    missing = [o for o, v in given if not v]
    if missing:
        raise ValidationError(
            f"aio gap: {', '.join(missing)} required (aio gap --real PATH... [--reference PATH...] "
            "--vehicle NAME --out DIR; or aio gap selftest)"
        )
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValidationError(f"{out}: --out must be a folder, it is a file")
    if args.boot < 0:
        raise ValidationError(f"--boot must be >= 0, got {args.boot}")
    if args.sim_config is not None:
        from sim.dataset import PLANS

        if args.sim_config not in PLANS:
            raise ValidationError(
                f"--sim-config: unknown plan {args.sim_config!r} (plans: {', '.join(PLANS)})"
            )
    t0 = time.time()
    # every input read and checked before the progress bar starts (a bad input: one error line)
    if args.gap_candidates is not None:
        from eval.gap.candidates import CANDIDATES

        unknown = [c for c in _names(args.gap_candidates) or () if c not in CANDIDATES]
        if unknown:
            raise ValidationError(
                f"--candidates: unknown candidate {', '.join(unknown)} (known: {', '.join(CANDIDATES)})"
            )
    vehicle = check_vehicle(args.vehicle)
    real, skipped_real = read_paths(args.real, "--real")
    refs, skipped_ref = read_paths(args.reference, "--reference") if args.reference else ([], [])
    bar = tqdm(total=len(STAGES), desc="aio gap", unit="stage", disable=args.no_progress, file=sys.stderr)

    def progress(stage: str) -> None:
        if bar.n < STAGES.index(stage):
            bar.update(STAGES.index(stage) - bar.n)
        bar.set_postfix_str(stage)

    try:
        diag = diagnose(
            args.real,
            args.reference,
            args.vehicle,
            n_boot=args.boot,
            attribution_boot=args.boot,
            seed=args.seed,
            progress=progress,
            flights=(real, refs),
            candidates=_names(args.gap_candidates),
            skipped_files=skipped_real + skipped_ref,
            vehicle_params=vehicle,
        )
        bar.update(len(STAGES) - bar.n)
    finally:
        bar.close()
    write_report(diag, out)
    s = diag.summary()
    claims = s["attribution"]
    named = ", ".join(claim_text(c) for c in claims)
    print(f"calibrated on {len(diag.calibration.fitted_on)} flight(s); split: {diag.split.note}")
    top = s["localisation"][:3]
    if top:
        cells = [f"{c['channel']} {c['phase']}/{c['regime']}/{c['band']} {c['score']:+.1f}" for c in top]
        print("top cells: " + "; ".join(cells))
    print(f"attribution: {named or 'nothing claimed'}; unexplained: {s['unexplained']}")
    sh = s["shrink"]
    if sh.get("ratio") is not None:
        print(f"shrink: {sh['before']:.3g} -> {sh['after']:.3g} (ratio {sh['ratio']:.3g})")
    for n in diag.notes:
        print(f"note: {n}")
    print(f"wrote {out}/report.html, report.md, summary.json ({time.time() - t0:.0f} s)")
    if args.sim_config is not None:
        return _write_sim_config(diag, args.sim_config, out)
    return 0


def _write_sim_config(diag, plan: str, out) -> int:
    """``--sim-config PLAN``: ``sim_config.json`` (for ``aio generate --config``) and
    ``sim_config_match.json`` (the match's figures), written whole or not at all."""
    import json

    from eval.gap.transfer import simulator_config
    from eval.json_safe import json_safe
    from flightlog.storage import write_bytes_atomic

    try:
        config, info = simulator_config(diag, plan)
    except ValueError as exc:
        print(f"aio: error: --sim-config: {exc} (the report is written)", file=sys.stderr)
        return 2
    write_bytes_atomic(out / "sim_config_match.json", (json.dumps(json_safe(info), indent=2) + "\n").encode())
    write_bytes_atomic(out / "sim_config.json", (json.dumps(config, indent=2) + "\n").encode())
    r, tg = info["reached"], info["target"]
    print(
        f"sim config: k_T {r['thrust_coefficient']:.3g} (logs {tg['thrust_coefficient']:.3g}), linear drag "
        f"{[round(x, 3) for x in r['linear_drag']]} (logs {[round(x, 3) for x in tg['linear_drag']]}) 1/s; "
        f"claims on: {', '.join(c['effect'] for c in info['claims']) or 'none'}"
        + "".join(f"; left out {c['effect']}: {c['why']}" for c in info["left_out"])
    )
    print(
        f"wrote {out}/sim_config.json: aio generate --config {out}/sim_config.json --vehicle {diag.vehicle} "
        f"--plan {plan} --out DIR"
    )
    return 0
