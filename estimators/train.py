"""Training of the three networks on a dataset, and their test-split figures beside the baselines.

``train(dataset, out, TrainConfig(...))`` (the library behind ``aio train``):

1. Features of every flight for each network's definition (:func:`estimators.features.dataset_features`,
   cached beside the dataset), standardisation fitted on the train split only.
2. Windows: every ``stride_s`` (default 0.1 s = 10 clock steps) a window of the definition's length
   ending at that step, cut *within* each flight of a split (the manifest's train / val / test
   splits are by whole flight, so no window mixes flights or splits). The arrays live in memory and
   batches are gathered by index (no data-loader processes: a batch of 512 windows is one numpy
   fancy-index), so the optimiser is never waiting for data.
3. Optimisation: batch 512 (paper, Sec. V-C), Adam, triangular cyclic learning rate
   (``torch.optim.lr_scheduler.CyclicLR``, ``base_lr`` to ``max_lr`` and back over ``cycle_epochs``
   epochs, ``cycle_momentum=False`` since Adam has no momentum parameter to cycle), early stopping on
   the validation loss (``patience`` epochs without improvement; the best weights are kept).
   Losses: MSE on standardised targets (velocity, acceleration), cross-entropy (status).
4. Reproducibility: ``torch.manual_seed(seed)`` before each network, a numpy generator seeded with
   ``seed`` for the batch order, ``torch.use_deterministic_algorithms(True)``: the same seed and
   data give the same weights on CPU (checked by ``tests/test_estimators.py``). Torch uses every
   core (``torch.set_num_threads(os.cpu_count())``) unless ``threads`` says otherwise.
5. Output folder (:mod:`estimators.model`): ``<name>.pt`` + ``<name>.json`` per network,
   ``metrics.json`` (test split, every figure with its baseline) and ``loss_curves.png``.

Real logs (issue 16)
--------------------
* ``features`` (``aio train --features motors=rpm,attitude=mocap,anemometer=none,battery=none``):
  the substitutes of :data:`estimators.features.SUBSTITUTES`, applied to every trained network's
  definition (:func:`estimators.features.apply_substitutes`) and saved with it. A dataset of real
  flights (``aio dataset make --from DIR``) has no ``truth``: the targets come from its ``mocap``
  stream and the on-ground labels from motors and height (see :mod:`estimators.features`); the
  source of each is printed and written to ``metrics.json``.
* ``init`` (``--init MODELS``): fine-tuning. Each network starts from the weights of the same
  network in the folder ``MODELS`` and keeps its normalisers (the standardisation it was trained
  with; refitting them on a few real minutes would move every input the weights were tuned to).
  Without ``features`` the init model's feature definition is used; with them, the definition they
  give must equal the init model's, and the architecture (class, input width, arguments) must
  match; otherwise one :class:`TrainError`. The validation loss of the initial weights counts as
  epoch 0 of the early stopping, so a fine-tuned network is never worse on the validation split
  than the model it started from.
* ``train_fraction`` (``--train-fraction F``): only the first fraction ``F`` of every train
  flight's clock steps is used (validation and test flights whole), for learning curves against
  minutes of training data (``bench/real_learning_curve.py``); the minutes used are reported.

Test-split figures (issue 14, "Must show"), windowed estimates at every clock step of every test
flight: velocity MAE per body axis over the whole flight and in the air only (truth ``on_ground``
= 0), beside the linear least-squares baseline; acceleration RMSE per axis and its ratio to the
thrust-curve physics baseline (whole flight and in the air); status accuracy (probability > 0.5)
and the delay of the detected takeoff and touchdown (nearest detected transition of the same kind
to the first true takeoff and last true touchdown, within 3 s; signed, positive = late) beside the
command-threshold baseline. See :mod:`estimators.baselines`.
"""

from __future__ import annotations

import copy
import io
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from flightlog import Dataset
from flightlog.errors import FlightLogError, ValidationError
from flightlog.storage import make_folder, write_bytes_atomic

from .baselines import CommandThresholdBaseline, LinearVelocityBaseline, ThrustCurveBaseline
from .features import (
    DatasetFeatures,
    FeatureError,
    Normaliser,
    apply_substitutes,
    channel_names,
    dataset_features,
    describe_substitutes,
    get_definition,
    manifest_hash,
    parse_substitutes,
    window_length,
)
from .inference import predict_inputs
from .model import LoadedNetwork, load_network, save_network, write_json_atomic
from .networks import NETWORKS, parameter_count
from .rotor_baseline import MotorThresholdBaseline, RotorSpeedThrustBaseline, motor_channel


class TrainError(FlightLogError):
    """A dataset that cannot be trained on (no train or validation flight, unknown network)."""


@dataclass
class TrainConfig:
    """Training settings (saved with every network)."""

    nets: Sequence[str] = ("velocity", "acceleration", "status")
    epochs: int = 60
    seed: int = 0
    device: str = "cpu"
    batch_size: int = 512
    stride_s: float = 0.1
    base_lr: float = 1e-3
    max_lr: float = 1e-2
    cycle_epochs: float = 4.0
    patience: int = 12
    threads: int | None = None
    cache: bool = True
    #: substitutes for inputs real logs lack (estimators.features.SUBSTITUTES), e.g. {"motors": "rpm"}
    features: dict[str, str] = field(default_factory=dict)
    #: model folder to fine-tune from (None: from scratch)
    init: str | None = None
    #: fraction of each train flight used (its first steps), 0 < f <= 1
    train_fraction: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["nets"] = list(self.nets)
        d["features"] = dict(self.features)
        return d


@dataclass
class SplitArrays:
    """Normalised inputs of a split's flights concatenated, targets, and window end indices."""

    x: np.ndarray
    y: np.ndarray
    ends: np.ndarray
    length: int
    offsets: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.offsets = np.arange(-self.length + 1, 1)

    def batch(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e = self.ends[idx]
        return self.x[e[:, None] + self.offsets], self.y[e]


def _split_arrays(
    feats: DatasetFeatures,
    ids: Sequence[str],
    xn: Normaliser,
    yn: Normaliser | None,
    length: int,
    stride: int,
    fraction: float = 1.0,
) -> SplitArrays:
    xs, ys, ends = [], [], []
    start = 0
    for fid in ids:
        ff = feats.flights[fid]
        n = len(ff.x) if fraction >= 1.0 else int(np.ceil(fraction * len(ff.x)))
        xs.append(xn.apply(ff.x[:n]))
        y = ff.y[:n]
        ys.append(yn.apply(y) if yn is not None else np.asarray(y[:, 0] > 0.5, dtype=np.int64))
        if n >= length:
            ends.append(start + np.arange(length - 1, n, stride))
        start += n
    if not ends:
        raise TrainError(f"no flight of {list(ids)} is longer than one window ({length} steps)")
    return SplitArrays(np.concatenate(xs), np.concatenate(ys), np.concatenate(ends), length)


class WeightedMSE(nn.Module):
    """Mean squared error with a weight per output axis, normalised so that equal weights give
    :class:`torch.nn.MSELoss` exactly."""

    def __init__(self, weights) -> None:
        super().__init__()
        w = torch.as_tensor(weights, dtype=torch.float32)
        self.register_buffer("w", w * (len(w) / w.sum()))

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return ((pred - target) ** 2 * self.w).mean()


def _loss_fn(task: str, weights=None) -> nn.Module:
    if task == "classification":
        return nn.CrossEntropyLoss()
    return nn.MSELoss() if weights is None else WeightedMSE(weights)


def _evaluate_loss(
    model: nn.Module, data: SplitArrays, loss_fn: nn.Module, device: str, chunk: int = 4096
) -> float:
    model.eval()
    total, n = 0.0, 0
    with torch.no_grad():
        for i in range(0, len(data.ends), chunk):
            idx = np.arange(i, min(i + chunk, len(data.ends)))
            xb, yb = data.batch(idx)
            out = model(torch.from_numpy(xb).to(device))
            total += float(loss_fn(out, torch.from_numpy(yb).to(device))) * len(idx)
            n += len(idx)
    model.train()
    return total / max(n, 1)


def fit_network(
    name: str,
    train: SplitArrays,
    val: SplitArrays,
    in_channels: int,
    cfg: TrainConfig,
    log: Callable[[str], None] = print,
    progress: bool = True,
    init: nn.Module | None = None,
) -> tuple[nn.Module, dict[str, Any]]:
    """Train one registered network; returns the best module (on CPU) and its history.

    ``init``: a module of the same architecture whose weights are the starting point (fine-tuning);
    its validation loss is epoch 0 of the early stopping."""
    spec = NETWORKS[name]
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = spec.build(in_channels)
    if init is not None:
        model.load_state_dict(init.state_dict(), strict=True)
    model = model.to(cfg.device)
    loss_fn = _loss_fn(spec.task, spec.loss_weights).to(cfg.device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.base_lr)
    n_batches = int(np.ceil(len(train.ends) / cfg.batch_size))
    step_up = max(1, int(round(cfg.cycle_epochs / 2 * n_batches)))
    sched = torch.optim.lr_scheduler.CyclicLR(
        opt,
        base_lr=cfg.base_lr,
        max_lr=cfg.max_lr,
        step_size_up=step_up,
        mode="triangular",
        cycle_momentum=False,
    )
    history: dict[str, list[float]] = {"train_loss": [], "val_loss": [], "lr": []}
    best = (float("inf"), -1, copy.deepcopy(model.state_dict()))
    init_val = None
    if init is not None:
        init_val = _evaluate_loss(model, val, loss_fn, cfg.device)
        best = (init_val, -1, copy.deepcopy(model.state_dict()))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.epochs, desc=f"{name:>12s}", unit="epoch", leave=True)
    t0 = time.perf_counter()
    stopped = False
    for epoch in range(cfg.epochs):
        perm = rng.permutation(len(train.ends))
        total = 0.0
        for b in range(n_batches):
            idx = perm[b * cfg.batch_size : (b + 1) * cfg.batch_size]
            xb, yb = train.batch(idx)
            opt.zero_grad(set_to_none=True)
            loss = loss_fn(model(torch.from_numpy(xb).to(cfg.device)), torch.from_numpy(yb).to(cfg.device))
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item() * len(idx)
        tr = total / len(train.ends)
        va = _evaluate_loss(model, val, loss_fn, cfg.device)
        history["train_loss"].append(tr)
        history["val_loss"].append(va)
        history["lr"].append(float(sched.get_last_lr()[0]))
        if va < best[0]:
            best = (va, epoch, copy.deepcopy(model.state_dict()))
        if bar is not None:
            bar.set_postfix(train=f"{tr:.4f}", val=f"{va:.4f}", best=f"{best[0]:.4f}@{best[1] + 1}")
            bar.update(1)
        if epoch - best[1] >= cfg.patience:
            stopped = True
            break
    if bar is not None:
        bar.close()
    model.load_state_dict(best[2])
    model = model.cpu().eval()
    info = {
        "epochs_run": len(history["train_loss"]),
        "best_epoch": best[1] + 1,
        "best_val_loss": best[0],
        "early_stopped": stopped,
        "train_windows": int(len(train.ends)),
        "val_windows": int(len(val.ends)),
        "batches_per_epoch": n_batches,
        "seconds": time.perf_counter() - t0,
        "init_val_loss": init_val,
        "loss_weights": None if spec.loss_weights is None else list(spec.loss_weights),
        "history": history,
    }
    log(
        f"{name}: {info['epochs_run']} epochs in {info['seconds']:.1f} s, best val loss {best[0]:.5f} "
        f"at epoch {best[1] + 1}{' (early stop)' if stopped else ''}"
        + (f"; initial weights' val loss {init_val:.5f}" if init_val is not None else "")
    )
    return model, info


# ----------------------------------------------------------------------------------- metrics
def _events(label: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times of ground->air (takeoff) and air->ground (touchdown) transitions of a 0/1 label."""
    d = np.diff(np.asarray(label, dtype=np.int64))
    return t[1:][d == -1], t[1:][d == 1]


def event_delays(truth: np.ndarray, pred: np.ndarray, t: np.ndarray, window_s: float = 3.0) -> dict[str, Any]:
    """Signed delays (s) of the detected first takeoff and last touchdown (module docstring)."""
    out: dict[str, Any] = {}
    tt, td = _events(truth, t)
    pt, pd = _events(pred, t)
    for key, true_ev, pred_ev, pick in (("takeoff", tt, pt, 0), ("touchdown", td, pd, -1)):
        if len(true_ev) == 0:
            out[f"{key}_delay_s"] = None
            continue
        te = true_ev[pick]
        near = pred_ev[np.abs(pred_ev - te) <= window_s]
        out[f"{key}_delay_s"] = None if len(near) == 0 else float(near[np.argmin(np.abs(near - te))] - te)
    out["spurious_transitions"] = int(max(len(pt) + len(pd) - len(tt) - len(td), 0))
    return out


def _axes(v: np.ndarray) -> dict[str, float]:
    return {a: float(v[i]) for i, a in enumerate("xyz")}


def _status_figures(
    truth: list[np.ndarray], pred: list[np.ndarray], times: list[np.ndarray], ids
) -> dict[str, Any]:
    acc = float(np.mean(np.concatenate(truth) == np.concatenate(pred)))
    per = {fid: event_delays(tr, pr, t) for fid, tr, pr, t in zip(ids, truth, pred, times, strict=True)}
    take = [abs(v["takeoff_delay_s"]) for v in per.values() if v["takeoff_delay_s"] is not None]
    touch = [abs(v["touchdown_delay_s"]) for v in per.values() if v["touchdown_delay_s"] is not None]
    return {
        "accuracy": acc,
        "takeoff_delay_abs_mean_s": float(np.mean(take)) if take else None,
        "touchdown_delay_abs_mean_s": float(np.mean(touch)) if touch else None,
        "missed_events": int(2 * len(per) - len(take) - len(touch)),
        "per_flight": per,
    }


def evaluate(
    name: str,
    net: LoadedNetwork,
    feats: DatasetFeatures,
    baseline_fit: dict[str, Any],
) -> dict[str, Any]:
    """Test-split figures of one network and its baseline (module docstring)."""
    ids = feats.ids("test")
    if not ids:
        return {"test_flights": [], "note": "no test flights"}
    preds, truths, ogs, base = [], [], [], []
    for fid in ids:
        ff = feats.flights[fid]
        preds.append(predict_inputs(net, ff.x))
        truths.append(np.asarray(ff.y, np.float64))
        ogs.append(np.asarray(ff.on_ground) > 0.5)
        b = baseline_fit.get("model")
        if b is None:
            base.append(None)
        elif name == "velocity":
            base.append(b.predict(net.x_norm.apply(ff.x)))
        elif name == "acceleration":
            base.append(b.predict(ff.x, feats.metadata[fid]))
        else:
            base.append(b.predict(ff.x))
    og = np.concatenate(ogs)
    air = ~og
    res: dict[str, Any] = {
        "test_flights": ids,
        "samples": int(len(og)),
        "samples_in_air": int(air.sum()),
        "baseline": baseline_fit.get("description"),
    }
    if name == "status":
        truth_lab = [t[:, 0] > 0.5 for t in truths]
        times = [feats.flights[fid].t for fid in ids]
        res["network"] = _status_figures(truth_lab, [p > 0.5 for p in preds], times, ids)
        if base[0] is not None:
            res["baseline_figures"] = _status_figures(truth_lab, [p > 0.5 for p in base], times, ids)
        return res
    p = np.concatenate(preds)
    y = np.concatenate(truths)
    err = p - y
    if name == "velocity":
        res["network"] = {"mae": _axes(np.abs(err).mean(0)), "mae_in_air": _axes(np.abs(err[air]).mean(0))}
        if base[0] is not None:
            be = np.concatenate(base) - y
            res["baseline_figures"] = {
                "mae": _axes(np.abs(be).mean(0)),
                "mae_in_air": _axes(np.abs(be[air]).mean(0)),
            }
        return res
    rmse = np.sqrt((err**2).mean(0))
    rmse_air = np.sqrt((err[air] ** 2).mean(0))
    res["network"] = {"rmse": _axes(rmse), "rmse_in_air": _axes(rmse_air)}
    if base[0] is not None:
        be = np.concatenate(base) - y
        b_rmse = np.sqrt((be**2).mean(0))
        b_air = np.sqrt((be[air] ** 2).mean(0))
        res["baseline_figures"] = {"rmse": _axes(b_rmse), "rmse_in_air": _axes(b_air)}
        res["ratio_to_baseline"] = _axes(rmse / b_rmse)
        res["ratio_to_baseline_in_air"] = _axes(rmse_air / b_air)
    return res


def fit_baseline(name: str, feats: DatasetFeatures, net: LoadedNetwork, stride: int) -> dict[str, Any]:
    """Fit the baseline of network ``name`` on the train split; ``{}`` if its channels are absent."""
    ids = feats.ids("train")
    fl = [feats.flights[f] for f in ids]
    try:
        if name == "velocity":
            m = LinearVelocityBaseline(window_length(net.definition))
            m.fit([net.x_norm.apply(f.x) for f in fl], [f.y for f in fl], stride=stride)
            return {"model": m, "description": "least-squares linear map of the flattened window"}
        if name == "acceleration" and motor_channel(net.definition):
            m = RotorSpeedThrustBaseline(net.definition)
            m.fit(
                [f.x for f in fl],
                [f.y for f in fl],
                [f.on_ground for f in fl],
                [feats.metadata[i] for i in ids],
            )
            return {"model": m, "description": m.description(), "k": m.k, "k_t": m.k_t}
        if name == "acceleration":
            m = ThrustCurveBaseline(net.definition)
            m.fit(
                [f.x for f in fl],
                [f.y for f in fl],
                [f.on_ground for f in fl],
                [feats.metadata[i] for i in ids],
            )
            return {
                "model": m,
                "description": f"static thrust curve k_T (d(c) V)^2, k_T = {m.k_t:.4g} N/V^2, attitude, mass",
            }
        if motor_channel(net.definition):
            m = MotorThresholdBaseline(net.definition)
            m.fit([f.x for f in fl], [f.on_ground for f in fl])
            return {"model": m, "description": f"mean {m.channel} < {m.threshold:.6g}"}
        m = CommandThresholdBaseline(net.definition)
        m.fit([f.x for f in fl], [f.on_ground for f in fl])
        return {"model": m, "description": f"mean ESC command < {m.threshold:.4f}"}
    except FlightLogError as exc:
        return {"model": None, "description": f"unavailable: {exc}"}


# ------------------------------------------------------------------------------------ report
def format_metrics(metrics: dict[str, Any]) -> str:
    """The table ``aio train`` prints."""
    lines = []
    for name, m in metrics["networks"].items():
        if "network" not in m:
            lines.append(f"{name}: {m.get('note', 'no figures')}")
            continue
        head = (
            f"{name} (test flights {', '.join(m['test_flights'])}; {m['samples']} steps, "
            f"{m['samples_in_air']} in the air)"
        )
        lines.append(head)
        subs = m.get("substitutes") or {}
        extra = []
        if subs:
            extra.append("substitutes " + ", ".join(f"{k}={v}" for k, v in subs.items()))
        if m.get("targets") and "truth." not in str(m["targets"]).split(",")[0]:
            extra.append(f"targets {m['targets']}")
        if m.get("init"):
            extra.append(f"fine-tuned from {m['init']['models']}")
        if m.get("train_minutes") is not None:
            extra.append(f"{m['train_minutes']:.2f} min of train flights")
        if extra:
            lines.append("  " + "; ".join(extra))
        bname = "baseline: " + str(m.get("baseline"))
        if name in ("velocity", "acceleration"):
            key = "mae" if name == "velocity" else "rmse"
            unit = "m/s" if name == "velocity" else "m/s^2"
            lines.append(
                f"  {key.upper()} {unit:6s}        x       y       z  |  in the air: x       y       z"
            )
            rows = [("network", m["network"])]
            if "baseline_figures" in m:
                rows.append(("baseline", m["baseline_figures"]))
            for label, fig in rows:
                a, b = fig[key], fig[f"{key}_in_air"]
                lines.append(
                    f"  {label:12s} {a['x']:7.4f} {a['y']:7.4f} {a['z']:7.4f}  |              "
                    f"{b['x']:7.4f} {b['y']:7.4f} {b['z']:7.4f}"
                )
            if "ratio_to_baseline" in m:
                a, b = m["ratio_to_baseline"], m["ratio_to_baseline_in_air"]
                lines.append(
                    f"  {'ratio':12s} {a['x']:7.3f} {a['y']:7.3f} {a['z']:7.3f}  |              "
                    f"{b['x']:7.3f} {b['y']:7.3f} {b['z']:7.3f}   (network / baseline)"
                )
        else:
            lines.append("  accuracy %   takeoff |delay| s   touchdown |delay| s   missed   spurious")
            rows = [("network", m["network"])]
            if "baseline_figures" in m:
                rows.append(("baseline", m["baseline_figures"]))
            for label, fig in rows:
                spur = sum(v["spurious_transitions"] for v in fig["per_flight"].values())

                def f(v):
                    return "   n/a" if v is None else f"{v:6.3f}"

                lines.append(
                    f"  {label:9s} {100 * fig['accuracy']:7.3f}        {f(fig['takeoff_delay_abs_mean_s'])}"
                    f"             {f(fig['touchdown_delay_abs_mean_s'])}       "
                    f"{fig['missed_events']:3d}   {spur:5d}"
                )
        lines.append(f"  {bname}")
    return "\n".join(lines)


def plot_losses(histories: dict[str, dict[str, list[float]]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(histories), figsize=(4.5 * len(histories), 3.4), squeeze=False)
    for ax, (name, h) in zip(axes[0], histories.items(), strict=True):
        ep = np.arange(1, len(h["train_loss"]) + 1)
        ax.plot(ep, h["train_loss"], label="train")
        ax.plot(ep, h["val_loss"], label="validation")
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_title(name)
        ax.grid(True, alpha=0.3)
        ax.legend()
    axes[0][0].set_ylabel("loss (standardised MSE / cross-entropy)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return write_bytes_atomic(path, buf.getvalue())


# ---------------------------------------------------------------------- definitions and init
def channel_names_short(defn: dict[str, Any]) -> list[str]:
    """The channel names of a definition (one per channel, not per column)."""
    return [ch["name"] for ch in defn["inputs"]]


def _target_sources(feats: DatasetFeatures) -> str:
    """``"truth.acceleration (6 flights)"`` or a list of the sources the flights' targets came from."""
    counts: dict[str, int] = {}
    for meta in feats.metadata.values():
        t = meta.get("targets")
        if not t:  # a feature cache written before the sources were recorded
            key = "not recorded in the feature cache (--no-cache to recompute)"
        else:
            key = f"{t.get('target', '?')}, on-ground {t.get('on_ground', '?')}"
        counts[key] = counts.get(key, 0) + 1
    return "; ".join(f"{k} ({n} flight{'s' if n != 1 else ''})" for k, n in sorted(counts.items()))


def _init_origin(net: LoadedNetwork) -> dict[str, Any]:
    ds = net.info.get("dataset") or {}
    return {"dataset": ds.get("path"), "manifest_hash": ds.get("manifest_hash")}


def _definition_difference(a: dict[str, Any], b: dict[str, Any]) -> str:
    """What differs between two feature definitions, in one phrase."""
    parts = []
    for key in ("rate_hz", "window_s", "target"):
        if a.get(key) != b.get(key):
            parts.append(f"{key} {a.get(key)} vs {b.get(key)}")
    ca, cb = channel_names(a) if _valid(a) else [], channel_names(b) if _valid(b) else []
    if ca != cb:
        parts.append(f"inputs [{', '.join(channel_names_short(a))}] vs [{', '.join(channel_names_short(b))}]")
    elif a.get("inputs") != b.get("inputs"):
        src_a = [f"{c['stream']}.{c['field']}" for c in a["inputs"]]
        src_b = [f"{c['stream']}.{c['field']}" for c in b["inputs"]]
        parts.append(f"sources [{', '.join(src_a)}] vs [{', '.join(src_b)}]")
    if (a.get("substitutes") or {}) != (b.get("substitutes") or {}):
        parts.append(f"substitutes ({describe_substitutes(a)}) vs ({describe_substitutes(b)})")
    return "; ".join(parts) or "details differ"


def _valid(defn: dict[str, Any]) -> bool:
    try:
        channel_names(defn)
    except (KeyError, TypeError):
        return False
    return True


def resolve_definitions(cfg: TrainConfig) -> tuple[dict[str, dict[str, Any]], dict[str, LoadedNetwork]]:
    """Each network's feature definition (defaults with ``cfg.features`` substituted, or the init
    model's) and, with ``cfg.init``, the loaded init networks; :class:`TrainError` on a mismatch."""
    definitions: dict[str, dict[str, Any]] = {}
    inits: dict[str, LoadedNetwork] = {}
    for name in cfg.nets:
        try:
            defn = apply_substitutes(get_definition(NETWORKS[name].definition), cfg.features)
        except FeatureError as exc:
            raise TrainError(f"--features: {exc}") from None
        if cfg.init is not None:
            folder = Path(cfg.init)
            if not folder.is_dir():
                raise TrainError(f"{folder}: no such model folder (--init)")
            if not (folder / f"{name}.json").exists():
                raise TrainError(f"{folder}: no {name} network to fine-tune from (--init; --nets {name})")
            init = load_network(folder, name)
            if cfg.features and init.definition != defn:
                raise TrainError(
                    f"{folder / (name + '.json')}: the {name} network to fine-tune reads other features "
                    f"than --features gives ({_definition_difference(init.definition, defn)}); "
                    "fine-tuning keeps the feature definition: give its substitutes or none"
                )
            defn = copy.deepcopy(init.definition)
            inits[name] = init
        definitions[name] = defn
    return definitions, inits


def _check_architecture(name: str, init: LoadedNetwork, arch: dict[str, Any], folder: str | None) -> None:
    have = init.info.get("architecture") or {}
    if have != arch:
        raise TrainError(
            f"{Path(str(folder)) / (name + '.json')}: architecture {have} does not match this run's {arch} "
            "(--init needs the same network and input width)"
        )


# ------------------------------------------------------------------------------------- train
def check_training(
    dataset: str | Path, cfg: TrainConfig
) -> tuple[dict[str, dict[str, Any]], dict[str, LoadedNetwork], Dataset]:
    """What :func:`train` checks before any work (networks, epochs, fraction, ``--features``,
    ``--init``, device, the dataset's train and validation splits), raising one-line errors;
    parses ``cfg.features`` in place. Returns the feature definitions, the networks to start from
    and the dataset."""
    unknown = [n for n in cfg.nets if n not in NETWORKS]
    if unknown or not cfg.nets:
        raise TrainError(f"unknown network(s) {unknown} (have {', '.join(NETWORKS)})")
    if cfg.epochs < 1 or cfg.batch_size < 1 or not cfg.stride_s > 0:
        raise ValidationError("epochs, batch size and stride must be positive")
    if not 0.0 < cfg.train_fraction <= 1.0:
        raise ValidationError(f"train fraction must be in (0, 1], got {cfg.train_fraction}")
    cfg.features = parse_substitutes(cfg.features)
    definitions, inits = resolve_definitions(cfg)
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise TrainError("--device cuda: torch sees no CUDA device on this machine")
    ds = Dataset.open(dataset, verify=False)
    splits = ds.splits
    for need in ("train", "val"):
        if not splits.get(need):
            raise TrainError(f"{ds.root}: the manifest has no '{need}' flight (splits: {sorted(splits)})")
    return definitions, inits, ds


def train(
    dataset: str | Path,
    out: str | Path,
    cfg: TrainConfig | None = None,
    log: Callable[[str], None] = print,
    progress: bool = True,
) -> dict[str, Any]:
    """Train the configured networks on ``dataset`` into the folder ``out``; returns the metrics."""
    cfg = cfg or TrainConfig()
    definitions, inits, ds = check_training(dataset, cfg)
    torch.set_num_threads(cfg.threads or os.cpu_count() or 1)
    torch.use_deterministic_algorithms(True, warn_only=True)
    splits = ds.splits
    out = make_folder(out)
    mhash = manifest_hash(ds)
    dataset_info = {"path": str(Path(dataset).resolve()), "manifest_hash": mhash}
    metrics: dict[str, Any] = {
        "dataset": dataset_info,
        "splits": {k: sorted(v) for k, v in splits.items()},
        "config": cfg.to_dict(),
        "networks": {},
    }
    histories = {}
    for name in cfg.nets:
        spec = NETWORKS[name]
        defn = definitions[name]
        init = inits.get(name)
        t0 = time.perf_counter()
        feats = dataset_features(ds, defn, cache=cfg.cache)
        log(
            f"{name}: features of {len(feats.flights)} flights "
            f"{'from the cache' if feats.from_cache else 'computed'} in {time.perf_counter() - t0:.1f} s"
            + (f" ({feats.cache_path})" if feats.cache_path else "")
        )
        train_ids, val_ids = feats.ids("train"), feats.ids("val")
        sources = _target_sources(feats)
        log(
            f"{name}: inputs {', '.join(channel_names_short(defn))} ({describe_substitutes(defn)}); "
            f"targets from {sources}"
        )
        if init is not None:
            xn, yn = init.x_norm, init.y_norm
        else:
            xn = Normaliser.fit([feats.flights[f].x for f in train_ids])
            regress = spec.task == "regression"
            yn = Normaliser.fit([feats.flights[f].y for f in train_ids]) if regress else None
        length = window_length(defn)
        stride = max(1, int(round(cfg.stride_s * float(defn["rate_hz"]))))
        tr = _split_arrays(feats, train_ids, xn, yn, length, stride, cfg.train_fraction)
        va = _split_arrays(feats, val_ids, xn, yn, length, stride)
        in_ch = tr.x.shape[1]
        if init is not None:
            _check_architecture(name, init, spec.architecture(in_ch), cfg.init)
        n_params = parameter_count(spec.build(in_ch))
        train_minutes = len(tr.x) / float(defn["rate_hz"]) / 60.0
        log(
            f"{name}: {spec.module.__name__}, {in_ch} input channels x {length} steps, "
            f"{n_params} parameters; "
            f"{len(tr.ends)} train / {len(va.ends)} val windows ({train_minutes:.2f} min of train flights"
            + (f", first {cfg.train_fraction:g} of each" if cfg.train_fraction < 1.0 else "")
            + ")"
            + (f"; fine-tuned from {cfg.init}" if init is not None else "")
        )
        model, info = fit_network(
            name, tr, va, in_ch, cfg, log=log, progress=progress, init=None if init is None else init.module
        )
        info["parameters"] = n_params
        info["train_minutes"] = train_minutes
        info["init"] = (
            None if init is None else {"models": str(Path(cfg.init).resolve()), **_init_origin(init)}
        )
        histories[name] = info["history"]
        training = {"config": cfg.to_dict(), **{k: v for k, v in info.items() if k != "history"}}
        training["history"] = info["history"]
        save_network(out, name, model, defn, xn, yn, training, dataset_info)
        net = LoadedNetwork(name, model, defn, xn, yn, spec.task, spec.output, {})
        base = fit_baseline(name, feats, net, stride)
        res = evaluate(name, net, feats, base)
        res["parameters"] = n_params
        res["training_seconds"] = info["seconds"]
        res["train_minutes"] = train_minutes
        res["substitutes"] = dict(defn.get("substitutes") or {})
        res["targets"] = sources
        res["init"] = info["init"]
        for key in ("k", "k_t"):
            if base.get(key) is not None:
                res[f"baseline_{key}"] = base[key]
        metrics["networks"][name] = res
    plot_losses(histories, out / "loss_curves.png")
    write_json_atomic(out / "metrics.json", metrics)
    log(format_metrics(metrics))
    log(f"wrote {out}: {', '.join(f'{n}.pt' for n in cfg.nets)}, metrics.json, loss_curves.png")
    return metrics
