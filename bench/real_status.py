r"""Flight-status identification on the real Crazyflie and NeuroMHE logs: accuracy and take-off /
touchdown delay (issue 16, "must show").

Run ``python bench/real_status.py [--real PATH] [--json] [--per-flight] [--network MODELS]``. Not
a speed benchmark: one table, per set (arpl Crazyflie, CrazyPAD, NeuroMHE PX4) and method, of

* the labels (:func:`flightlog.status_labels.status_labels`, from motors and height, on the
  networks' 100 Hz clock): flights, what the labels come from, the on-ground share, the number of
  take-offs and touchdowns they hold;
* **(a) the baseline** of :mod:`estimators.baselines`: :class:`CommandThresholdBaseline`, on the
  ground below a threshold of the mean motor command (``esc.command`` averaged over the rotors,
  the definition ``eval.validate.STATUS_BASELINE_DEFINITION``), the threshold maximising the
  accuracy on the training flights, fitted **leave one flight out** within the set and scored on
  the held-out flight;
* **(b) a status network** (``--network MODELS``: a model folder with ``status.json``, e.g. one
  trained by ``aio train`` on converted real flights with the anemometer-free substitutes; or
  ``--train-network DIR``: trained here per set, :func:`train_folds`): its
  ``on_ground_probability`` above 0.5, on the flights whose inputs it finds. Without either the
  row says "not run". The substitutes follow what a set's logs carry (:func:`set_substitutes`):
  arpl reads the mean motor command and the IMU norms, CrazyPAD (no IMU) the mean motor command
  alone, NeuroMHE (no motors) the IMU norms alone; each flight is scored by a network that never
  saw it (leave one flight out, or :data:`MAX_FOLDS` folds of flights for CrazyPAD's 21);
* **(c) the IMU at rest**, not fitted: on the ground where the IMU is at rest over 0.1 s (the
  labels' own rule for logs without a position), on every flight with an IMU: the baseline a
  log without motors allows (NeuroMHE).

Which inputs the labels share with the network is printed with it: NeuroMHE's labels come from
the height alone and its network reads the IMU alone (independent); CrazyPAD's labels need the
motors to find the floor levels it stands on between flights (the vehicle comes to rest up to
0.15 m above its first floor level: the height alone mislabels up to 23 % of a log), so they share
``esc.command`` with its network, though the take-off and touchdown instants are the height's;
arpl has no position, so its labels are the motors and the IMU at rest, the network's own inputs.

Figures per method: accuracy (share of 100 Hz samples whose state matches the label; mean and
worst flight), and the delay of each detected transition after the label's (s, positive = late;
the nearest detected transition of the same kind within :data:`MATCH_S`; mean, mean absolute,
worst absolute; missed = label transitions with none), and the spurious transitions (detected
ones matched to no label). The labels' own timing is that of their rule (height crossing 3 cm:
15-300 ms from contact, see :mod:`flightlog.status_labels`).

Where the labels come from the motors (arpl: no position), the baseline thresholds the same motors,
so its accuracy is high by construction: the table's "labels" column says so. NeuroMHE's exports
carry no motor stream: baseline (a) cannot run there ("not run"), (c) and the network can.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flightlog.errors import FlightLogError  # noqa: E402
from flightlog.status_labels import status_labels, transitions  # noqa: E402

#: the sets of the table, each a folder of the real-log root and the glob of its files
SETS = {
    "crazyflie-arpl": "*.csv",
    "crazypad": "*/*.csv",
    "neuromhe-px4": "*/",
}
#: a detected transition further than this from the label's is not matched to it (s)
MATCH_S = 2.0
#: clock of the labels and the predictions (Hz): the networks' feature clock
RATE_HZ = 100.0


def real_root(path: str | None) -> Path:
    import os

    if path:
        return Path(path).expanduser().resolve()
    env = os.environ.get("AIO_REAL_DATA")
    return (
        Path(env).expanduser().resolve() if env else Path(__file__).resolve().parents[2] / "shared/data/real"
    )


def read_set(root: Path, name: str) -> list[tuple[str, Any]]:
    from flightlog.readers import read_flight

    files = sorted((root / name).glob(SETS[name]))
    if SETS[name].endswith("/"):
        files = [f for f in files if f.is_dir()]
    out = []
    for f in files:
        try:
            out.append((str(f.relative_to(root / name)), read_flight(f)))
        except FlightLogError as exc:
            print(f"real_status: skipped {f}: {exc}", file=sys.stderr)
    return out


def match(label: list[float], pred: list[float]) -> tuple[list[float], int, int]:
    """(delays of the matched label transitions, missed, spurious)."""
    delays, used = [], set()
    for tl in label:
        cand = [(abs(tp - tl), i) for i, tp in enumerate(pred) if abs(tp - tl) <= MATCH_S and i not in used]
        if cand:
            _, i = min(cand)
            used.add(i)
            delays.append(pred[i] - tl)
    return delays, len(label) - len(delays), len(pred) - len(used)


def score(t: np.ndarray, lab: np.ndarray, pred: np.ndarray) -> dict[str, Any]:
    lu, ld = transitions(t, lab)
    pu, pd = transitions(t, pred)
    du, mu, su = match(lu, pu)
    dd, md, sd = match(ld, pd)
    return {
        "accuracy": float(np.mean(lab == pred)),
        "takeoff_delays_s": du,
        "touchdown_delays_s": dd,
        "missed": mu + md,
        "spurious": su + sd,
    }


def clock(fl) -> np.ndarray:
    base = fl["mocap"] if "mocap" in fl and "position" in fl["mocap"] else fl["esc"]
    k = np.arange(math.ceil(base.t[0] * RATE_HZ), math.floor(base.t[-1] * RATE_HZ) + 1)
    return k / RATE_HZ


def baseline_rows(flights: list[tuple[str, Any, Any]]) -> tuple[list[dict[str, Any]], str]:
    """Leave-one-flight-out :class:`CommandThresholdBaseline` on the flights with ``esc.command``."""
    from estimators.baselines import CommandThresholdBaseline
    from estimators.features import compute_inputs
    from eval.validate import STATUS_BASELINE_DEFINITION

    feats = {}
    for rel, fl, _ in flights:
        if "esc" not in fl or "command" not in fl["esc"]:
            continue
        tf, x = compute_inputs(fl, STATUS_BASELINE_DEFINITION)
        lab = status_labels(fl, tf).on_ground
        feats[rel] = (tf, x, lab)
    if not feats:
        return [], "not run: no esc.command in these logs (the baseline thresholds the mean motor command)"
    rows = []
    for rel in sorted(feats):
        train = [k for k in feats if k != rel] or [rel]
        model = CommandThresholdBaseline(STATUS_BASELINE_DEFINITION).fit(
            [feats[k][1] for k in train], [feats[k][2].astype(float) for k in train]
        )
        tf, x, lab = feats[rel]
        row = score(tf, lab, model.predict(x) > 0.5)
        row.update({"file": rel, "threshold": float(model.threshold)})
        rows.append(row)
    n_skip = len(flights) - len(feats)
    note = f"{len(feats)} flights with esc.command" + (f" ({n_skip} without: not scored)" if n_skip else "")
    return rows, note


def parse_networks(specs: list[str] | None) -> list[tuple[str, list[str] | None]]:
    """``MODELS`` or ``MODELS=FILE,FILE`` (the held-out flights it is scored on, by file name or
    path relative to its set) -> ``[(models, files or None)]``."""
    out = []
    for spec in specs or []:
        models, eq, files = spec.partition("=")
        out.append((models, [f.strip() for f in files.split(",") if f.strip()] if eq else None))
    return out


def _held_out(rel: str, files: list[str] | None) -> bool:
    return files is None or rel in files or Path(rel).name in files


def observer_status(t: np.ndarray, p_ground: np.ndarray) -> np.ndarray:
    """The flight status as the AIO observer reads the on-ground probability
    (:func:`observer.core.status_step`, :class:`observer.ObserverConfig`'s ``p_air``, ``p_ground``,
    ``dwell_s``): starting on the ground, it turns "in the air" once the probability has stayed
    below ``p_air`` for ``dwell_s``, and back once it has stayed above ``p_ground`` as long."""
    from observer import ObserverConfig

    cfg = ObserverConfig()
    out = np.zeros(len(t), bool)
    on, since = True, math.nan
    for i, (ti, pg) in enumerate(zip(t, p_ground, strict=True)):
        if (pg < cfg.p_air) if on else (pg > cfg.p_ground):
            since = ti if math.isnan(since) else since
            if ti - since >= cfg.dwell_s:
                on, since = not on, math.nan
        else:
            since = math.nan
        out[i] = on
    return out


def network_rows(
    flights: list[tuple[str, Any, Any]], networks, observer: list[dict[str, Any]] | None = None
) -> tuple[list[dict[str, Any]], str]:
    """Each status network of ``networks`` (:func:`parse_networks`) on its held-out flights of the
    set, where it finds their inputs."""
    from estimators import Estimator
    from estimators.inference import load_models

    rows, missing, used = [], [], []
    for models, files in networks:
        mine = [f for f in flights if _held_out(f[0], files)]
        if not mine:
            continue
        nets = {k: v for k, v in load_models(models).items() if k == "status"}
        if not nets:
            missing.append(f"{models}: no status network")
            continue
        used.append(Path(models).name)
        est = Estimator(nets)
        for rel, fl, _ in mine:
            try:
                res = est.predict(fl)["network"]
            except FlightLogError as exc:
                missing.append(f"{rel}: {' '.join(str(exc).split())}")
                continue
            lab = status_labels(fl, res.t).on_ground
            pg = np.asarray(res["on_ground_probability"], float).reshape(-1)
            row = score(res.t, lab, pg > 0.5)
            row.update({"file": rel, "models": models})
            rows.append(row)
            if observer is not None:
                row = score(res.t, lab, observer_status(res.t, pg))
                row.update({"file": rel, "models": models})
                observer.append(row)
    if not used and not missing:
        return [], "not run: no network given for these flights" + _trainable(flights)
    note = f"{len(rows)} held-out flights, models {', '.join(used)}"
    if missing:
        note += f"; {len(missing)} not run ({missing[0]} ...)"
    return rows, note


#: the anemometer-free substitutes of the status network on these logs (no battery, no barometer)
ANEMOMETER_FREE = "anemometer=none,battery=none,baro=none"
#: at most this many folds of held-out flights per set (leave-one-flight-out up to this many flights)
MAX_FOLDS = 6


def set_substitutes(flights) -> str:
    """The status network's substitutes for a set, from what its logs carry: :data:`ANEMOMETER_FREE`,
    and ``imu=none`` where no log of the set has an accelerometer (CrazyPAD's motor logs),
    ``motors=none`` where none has a motor stream (NeuroMHE's PX4 exports)."""
    subs = ANEMOMETER_FREE
    if not any("imu" in fl and "accel" in fl["imu"] for _, fl, _ in flights):
        subs += ",imu=none"
    if not any("esc" in fl for _, fl, _ in flights):
        subs += ",motors=none"
    return subs


def _label_inputs(lab) -> set[str]:
    """The ``stream.field`` a flight's labels were derived from (:attr:`StatusLabels.source`)."""
    used = set()
    if lab.motor_source:
        used.add(lab.motor_source)
    if lab.height is not None:
        used.add("mocap.position")
    if "IMU rest" in lab.source:
        used |= {"imu.accel", "imu.gyro"}
    return used


def shared_inputs(defn, flights) -> list[str]:
    """The network's inputs that the flights' labels were derived from too (sorted)."""
    reads = {f"{c['stream']}.{c['field']}" for c in defn["inputs"] if c["op"] != "constant"}
    return sorted(reads & set().union(*(_label_inputs(lab) for _, _, lab in flights)))


def _trainable(flights) -> str:
    """Why a status network with :data:`ANEMOMETER_FREE` cannot be trained on these flights, if it
    cannot: the inputs its definition still reads that the flights lack."""
    try:
        from estimators.features import apply_substitutes, get_definition, missing_inputs
    except ImportError:
        return ""
    defn = apply_substitutes(get_definition("status"), ANEMOMETER_FREE)
    lack = sorted({n for _, fl, _ in flights for n in missing_inputs(fl, defn)})
    if not lack:
        return ""
    reads = ", ".join(c["name"] for c in defn["inputs"])
    return (
        f" (nor trainable: with {ANEMOMETER_FREE} the status network reads {reads}; "
        f"these logs lack {', '.join(lack)})"
    )


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    if not rows:
        return {}
    acc = [r["accuracy"] for r in rows]
    up = [d for r in rows for d in r["takeoff_delays_s"]]
    down = [d for r in rows for d in r["touchdown_delays_s"]]

    def stats(d):
        if not d:
            return None
        a = np.abs(d)
        return {
            "mean": float(np.mean(d)),
            "mean_abs": float(np.mean(a)),
            "max_abs": float(np.max(a)),
            "n": len(d),
        }

    return {
        "flights": len(rows),
        "accuracy_mean": float(np.mean(acc)),
        "accuracy_min": float(np.min(acc)),
        "takeoff_delay_s": stats(up),
        "touchdown_delay_s": stats(down),
        "missed": int(sum(r["missed"] for r in rows)),
        "spurious": int(sum(r["spurious"] for r in rows)),
    }


def _cut(fl, lab) -> float:
    """Where to split a flight into a train and a val part: the on-ground sample nearest its middle
    if one lies in the middle third, else the middle."""
    mid = 0.5 * (fl.t_start + fl.t_end)
    g = lab.t[lab.on_ground & (np.abs(lab.t - mid) < (fl.t_end - fl.t_start) / 6)]
    return float(g[np.argmin(np.abs(g - mid))]) if g.size else mid


def train_folds(name: str, flights, out: Path, epochs: int) -> tuple[list[tuple[str, list[str]]], dict]:
    """Status networks with the set's substitutes (:func:`set_substitutes`) on the flights of a set
    that have their inputs, each scored on flights it never saw (:func:`estimators.train.train`,
    one torch thread): the flights in sorted order are dealt round-robin into ``min(n,``
    :data:`MAX_FOLDS` ``)`` folds (leave one flight out for up to :data:`MAX_FOLDS` flights); for
    each fold a dataset of the other flights (every fifth of them, at least one, the val split;
    with a single other flight, its two halves, cut by :func:`_cut`) and the fold's flights as its
    test split, trained into ``out/<set>/<fold>`` (a model already there, from an earlier run into
    the same ``out``, is reused). Returns the ``--network`` entries scoring each
    model on its fold, and what the networks read (``{"substitutes", "inputs", "shared"}``)."""
    from estimators.features import apply_substitutes, get_definition, missing_inputs, parse_substitutes
    from estimators.train import TrainConfig, train
    from flightlog.dataset import Dataset
    from flightlog.real_dataset import flight_id

    subs = set_substitutes(flights)
    defn = apply_substitutes(get_definition("status"), subs)
    ok = [(rel, fl, lab) for rel, fl, lab in flights if not missing_inputs(fl, defn)]
    info = {
        "substitutes": subs,
        "inputs": [c["name"] for c in defn["inputs"]],
        "shared": shared_inputs(defn, ok),
    }
    if len(ok) < 2:
        return [], info
    cfg = TrainConfig(
        nets=("status",), epochs=epochs, patience=20, threads=1, features=parse_substitutes(subs)
    )
    k = min(len(ok), MAX_FOLDS)
    folds = [ok[i::k] for i in range(k)]
    nets = []
    for i, held in enumerate(folds):
        held_rels = {rel for rel, _, _ in held}
        others = [f for f in ok if f[0] not in held_rels]
        tag = flight_id(Path(held[0][0])) if len(held) == 1 else f"fold{i}"
        ds_root, models = out / name / f"{tag}.dataset", out / name / tag
        if (models / "status.json").exists() and (models / "metrics.json").exists():
            nets.append((str(models), sorted(held_rels)))  # trained by an earlier run: reused
            continue
        ds = Dataset.create(
            ds_root, {"kind": "real-logs", "bench": "real_status", "held_out": sorted(held_rels)}
        )
        for rel, fl, _ in held:
            ds.add(fl, flight_id(Path(rel)), "test")
        if len(others) == 1:
            orel, ofl, olab = others[0]
            t = _cut(ofl, olab)
            ds.add(ofl.slice(None, t), f"{flight_id(Path(orel))}_a", "train")
            ds.add(ofl.slice(t, None), f"{flight_id(Path(orel))}_b", "val")
        else:
            n_val = max(1, len(others) // 5)
            val = {others[j][0] for j in range(len(others) - 1, -1, -max(1, len(others) // n_val))[:n_val]}
            for orel, ofl, _ in others:
                ds.add(ofl, flight_id(Path(orel)), "val" if orel in val else "train")
        train(ds_root, models, cfg, log=lambda line: print(f"  {line}", file=sys.stderr), progress=False)
        nets.append((str(models), sorted(held_rels)))
    return nets, info


def imu_rest_rows(flights) -> tuple[list[dict[str, Any]], str]:
    """Baseline (c), not fitted: on the ground where the IMU is at rest (the labels' own rule for
    logs without a position, :func:`flightlog.status_labels._imu_still`: every specific force within
    1.5 m/s^2 of g and every rate below 0.5 rad/s over 0.1 s), on the flights with an IMU."""
    from flightlog.status_labels import _imu_still

    rows = []
    for rel, fl, lab in flights:
        if "imu" not in fl or not {"accel", "gyro"} <= set(fl["imu"].fields):
            continue
        row = score(lab.t, lab.on_ground, _imu_still(fl, lab.t))
        row["file"] = rel
        rows.append(row)
    if not rows:
        return [], "not run: no IMU in these logs"
    n_skip = len(flights) - len(rows)
    return rows, f"{len(rows)} flights with an IMU" + (f" ({n_skip} without)" if n_skip else "")


def run(root: Path, network, train_dir: Path | None = None, epochs: int = 300) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in SETS:
        if not (root / name).is_dir():
            out[name] = {"note": f"not run: no {name} folder under {root}"}
            continue
        flights = []
        for rel, fl in read_set(root, name):
            try:
                lab = status_labels(fl, clock(fl))
            except ValueError as exc:
                print(f"real_status: no labels for {name}/{rel}: {exc}", file=sys.stderr)
                continue
            flights.append((rel, fl, lab))
        up = sum(len(lab.transitions()[0]) for _, _, lab in flights)
        down = sum(len(lab.transitions()[1]) for _, _, lab in flights)
        entry: dict[str, Any] = {
            "flights": len(flights),
            "labels_from": sorted({lab.source for _, _, lab in flights}),
            "on_ground_share": float(np.mean([lab.on_ground.mean() for _, _, lab in flights])),
            "label_takeoffs": up,
            "label_touchdowns": down,
        }
        rows, note = baseline_rows(flights)
        entry["baseline"] = {"note": note, "summary": summary(rows), "per_flight": rows}
        rows, note = imu_rest_rows(flights)
        if "IMU rest" in " ".join(entry["labels_from"]) and rows:
            note += "; the labels' own rule where they come from motors and the IMU"
        entry["imu_rest"] = {"note": note, "summary": summary(rows), "per_flight": rows}
        nets = list(network or [])
        if train_dir is not None:
            trained, info = train_folds(name, flights, train_dir, epochs)
            nets += trained
            entry["network_inputs"] = info
        if nets:
            obs_rows: list[dict[str, Any]] = []
            rows, note = network_rows(flights, nets, obs_rows)
            entry["network_observer"] = {
                "note": "the same networks, status by the observer's hysteresis (p_air 0.3, p_ground 0.7, "
                "dwell 0.05 s)",
                "summary": summary(obs_rows),
                "per_flight": obs_rows,
            }
            info = entry.get("network_inputs")
            if info:
                note += f"; {info['substitutes']}: reads {', '.join(info['inputs'])}; " + (
                    f"labels share {', '.join(info['shared'])}"
                    if info["shared"]
                    else "labels independent of its inputs"
                )
            entry["network"] = {"note": note, "summary": summary(rows), "per_flight": rows}
        else:
            entry["network"] = {"note": "not run: no --network MODELS given", "summary": {}}
        out[name] = entry
    return out


def _d(s: dict[str, Any] | None) -> str:
    if not s:
        return "-"
    return f"{s['mean']:+.3f} / {s['mean_abs']:.3f} / {s['max_abs']:.3f} ({s['n']})"


def format_table(res: dict[str, Any], per_flight: bool = False) -> str:
    head = [
        "set",
        "labels (flights, from, on-ground share, takeoffs/touchdowns)",
        "method",
        "accuracy mean (worst)",
        "takeoff delay s mean / |mean| / |max| (n)",
        "touchdown delay s mean / |mean| / |max| (n)",
        "missed / spurious",
    ]
    rows = [head]
    for name, e in res.items():
        if "note" in e:
            rows.append([name, e["note"], "", "", "", "", ""])
            continue
        lab = (
            f"{e['flights']}, {'; '.join(e['labels_from'])}, {e['on_ground_share']:.2f}, "
            f"{e['label_takeoffs']}/{e['label_touchdowns']}"
        )
        for key, title in (
            ("baseline", "(a) mean-command threshold, LOFO"),
            ("imu_rest", "(c) IMU at rest, not fitted"),
            ("network", "(b) status network, p > 0.5"),
            ("network_observer", "(b) status network, observer's status"),
        ):
            if key not in e:
                continue
            m = e[key]
            s = m["summary"]
            if not s:
                rows.append([name, lab, title, m["note"], "", "", ""])
            else:
                rows.append(
                    [
                        name,
                        lab,
                        f"{title} [{m['note']}]",
                        f"{s['accuracy_mean']:.4f} ({s['accuracy_min']:.4f})",
                        _d(s["takeoff_delay_s"]),
                        _d(s["touchdown_delay_s"]),
                        f"{s['missed']} / {s['spurious']}",
                    ]
                )
            lab = ""
            if per_flight:
                for r in m.get("per_flight", []):
                    rows.append(
                        [
                            "",
                            f"  {r['file']}",
                            "",
                            f"{r['accuracy']:.4f}",
                            " ".join(f"{d:+.2f}" for d in r["takeoff_delays_s"]),
                            " ".join(f"{d:+.2f}" for d in r["touchdown_delays_s"]),
                            f"{r['missed']} / {r['spurious']}",
                        ]
                    )
    lines = ["| " + " | ".join(r) + " |" for r in rows]
    lines.insert(1, "|" + "---|" * len(head))
    lines.append(
        "\nLabels: flightlog.status_labels (on the ground where the motors are off or the height is within "
        "3 cm of the floor level; without a position, motors off and the IMU at rest). Delays: detected "
        f"transition minus the label's, nearest of the same kind within {MATCH_S:g} s; positive = late."
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--real", default=None, help="real-log root (default $AIO_REAL_DATA or ../shared/data/real)"
    )
    ap.add_argument(
        "--network",
        metavar="MODELS[=FILE,...]",
        action="append",
        default=None,
        help="a model folder with a status network, scored on the named held-out flights (file name "
        "or path within its set; all flights without '='); may be repeated (one per fold)",
    )

    ap.add_argument(
        "--train-network",
        metavar="DIR",
        default=None,
        help=f"train leave-one-flight-out status networks ({ANEMOMETER_FREE}) on each set whose logs "
        "have their inputs, into DIR (a new folder), and score each on its held-out flight",
    )
    ap.add_argument(
        "--epochs", type=int, default=300, help="maximum epochs with --train-network (default 300)"
    )
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--per-flight", action="store_true", help="a row per held-out flight")
    args = ap.parse_args(argv)
    train_dir = Path(args.train_network) if args.train_network else None
    res = run(real_root(args.real), parse_networks(args.network), train_dir, args.epochs)
    print(json.dumps(res, indent=1) if args.json else format_table(res, args.per_flight))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
