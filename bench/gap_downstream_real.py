"""The downstream half of the gap's shrink on real logs (issue 17 item 6): Neural-Fly's wind.

One command, ``python bench/gap_downstream_real.py [--out DIR]``:

1. **diagnose** (what ``aio gap`` runs, as :mod:`bench.gap_real` does): reference the ``nowind``
   flights, fit split the ``35wind`` flights (4.2 m/s), held out the ``70wind`` ones (8.5 m/s).
   The logs declare their fan speeds, so the claimed ``wind`` is a direction and a drag gain
   (:mod:`eval.gap.candidates.wind`), each flight at its own speed.
2. **simulate** the ``neural-fly`` preset on the ``figure8_yz`` plan (the logs' vertical figure-8
   and heading +90 deg, :func:`sim.dataset.make_plan`; ``aio generate``, same seeds and plans for
   every set), first made to calibrate as the logs do (:func:`eval.gap.transfer.match_preset`: the
   diagnosis's nominal model, ``k_T`` and the linear drag ``d`` per body axis, fitted on the nowind
   flights; the preset's motor KV and linear drag terms corrected until its own flights give the
   same figures); then (a) that nominal simulator; (b) with the claim as fitted, at the held-out
   flights' declared 8.5 m/s (the claim's :meth:`Candidate.sim_config`: the wind along the fitted
   direction, the drag times the fitted gain); (c) the same wind with the nominal drag (gain 1),
   to see what the fitted gain adds.
3. **train** the acceleration network on each (``aio train --nets acceleration --features
   motors=command,attitude=mocap,anemometer=none,battery=none``: the inputs the Neural-Fly logs
   carry), ``--seeds`` training seeds each, one thread.
4. **evaluate** each on the real ``70wind`` flights: the RMSE per NED axis of the network's
   inertial acceleration against the log's (``mocap.velocity`` differentiated, the features'
   target), every clock step of every flight; nothing of the real flights is trained on.

Prints the table (mean and spread over the training seeds, and the RMSE of predicting zero
acceleration, the floor a network must beat) and writes ``DIR/downstream.json``. Not a speed
benchmark. The real logs are read from ``$AIO_REAL_DATA`` or ``../shared/data/real``.

Measured with the defaults (16 flights of 60 s per set, 60 epochs, seeds 0-2, 6 min 18 s): the
claim on the fit split is the wind (-0.61, -4.16) m/s at 4.2 m/s, drag gain 1.11; the preset match
goes from k_T 5.72, d (0.05, 0.05, -0.34) 1/s as written to 8.88, (0.235, 0.235, 0.175) against the
logs' 8.96, (0.235, 0.235, 0.170) (KV 670 -> 897 rpm/V; linear drag 0.49, 0.49, 1.07 N per m/s).
RMSE (m/s^2, mean over x, y, z, +- the spread over the training seeds) on the real 70wind flights:
nominal 1.317 +- 0.096, with the claim 0.765 +- 0.022 (ratio 0.58; x 0.224, y 0.776, z 1.295), the
wind with the nominal drag 0.844 +- 0.029, predicting zero 0.949 (x 0.198, y 0.870, z 1.779). The
nominal pretraining on the real nowind flights, where there is no wind to miss: 0.506 +- 0.028
against zero's 0.928: the networks transfer once the preset calibrates as the logs do. What is left
in z: at 8.5 m/s the log's own residual force ``fa`` has a body-z mean of +2.4 to +3.0 N (down,
about 1 m/s^2), which a horizontal wind does not give (the rotor model's translational lift even
raises the thrust).

Before the preset match (the KV scaled for ``k_T`` alone; the preset's drag 0.05 1/s against the
logs' 0.235) and before the calibration's symmetric drag (``linear_drag_y`` at 0, so a north wind
cost nothing and the fitted direction was 40 deg off, gain 1.72), every pretraining was worse than
predicting zero (nominal 1.286, with the claim 1.144 +- 0.231).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.real_learning_curve import pretrained_on_real  # noqa: E402

SUBSTITUTES = {"motors": "command", "attitude": "mocap", "anemometer": "none", "battery": "none"}
HELD_OUT_SPEED = 8.5  # m/s, the 70wind flights' declared fan speed (flightlog.neuralfly.WIND_TAGS)
PLAN = "figure8_yz"  # the logs' figure-8: vertical (y-z plane), heading +90 deg


def real_root() -> Path:
    return Path(os.environ.get("AIO_REAL_DATA", Path(__file__).resolve().parents[2] / "shared/data/real"))


def diagnose_neuralfly(root: Path):
    from eval.gap.diagnose import diagnose, read_paths

    refs, _ = read_paths(sorted(root.glob("*_nowind.csv")), "--reference")
    diag, _ = read_paths(sorted(root.glob("*_35wind.csv")) + sorted(root.glob("*_70wind.csv")))
    return diagnose(
        [], [], "neural-fly", flights=(diag, refs), heldout=["_70wind"], n_boot=10, attribution_boot=10
    )


def real_dataset(root: Path, out: Path, tag: str) -> Path:
    """The real ``*_{tag}.csv`` flights as a dataset (links to the logs, in ``out`` only)."""
    from flightlog.real_dataset import dataset_from_logs

    links = out / f"real-{tag}"
    links.mkdir(exist_ok=True)
    for p in sorted(root.glob(f"*_{tag}.csv")):
        if not (links / p.name).exists():
            (links / p.name).symlink_to(p.resolve())
    ds = out / f"real-{tag}-ds"
    if not (ds / "manifest.json").exists():
        dataset_from_logs(links, ds, (0.34, 0.33, 0.33), seed=0)
    return ds


def held_out_theta(claim) -> dict[str, float]:
    """The claimed wind at the held-out flights' declared speed (the direction as fitted)."""
    n, e = float(claim.params["wind_n"]), float(claim.params["wind_e"])
    k = HELD_OUT_SPEED / float(np.hypot(n, e))
    return {"wind_n": n * k, "wind_e": e * k, "drag_gain": float(claim.params.get("drag_gain", 1.0))}


def generate(out: Path, fragment: dict | None, flights: int, duration: float, seed: int) -> Path:
    from eval.cli import main as aio
    from flightlog.storage import write_bytes_atomic

    if (out / "manifest.json").exists():
        return out
    args = ["generate", "--out", str(out), "--vehicle", "neural-fly", "--plan", PLAN]
    args += ["--flights", str(flights), "--duration", str(duration), "--seed", str(seed), "--no-progress"]
    if fragment:
        cfg = out.parent / f"{out.name}.json"
        write_bytes_atomic(cfg, json.dumps(fragment).encode())
        args += ["--config", str(cfg)]
    rc = aio(args)
    if rc:
        raise SystemExit(rc)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/gap_downstream_real"))
    ap.add_argument("--flights", type=int, default=16, help="simulated flights per set (default 16)")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--seeds", default="0,1,2", help="training seeds (default 0,1,2)")
    ap.add_argument("--sim-seed", type=int, default=7)
    a = ap.parse_args(argv)

    from estimators.train import TrainConfig, train

    t0 = time.perf_counter()
    root = real_root() / "neural-fly"
    if not root.is_dir():
        print(f"gap_downstream_real: no Neural-Fly folder at {root} (set AIO_REAL_DATA)", file=sys.stderr)
        return 2
    out = a.out
    out.mkdir(parents=True, exist_ok=True)
    d = diagnose_neuralfly(root)
    claims = [c for c in d.attribution.claims if c.effect == "wind"] if d.attribution else []
    if not claims:
        print("gap_downstream_real: no wind claimed on the Neural-Fly flights; nothing to retrain")
        return 1
    claim = claims[0]
    theta = held_out_theta(claim)
    print(
        f"claimed wind (fit split, 4.2 m/s): wind_n {claim.params['wind_n']:.2f}, wind_e "
        f"{claim.params['wind_e']:.2f} m/s, drag gain {claim.params['drag_gain']:.2f}; "
        f"simulated at {HELD_OUT_SPEED} m/s: {theta}"
    )
    real = real_dataset(root, out, "70wind")

    # the preset made to calibrate as the logs do (module docstring, step 2)
    from eval.gap.transfer import figures_of_calibration, match_preset, with_claim

    target = figures_of_calibration(d.calibration)
    match = match_preset(target, "neural-fly", PLAN, duration=a.duration, seed=a.sim_seed + 100, log=print)
    base = match.fragment

    def with_wind(gain: float) -> dict:
        # the fitted direction at the held-out speed; the gain scales the matched linear drag too
        frag, spec = with_claim(base, "neural-fly", "wind", {**theta, "drag_gain": gain}, None)
        return {**frag, "effects": spec}

    sets = {
        "nominal (no wind)": base,
        "with the claim (fitted gain)": with_wind(float(theta["drag_gain"])),
        "wind, nominal drag (gain 1)": with_wind(1.0),
    }
    seeds = [int(s) for s in a.seeds.split(",")]
    nowind = real_dataset(root, out, "nowind")
    rows: dict[str, list[list[float]]] = {}
    calm: list[list[float]] = []
    for i, (name, frag) in enumerate(sets.items()):
        sim = generate(out / f"sim-{i}", frag, a.flights, a.duration, a.sim_seed)
        rows[name] = []
        for sd in seeds:
            models = out / f"models-{i}-s{sd}"
            if not (models / "metrics.json").exists():
                cfg = TrainConfig(
                    nets=("acceleration",), features=dict(SUBSTITUTES), epochs=a.epochs, seed=sd, threads=1
                )
                train(sim, models, cfg, lambda m: None, False)
            rows[name].append(pretrained_on_real(models, real, None))
            print(f"  {name}, training seed {sd}: RMSE x/y/z {np.round(rows[name][-1], 3).tolist()} m/s^2")
            if i == 0:
                calm.append(pretrained_on_real(models, nowind, None))

    print(f"\nacceleration network on the real 70wind flights (8.5 m/s), RMSE m/s^2, {len(seeds)} seeds")
    print(f"  {'pretrained on':32s} {'x':>14s} {'y':>14s} {'z':>14s} {'mean':>14s}")
    summary = {}
    for name, r in rows.items():
        r = np.array(r)
        mean_xyz = r.mean(axis=1)
        cells = [f"{r[:, j].mean():.3f} +- {r[:, j].std():.3f}" for j in range(3)]
        cells.append(f"{mean_xyz.mean():.3f} +- {mean_xyz.std():.3f}")
        print(f"  {name:32s} " + " ".join(f"{c:>14s}" for c in cells))
        summary[name] = {"rmse_xyz": r.tolist(), "mean": float(mean_xyz.mean()), "std": float(mean_xyz.std())}
    z = pretrained_on_real(out / f"models-0-s{seeds[0]}", real, None, zero=True)
    cells = " ".join(f"{v:>14.3f}" for v in z)
    print(f"  {'(predicting zero acceleration)':32s} {cells} {np.mean(z):>14.3f}")
    summary["zero"] = {"rmse_xyz": z, "mean": float(np.mean(z))}
    c = np.array(calm)
    zc = pretrained_on_real(out / f"models-0-s{seeds[0]}", nowind, None, zero=True)
    print(
        f"  the nominal pretraining on the real nowind flights (no wind to miss): RMSE x/y/z "
        f"{np.round(c.mean(axis=0), 3).tolist()} (mean {c.mean():.3f} +- {c.mean(axis=1).std():.3f}), "
        f"predicting zero {np.round(zc, 3).tolist()} (mean {np.mean(zc):.3f})"
    )
    summary["nominal on nowind"] = {"rmse_xyz": c.tolist(), "mean": float(c.mean()), "zero": zc}
    base = summary["nominal (no wind)"]["mean"]
    for name in [n for n in summary if n in sets and n != "nominal (no wind)"]:
        print(f"  ratio {name} / nominal: {summary[name]['mean'] / base:.3f}")
    result = {
        "claim": {"params": dict(claim.params), "heldout_explained": claim.heldout_explained},
        "simulated_theta": theta,
        "preset_match": {"target": match.target, "reached": match.reached, "history": match.history},
        "sets": summary,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    from flightlog.storage import write_bytes_atomic

    write_bytes_atomic(out / "downstream.json", (json.dumps(result, indent=2) + "\n").encode())
    print(f"({result['seconds']:.0f} s; {out / 'downstream.json'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
