"""The paper's vehicle in simulation: a withheld anemometer effect (the near-floor ground flow)
found from a network's velocity error, diagnosed, and the network retrained with it (issue 17,
must-show and item 6's downstream shrink).

One command, ``python bench/gap_network.py [--out DIR]``:

1. **pseudo-real flights**: the paper's vehicle with the effect ``ground_flow`` on at a strength
   ``--strength`` (:mod:`eval.gap.candidates.ground_flow`: the outwash, fountain and stagnation-rise
   coefficients times the strength), saved as a real log would carry them (no truth stream);
2. **the simulator without it**: flights of the same vehicle and plan with ``-ground_flow``; the
   velocity network (:func:`estimators.train.train`, one torch thread) trained on them;
3. **localise**: the network run on the pseudo-real flights and on the simulator's own held-out
   flights; its velocity error (channels ``network_velocity_x/y/z``,
   :mod:`eval.gap.channels_network`) localised (:func:`eval.gap.localise.localise`, the simulator's
   flights as the reference) and its MAE per flight phase; then the same pseudo-real flights flown
   with the effect off (same seeds: the ground flow changes no force, so the same truth), whose
   paired difference is the network's response to the effect alone, per phase, and localised;
4. **diagnose**: :func:`eval.gap.diagnose.diagnose` (what ``aio gap`` runs) on the pseudo-real
   flights with every registered candidate and the nominal vehicle with its ground flow withheld
   (:func:`eval.gap.candidates.ground_flow.withheld_vehicle_toml`, the ``--vehicle`` file);
5. **downstream shrink**: the simulator's flights flown again with each claimed effect at its fitted
   parameters (the claims' ``sim_config``; same seeds and plans), the same network trained on them,
   and the velocity MAE on the diagnosis' held-out pseudo-real flights without and with the effect;
   both networks trained again with ``--seeds`` - 1 other training seeds, for the spread a
   retraining alone gives (the in-air MAE, where the effect is nil, shows it too).

The diagnosis is kept in ``DIR/diagnosis.json`` and reused by a later run (``--rediagnose`` runs it
again); flown datasets and trained networks in ``DIR`` are reused likewise.

Prints the tables, writes ``DIR/gap_network.png`` and ``DIR/gap_network.json``. Defaults sized
for a loaded 2-core machine (~15-20 min): 8 simulated flights and 6 pseudo-real ones of 45 s,
5 epochs, strength 3.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

NEAR_FLOOR = ("floor", "takeoff", "landing")
AIR = ("hover", "cruise")
NET_CHANNELS = ("network_velocity_x", "network_velocity_y", "network_velocity_z")


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def generate(out: Path, flights: int, duration: float, seed: int, fragment: dict, workers: int):
    from sim.dataset import GenerateConfig
    from sim.dataset import generate as gen

    cfg = GenerateConfig(
        flights=flights,
        duration=duration,
        seed=seed,
        plan="manual",
        effects=fragment.get("effects", ""),
        vehicle=json.loads(json.dumps(fragment.get("vehicle") or {})),
    )
    return gen(out, cfg, workers=workers, progress=False)


def pseudo_real_files(ds, folder: Path) -> list[Path]:
    """The dataset's flights as real logs carry them: no truth, a neutral metadata."""
    from flightlog import Flight, save_flight

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for fid in sorted(ds.ids()):
        p = folder / f"{fid}.h5"
        if not p.is_file():
            f = ds.load(fid, verify=False)
            f = f.without("truth")
            save_flight(Flight(f.streams, {"source": f"pseudo-real {fid}", "vehicle_preset": "paper"}), p)
        paths.append(p)
    return paths


def train_velocity(dataset: Path, out: Path, epochs: int, seed: int = 0):
    from estimators.train import TrainConfig, train

    if (out / "velocity").exists() or any(out.glob("*.pt")) or (out / "metrics.json").is_file():
        return out
    cfg = TrainConfig(nets=("velocity",), epochs=epochs, threads=1, patience=epochs, seed=seed)
    train(dataset, out, cfg, log=lambda m: None, progress=False)
    return out


def velocity_errors(flight, estimator):
    """The network's body-velocity error against the mocap on the network clock, and the phases."""
    from eval.gap.phases import segment_phases
    from eval.gap.replay import replay

    f = estimator.predict(flight)
    r = replay(f, None, channels=list(NET_CHANNELS))
    chs = [r.channels[c] for c in NET_CHANNELS]
    t = chs[0].t
    valid = np.all([c.valid for c in chs], axis=0)
    err = np.stack([c.residual for c in chs], 1)
    labels = segment_phases(f, t).labels
    return r, t, err, valid, labels


def mae_table(errs) -> dict[str, float]:
    """MAE (m/s, mean of |error| over samples and the three axes) over all, near-floor and
    in-air samples of the flights ``errs`` (list of (t, err, valid, labels))."""
    out = {}
    for name, phases in (("all", None), ("near_floor", NEAR_FLOOR), ("in_air", AIR)):
        tot, n = 0.0, 0
        for _t, e, v, lab in errs:
            m = v if phases is None else v & np.isin(lab, phases)
            tot += float(np.abs(e[m]).sum())
            n += int(m.sum()) * 3
        out[name] = tot / n if n else float("nan")
    for ph in NEAR_FLOOR + AIR:
        tot, n = 0.0, 0
        for _t, e, v, lab in errs:
            m = v & (lab == ph)
            tot += float(np.abs(e[m]).sum())
            n += int(m.sum()) * 3
        out[ph] = tot / n if n else float("nan")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="/tmp/gap_network")
    ap.add_argument("--sim-flights", type=int, default=8)
    ap.add_argument("--real-flights", type=int, default=6)
    ap.add_argument("--duration", type=float, default=45.0)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--strength", type=float, default=3.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--boot", type=int, default=10)
    ap.add_argument("--seeds", type=int, default=2, help="training seeds of each network (spread)")
    ap.add_argument(
        "--rediagnose", action="store_true", help="run the diagnosis even if DIR/diagnosis.json exists"
    )
    a = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)

    from estimators.inference import Estimator
    from eval.gap.candidates import CANDIDATES
    from eval.gap.candidates.ground_flow import withheld_vehicle_toml
    from eval.gap.diagnose import diagnose
    from eval.gap.localise import localise
    from flightlog.storage import write_bytes_atomic

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    seconds = {}
    cand = CANDIDATES["ground_flow"]
    real_fragment = cand.sim_config({"strength": a.strength}, None)

    log(f"pseudo-real: {a.real_flights} flights of {a.duration:g} s, ground_flow strength {a.strength:g}")
    t0 = time.perf_counter()
    ds_real = generate(out / "real_ds", a.real_flights, a.duration, 1000, real_fragment, a.workers)
    real_paths = pseudo_real_files(ds_real, out / "real")
    log(f"simulator without the effect: {a.sim_flights} flights (-ground_flow)")
    ds_off = generate(out / "sim_off", a.sim_flights, a.duration, 0, {"effects": "-ground_flow"}, a.workers)
    seconds["fly"] = time.perf_counter() - t0

    log(f"train the velocity network on the simulator without the effect ({a.epochs} epochs, 1 thread)")
    t0 = time.perf_counter()
    net_off = train_velocity(out / "sim_off", out / "net_off", a.epochs)
    seconds["train_off"] = time.perf_counter() - t0
    est_off = Estimator(net_off, threads=1)

    # (a) localise the network's velocity error
    log("run it on the pseudo-real flights and on the simulator's own val/test flights; localise")
    t0 = time.perf_counter()
    from flightlog import load_flight

    real_flights = {p.stem: load_flight(p) for p in real_paths}
    real_err = {k: velocity_errors(f, est_off) for k, f in real_flights.items()}
    ref_ids = sorted(ds_off.splits.get("val", []) + ds_off.splits.get("test", []))
    ref_err = {k: velocity_errors(ds_off.load(k, verify=False).without("truth"), est_off) for k in ref_ids}
    loc = localise(
        [v[0] for v in real_err.values()], [v[0] for v in ref_err.values()], channels=list(NET_CHANNELS)
    )
    seconds["localise"] = time.perf_counter() - t0
    top = loc.summary(top=8)
    print("\n(a) the network's velocity error localised (pseudo-real vs the simulator's own flights):")
    print(f"  {'channel':<20} {'phase':<9} {'regime':<22} {'band':<10} {'score':>7}")
    for c in top:
        print(f"  {c['channel']:<20} {c['phase']:<9} {c['regime']:<22} {c['band']:<10} {c['score']:>7.1f}")
    claimed = loc.claimed()
    by_phase: dict[str, int] = {}
    for c in claimed:
        by_phase[c.phase] = by_phase.get(c.phase, 0) + 1
    print(f"  cells above the threshold ({loc.threshold:g}) by phase: {by_phase}")
    mae_real_off_all = mae_table([v[1:] for v in real_err.values()])
    mae_ref = mae_table([v[1:] for v in ref_err.values()])
    print("  velocity MAE (m/s) of the network trained without the effect, per phase:")
    print(f"  {'':<28}" + "".join(f"{p:>10}" for p in NEAR_FLOOR + AIR))
    print(f"  {'simulator (its own domain)':<28}" + "".join(f"{mae_ref[p]:>10.3f}" for p in NEAR_FLOOR + AIR))
    print(
        f"  {'pseudo-real (ground flow)':<28}"
        + "".join(f"{mae_real_off_all[p]:>10.3f}" for p in NEAR_FLOOR + AIR)
    )
    # the same pseudo-real flights flown with the effect off (same seeds, same truth: the ground
    # flow changes no force): the paired difference is the network's response to the effect alone
    log("the same pseudo-real flights without the effect (paired: same seeds and truth)")
    ds_pair = generate(
        out / "real_off_ds", a.real_flights, a.duration, 1000, {"effects": "-ground_flow"}, a.workers
    )
    pair_err = {
        k: velocity_errors(ds_pair.load(k, verify=False).without("truth"), est_off) for k in real_flights
    }
    mae_pair = mae_table([v[1:] for v in pair_err.values()])
    print(f"  {'same flights, effect off':<28}" + "".join(f"{mae_pair[p]:>10.3f}" for p in NEAR_FLOOR + AIR))
    diff_rms = {}
    for ph in NEAR_FLOOR + AIR:
        tot, n = 0.0, 0
        for k in real_flights:
            _r1, t1, e1, v1, l1 = real_err[k]
            _r0, t0_, e0, v0, _l0 = pair_err[k]
            if len(t1) != len(t0_) or not np.allclose(t1, t0_):
                continue
            m = v1 & v0 & (l1 == ph)
            tot += float(((e1 - e0)[m] ** 2).sum())
            n += int(m.sum()) * 3
        diff_rms[ph] = float(np.sqrt(tot / n)) if n else float("nan")
    print(f"  {'rms change by the effect':<28}" + "".join(f"{diff_rms[p]:>10.3f}" for p in NEAR_FLOOR + AIR))
    loc_pair = localise(
        [v[0] for v in real_err.values()], [v[0] for v in pair_err.values()], channels=list(NET_CHANNELS)
    )
    pair_phase: dict[str, int] = {}
    for c in loc_pair.claimed():
        pair_phase[c.phase] = pair_phase.get(c.phase, 0) + 1
    print(f"  localised against the same flights without the effect: cells above threshold {pair_phase}")
    for c in loc_pair.summary(top=5):
        print(f"    {c['channel']:<20} {c['phase']:<9} {c['regime']:<22} {c['band']:<10} {c['score']:>7.1f}")

    # (b) diagnose (its record kept in DIR/diagnosis.json and reused unless --rediagnose)
    record_path = out / "diagnosis.json"
    if record_path.is_file() and not a.rediagnose:
        record = json.loads(record_path.read_text())
        log(f"diagnosis reused from {record_path} (--rediagnose to run it again)")
    else:
        log("diagnose (eval.gap.diagnose, every candidate; nominal: the paper vehicle, ground flow withheld)")
        t0 = time.perf_counter()
        toml = withheld_vehicle_toml(out / "paper_ground_flow_withheld.toml")
        # reference: the simulator's own flights without the effect (the nominal the network was
        # trained on), as a real log would carry them
        ref_paths = [p for p in pseudo_real_files(ds_off, out / "sim_off_logs") if p.stem in ref_ids]
        dg = diagnose(
            [str(p) for p in real_paths],
            [str(p) for p in ref_paths],
            str(toml),
            n_boot=a.boot,
            attribution_boot=a.boot,
            progress=lambda s: log(f"  gap: {s}"),
        )
        att = dg.attribution
        record = {
            "summary": dg.summary(),
            "claims": att.to_summary(extra=True) if att is not None else [],
            "tried": list(getattr(att, "tried", []) or []),
            "fit": [lf.name for lf in dg.split.fit],
            "heldout": [lf.name for lf in dg.split.heldout],
            "reference": [str(p) for p in ref_paths],
            "vehicle": str(toml),
            "seconds": time.perf_counter() - t0,
        }
        write_bytes_atomic(record_path, json.dumps(record, indent=1, default=str).encode())
    seconds["diagnose"] = float(record["seconds"])
    summary = record["summary"]
    print("\n(b) aio gap on the pseudo-real flights (reference: the simulator's val/test flights):")
    fit_names = [Path(n).stem for n in record["fit"]]
    print(f"  fit split {fit_names}, held out {[Path(n).stem for n in record['heldout']]}")
    for c in record["claims"]:
        print(
            f"  claimed {c['effect']}: params {c['params']} (5-95 % {c.get('param_ci')}), "
            f"held-out explained {c['heldout_explained']:.2f}, confidence {c['confidence']:.2f}, "
            f"decided by {c.get('decided_by')}, runner-up {c.get('runner_up')}"
        )
    if not record["claims"]:
        print("  nothing claimed")
    print(f"  unexplained: {summary['unexplained']}; shrink: {summary['shrink']}")
    for row in sorted(record["tried"], key=lambda r: -float(r.get("heldout_explained") or 0))[:6]:
        print(
            f"    tried {row.get('effect')}: "
            f"held-out explained {float(row.get('heldout_explained') or 0):.3f}, params {row.get('params')}"
        )

    # (c) downstream: retrain with the claimed effects at their fitted parameters
    claims = record["claims"]
    heldout = record["heldout"]
    held_keys = [k for k in real_flights if any(k in h or h in k for h in heldout)] or list(real_flights)
    result = {
        "strength_flown": a.strength,
        "localisation_top": top,
        "claimed_cells_by_phase": by_phase,
        "mae_reference_sim": mae_ref,
        "mae_same_flights_effect_off": mae_pair,
        "rms_change_by_effect": diff_rms,
        "paired_localisation_top": loc_pair.summary(top=8),
        "paired_claimed_cells_by_phase": pair_phase,
        "mae_pseudo_real_net_off_all_flights": mae_real_off_all,
        "summary": summary,
        "heldout": held_keys,
    }
    if claims:
        frag = {"effects": "", "vehicle": {}}
        effs = []
        for c in claims:
            sc = CANDIDATES[c["effect"]].sim_config(c["params"], c.get("rotor_index"))
            effs.append(sc.get("effects", ""))
            for k, v in (sc.get("vehicle") or {}).items():
                if isinstance(v, dict):
                    frag["vehicle"].setdefault(k, {}).update(v)
                else:
                    frag["vehicle"][k] = v
        frag["effects"] = ",".join(e for e in effs if e)
        log(f"retrain with the claims: {frag['effects']} {json.dumps(frag['vehicle'])[:160]}")
        t0 = time.perf_counter()
        name = "sim_with_" + "_".join(c["effect"] for c in claims)
        generate(out / name, a.sim_flights, a.duration, 0, frag, a.workers)
        net_on = train_velocity(out / name, out / ("net_" + name), a.epochs)
        est_on = Estimator(net_on, threads=1)
        seconds["retrain"] = time.perf_counter() - t0
        off = mae_table([real_err[k][1:] for k in held_keys])
        on_err = {k: velocity_errors(real_flights[k], est_on) for k in held_keys}
        on = mae_table([v[1:] for v in on_err.values()])
        result.update(
            {"mae_heldout_net_off": off, "mae_heldout_net_with_effect": on, "retrain_fragment": frag}
        )
        print("\n(c) velocity MAE (m/s) on the held-out pseudo-real flights:", ", ".join(held_keys))
        cols = ("all", "near_floor", "in_air") + NEAR_FLOOR
        print(f"  {'network pretrained':<34}" + "".join(f"{c:>11}" for c in cols))
        print(f"  {'without the effect':<34}" + "".join(f"{off[c]:>11.3f}" for c in cols))
        lab = "with " + "+".join(f"{c['effect']} {json.dumps(c['params'])}" for c in claims)
        print(f"  {lab[:34]:<34}" + "".join(f"{on[c]:>11.3f}" for c in cols))
        print("  ratio with/without" + " " * 16 + "".join(f"{on[c] / off[c]:>11.2f}" for c in cols))
        # the same two trainings with other training seeds: the spread a retraining alone gives
        reps = []
        for sd in range(1, a.seeds):
            t0 = time.perf_counter()
            n_off = train_velocity(out / "sim_off", out / f"net_off_seed{sd}", a.epochs, seed=sd)
            n_on = train_velocity(out / name, out / f"net_{name}_seed{sd}", a.epochs, seed=sd)
            e_off, e_on = Estimator(n_off, threads=1), Estimator(n_on, threads=1)
            o = mae_table([velocity_errors(real_flights[k], e_off)[1:] for k in held_keys])
            w_ = mae_table([velocity_errors(real_flights[k], e_on)[1:] for k in held_keys])
            seconds[f"retrain_seed{sd}"] = time.perf_counter() - t0
            reps.append({"seed": sd, "mae_heldout_net_off": o, "mae_heldout_net_with_effect": w_})
            print(f"  {f'without (training seed {sd})':<34}" + "".join(f"{o[c]:>11.3f}" for c in cols))
            print(f"  {f'with (training seed {sd})':<34}" + "".join(f"{w_[c]:>11.3f}" for c in cols))
            print(f"  {f'ratio (training seed {sd})':<34}" + "".join(f"{w_[c] / o[c]:>11.2f}" for c in cols))
        result["training_seed_replicates"] = reps
    else:
        print("\n(c) nothing claimed: no retraining")
    seconds["total"] = time.perf_counter() - t_start
    result["seconds"] = seconds
    print("\nseconds:", {k: round(v) for k, v in seconds.items()})

    # figure
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    k0 = held_keys[0]
    _r, t, e, v, labs = real_err[k0]
    colours = {
        "floor": "#dddddd",
        "takeoff": "#fdd49e",
        "landing": "#fc8d59",
        "hover": "white",
        "cruise": "#e0ecf4",
    }
    ax = axes[0]
    for ph, col in colours.items():
        m = labs == ph
        if m.any() and col != "white":
            ax.fill_between(
                t, 0, 1, where=m, color=col, alpha=0.7, transform=ax.get_xaxis_transform(), lw=0, label=ph
            )
    ax.plot(t, np.where(v, np.linalg.norm(e, axis=1), np.nan), lw=0.6, color="k", label="net trained without")
    if "mae_heldout_net_with_effect" in result:
        _r2, t2, e2, v2, _l2 = on_err[k0]
        ax.plot(
            t2, np.where(v2, np.linalg.norm(e2, axis=1), np.nan), lw=0.6, color="C3", label="net trained with"
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("|velocity error| (m/s)")
    ax.set_title(f"network velocity error, pseudo-real flight {k0}")
    ax.legend(fontsize=7, loc="upper right")
    ax = axes[1]
    phs = list(NEAR_FLOOR + AIR)
    x = np.arange(len(phs))
    held_off = mae_table([real_err[k][1:] for k in held_keys])
    bars = [
        ("simulator's own flights, net without", mae_ref),
        ("held-out pseudo-real, net without", held_off),
    ]
    if "mae_heldout_net_with_effect" in result:
        bars.append(("held-out pseudo-real, net with", result["mae_heldout_net_with_effect"]))
    w = 0.8 / len(bars)
    for i, (lab, vals) in enumerate(bars):
        ax.bar(x + (i - (len(bars) - 1) / 2) * w, [vals[p] for p in phs], w, label=lab)
    ax.set_xticks(x, phs)
    ax.set_ylabel("velocity MAE (m/s)")
    ax.set_title("velocity MAE per phase")
    ax.legend(fontsize=8)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    write_bytes_atomic(out / "gap_network.png", buf.getvalue())
    write_bytes_atomic(out / "gap_network.json", json.dumps(result, indent=1, default=str).encode())
    log(f"wrote {out / 'gap_network.png'} and {out / 'gap_network.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
