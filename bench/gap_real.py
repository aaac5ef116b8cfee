"""The gap diagnosis (``eval.gap.diagnose``, what ``aio gap`` runs) on the shared real logs: the
must-shows of issue 17, printed as they come out.

    python bench/gap_real.py [--out DIR] [--boot N] [--only crazypad,neuralfly,neuromhe]

* **CrazyPAD**: reference ``normal_flight``; diagnosed ``cut_propeller_M3_1mm`` and ``_2mm``, each
  separately (default split: held-out = every second flight by path). Printed: the calibration,
  the top cells, the claimed effects (effect, rotor label, parameters, held-out explained,
  confidence), the fitted ``rotor_thrust_loss`` of every rotor tried (claimed or not), the shrink
  on the held-out flights, why the best fit is not claimed (the attribution's thresholds against
  its z, held-out explained and share of the gap), the held-out shrink the rotor-m3 fit would give
  if it were taken (a diagnostic, not a claim), and a model-free cross-check: the per-command
  thrust loss implied by the damaged motor's share against the pooled reference (the controller
  keeps the thrusts balanced, ``(1 - f) u_k^p = u_k0^p`` with ``u_k0`` the command the sound rotor
  would need, so ``f = 1 - (s_k0 / s_k)^p`` with the shares normalised by the other rotors'; ``p``
  = 2 for the nominal model's law, 1 for the firmware's thrust-linear command; no yaw trim and no
  speed-up of the lighter-loaded motor; tip cuts of 1 and 2 mm on a 23.5 mm blade are ~0.06 and
  ~0.13 per speed by the blade-element estimate of :mod:`sim.effects.rotor_damage`). Then the
  flight-level test of :func:`flight_level_test` (each airframe, E8 and E9, against its own normal
  flights: the session-to-session spread of the trims as the noise) for the cut rotor m3 on the
  three trims and on the yaw trim alone, and for the other three rotors, and the diagnosis run per
  airframe (the cut flights of one airframe against its own normal flights), with ``com_offset``
  beside the rotor loss: its claim, and the rotors it is not told apart from
  (:attr:`eval.gap.attribute.Claim.rotor_confounded`).
  The 2 mm set's E9 files log the controller instead of the motors; their commands are the
  firmware mixer's of the controller's (:func:`flightlog.crazyflie.mixer_commands`). Measured:
  nothing claimed on either cut (best: m1, z 2.3 and 2.1 < 4); the top localised cell of the 2 mm
  cut is ``trim_yaw`` (+11.6); the yaw trim alone gives a loss on m3 of 0.104 +- 0.034 (E8) and
  0.074 +- 0.022 (E9) at 1 mm, 0.083 +- 0.034 and 0.229 +- 0.022 at 2 mm (combined 0.083 ->
  0.185): it grows with the cut on E9, not on E8. The yaw trim does not tell m3 from m1 (the same
  spin); roll and pitch would, but a CoM offset along their diagonal makes the same roll and
  pitch, and the sessions' roll and pitch trims scatter by as much: E9 alone at 2 mm claims m1,
  listed as not told apart from m3 with ``com_offset`` (ratio 0.99).
* **Neural-Fly**: reference the ``nowind`` flights; diagnosed ``35wind`` (4.2 m/s, fit split) and
  ``70wind`` (8.5 m/s, held out); the wind effect, its fitted parameters (the logs declare their
  fan speeds, so the wind candidate fits the direction and the drag gain, each flight at its own
  speed: :mod:`eval.gap.candidates.wind`), and the share of the log's own residual force ``fa``
  (``setpoint.residual_force``, N NED, over the preset's mass) that the claimed effects' force
  explains on the held-out flights:
  ``1 - sum |fa/m - d|^2 / sum |fa/m|^2`` (``d`` the claims' specific-force delta rotated to NED).
* **NeuroMHE**: reference the plain folders; diagnosed the ``_downwash`` ones (no motor stream in
  these exports: no nominal force model, so the channels are the accelerometer against the
  kinematics and the gyro, and the attribution compares each flight's strongest departure span
  with the span candidates' simulated signatures, :mod:`eval.gap.signature`); the claims, and the
  departure spans against the authors' downwash window (:data:`bench.gap_localise.AUTHORS_DOWNWASH_S`).
  Measured: ``overhead_downwash`` with its turbulence claimed on DMHE_downwash's span 12.7-22.1 s
  (the authors': 12.3-21.3 s), span signature explained 0.80 at a wake speed of 13.6 m/s (through
  the preset's model: 2 m below the source, the preset's mass and controller), shrink ratio 0.45;
  nothing held out: Baseline_samegain_downwash's strongest span, 2.4-21.8 s, covers its whole
  airborne time, so it has no outside to compare with.

Reports (``report.html``, ``report.md``, ``summary.json`` per case) go to ``--out`` (default
``/tmp/gap_real``). The real logs are read from ``$AIO_REAL_DATA`` or ``../shared/data/real``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.gap_localise import AUTHORS_DOWNWASH_S  # noqa: E402
from eval.gap.diagnose import diagnose, read_paths  # noqa: E402
from eval.gap.report import write_report  # noqa: E402
from flightlog.frames import rotate_to_inertial  # noqa: E402

ROOT = Path(os.environ.get("AIO_REAL_DATA", Path(__file__).resolve().parents[2] / "shared" / "data" / "real"))


def _short(name: str) -> str:
    return name.split("real/")[-1]


def _print_calibration(d) -> None:
    cal = d.calibration
    print(f"  calibration ({cal.method}):")
    for k, p in cal.params.items():
        ci = p.get("ci")
        ci_s = f" [{ci[0]:.4g}, {ci[1]:.4g}]" if ci else ""
        std = p.get("std")
        std_s = "-" if std is None else f"{std:.3g}"
        print(f"    {k:22s} {p['value']:.4g} {p['unit']}  (bootstrap std {std_s}{ci_s})")
    for k, v in cal.not_fitted.items():
        print(f"    not fitted {k}: {v}")


def _print_common(d, top: int = 5) -> None:
    loc = d.localisation
    if loc is not None:
        print(f"  localisation: {len(loc.cells)} cells, {len(loc.claimed())} above {loc.threshold:g}")
        for c in loc.cells[:top]:
            print(f"    {c.score:+7.1f} {c.channel:20s} {c.phase:8s} {c.regime:16s} {c.band}")
    at = d.attribution
    if at is None:
        print("  attribution: " + "; ".join(n for n in d.notes if "attribution" in n))
    else:
        if at.skipped:
            print("  candidates not tried: " + "; ".join(f"{k} ({v})" for k, v in at.skipped.items()))
        print(f"  attribution channels: {', '.join(at.channels) or '-'}")
        for c in at.claims:
            ps = ", ".join(
                f"{k} = {v:.4g}"
                + (f" [{c.param_ci[k][0]:.3g}, {c.param_ci[k][1]:.3g}]" if k in c.param_ci else "")
                for k, v in c.params.items()
            )
            print(
                f"  CLAIM {c.effect} rotor {c.rotor}: {ps}; held-out explained {c.heldout_explained:.3f}, "
                f"confidence {c.confidence:.2f}, decided by {', '.join(c.decided_by) or '-'}, "
                f"runner-up {c.runner_up}"
            )
        if not at.claims:
            print("  nothing claimed")
        print(f"  unexplained: {at.unexplained}")
    sh = d.shrink
    print(f"  shrink ({sh.get('metric')}):")
    print(f"    before {sh.get('before')}, after {sh.get('after')}, ratio {sh.get('ratio')}")
    per = d.shrink_per_channel
    if per:
        on = ", ".join(f"{r['channel']} {r['before']:.2f} -> {r['after']:.2f}" for r in per if r["acts"])
        off = ", ".join(f"{r['channel']} {r['before']:.2f}" for r in per if not r["acts"] and r["before"] > 1)
        print(f"    per channel, where the claims act: {on or 'none'}")
        print(f"    above the noise where they do not: {off or 'none'}")


def _share_implied_loss(d, label: str, p: float = 2.0) -> list[float]:
    """Per-input thrust loss implied by the share of the motor labelled ``label`` (module
    docstring), the thrust taken as ``u^p`` of the input: ``1 - rel^-p``."""
    model = d.calibration.model
    if model is None or d.rotors is None:
        return []
    from eval.gap.rotors import log_labels

    out = []
    for r in d.fit + d.heldout:
        labels = log_labels(r.flight)[0]
        if label not in labels:
            continue
        k = labels.index(label)
        sh = []
        for i in range(len(labels)):
            c = r.channels.get(f"motor_share_m{i + 1}")
            if c is None:
                break
            sh.append(float(np.mean(c.measured[c.valid])))
        if len(sh) != len(labels):
            continue
        ratio = np.asarray(sh) / np.asarray(model.motor_share)
        rel = ratio[k] / np.mean(np.delete(ratio, k))
        out.append(float(1.0 - rel**-p))
    return out


def _flight_means(flight, model, rotor: int) -> tuple[np.ndarray, np.ndarray]:
    """``(s, d)``: the flight's mean trims (3: roll, pitch, yaw) over their valid samples, and
    the mean ``rotor_thrust_loss`` delta of those channels per unit loss of simulator rotor
    ``rotor`` (the candidate's own signature, evaluated on this flight)."""
    from eval.gap.candidates import CANDIDATES
    from eval.gap.channels_rot import TRIM_CHANNELS
    from eval.gap.replay import replay

    res = replay(flight, model, list(TRIM_CHANNELS))
    cand = CANDIDATES["rotor_thrust_loss"]
    s, dd = [], []
    for c in TRIM_CHANNELS:
        ch = res.channels[c]
        d1 = cand.delta(flight, model, ch.t, {"thrust_loss": 1.0}, rotor)[c]
        s.append(float(np.mean(ch.measured[ch.valid])))
        dd.append(float(np.mean(d1[ch.valid])))
    return np.asarray(s), np.asarray(dd)


def flight_level_test(
    refs, diag, vehicle: str = "crazyflie", label: str = "m3", only: str | None = None
) -> dict:
    """The flight-level test of a rotor loss on the trims, per airframe
    (``metadata["airframe"]``: CrazyPAD's two Crazyflies, E8 and E9): each flight's mean shares
    against the mean of its own airframe's reference flights; the loss ``f`` of each flight the
    least-squares fit of the candidate's mean share delta (4 shares, equal weights) to that
    difference; the null the same fit of each reference flight against the other reference flights
    of its airframe (leave one out: the session-to-session spread of a sound vehicle, battery
    placement and motor state included), its single-flight standard deviation ``sd0 = sd_loo
    sqrt((n - 1) / n)``; ``z = mean f / (sd0 sqrt(1 / n_cut + 1 / n_ref))`` per airframe. ``sd0``
    is estimated from ``n_ref`` flights, so ``z`` is a Student t with ``n_ref - 1`` degrees of
    freedom: its one-sided p and the normal deviate of that p (``z_eq``, what the attribution's
    ``z >= 4`` means for a known noise) are given too, and ``z_eq`` is combined over the
    airframes (Stouffer, weights ``1 / se``); ``combined_loss`` is the inverse-variance mean.
    ``only``: fit on that one trim (``"trim_yaw"``: the rotor's torque, which a battery seated
    otherwise does not move) instead of the three."""
    from eval.gap.channels_rot import TRIM_CHANNELS
    from eval.gap.diagnose import _with_vehicle
    from eval.gap.replay import fit_nominal
    from eval.gap.rotors import rotor_map
    from sim.vehicle import load_vehicle

    refs = [_with_vehicle(r, vehicle) for r in refs]
    diag = [_with_vehicle(r, vehicle) for r in diag]
    model = fit_nominal([r.flight for r in refs], vehicle=vehicle)
    veh = load_vehicle(vehicle)
    f0 = refs[0].flight
    rotor = rotor_map(f0, veh).labels.index(label)
    out: dict = {"airframes": {}}
    keep = np.array([only is None or c == only for c in TRIM_CHANNELS], float)
    num = den = 0.0
    zs: list[tuple[float, float]] = []
    for unit in sorted({r.flight.metadata.get("airframe") for r in refs} - {None}):
        R = [_flight_means(r.flight, model, rotor) for r in refs if r.flight.metadata.get("airframe") == unit]
        C = [
            (x.name.split("/")[-1], *_flight_means(x.flight, model, rotor))
            for x in diag
            if x.flight.metadata.get("airframe") == unit and "esc" in x.flight
        ]
        if len(R) < 3 or not C:
            continue
        S = np.array([x[0] for x in R])
        s0 = S.mean(axis=0)

        def fit(sv, dv, base):
            return float(np.dot(keep * dv, sv - base) / np.dot(keep * dv, dv))

        loo = [fit(S[i], R[i][1], np.delete(S, i, 0).mean(axis=0)) for i in range(len(R))]
        n = len(R)
        sd0 = float(np.std(loo, ddof=1) * np.sqrt((n - 1) / n))
        fc = [fit(sv, dv, s0) for _, sv, dv in C]
        se = sd0 * np.sqrt(1.0 / len(fc) + 1.0 / n)
        z = float(np.mean(fc) / se)
        p_one = float(stats.t.sf(z, n - 1))
        z_eq = float(stats.norm.isf(p_one))
        out["airframes"][unit] = {
            "n_ref": n, "reference_loo": loo, "sd_single_flight": sd0, "flights": [c[0] for c in C],
            "loss": fc, "mean_loss": float(np.mean(fc)), "se": float(se), "z": z,
            "p_one_sided": p_one, "z_eq": z_eq,
            "mean_share_change": (np.mean([c[1] for c in C], axis=0) - s0).tolist(),
            "labels": list(TRIM_CHANNELS),
        }  # fmt: skip
        num += np.mean(fc) / se**2
        den += 1.0 / se**2
        zs.append((z_eq, 1.0 / se))
    if den > 0:
        out["combined_loss"] = float(num / den)
        out["combined_z"] = float(num / den * np.sqrt(den))
        w = np.array([x[1] for x in zs])
        out["combined_z_eq"] = float(np.dot(w, [x[0] for x in zs]) / np.sqrt(np.dot(w, w)))
    return out


def _print_flight_level(fl: dict, label: str = "m3") -> None:
    for unit, a in fl["airframes"].items():
        ch = ", ".join(f"{lab} {x:+.4f}" for lab, x in zip(a["labels"], a["mean_share_change"], strict=True))
        print(
            f"    airframe {unit}: {len(a['loss'])} cut flights against {a['n_ref']} normal ones: "
            f"rotor {label} loss per flight {np.round(a['loss'], 3).tolist()}, "
            f"mean {a['mean_loss']:.3f} +- {a['se']:.3f}, z {a['z']:.2f} "
            f"(t, {a['n_ref'] - 1} dof: one-sided p {a['p_one_sided']:.2g}, z_eq {a['z_eq']:.2f}); "
            f"normal flights (leave one out) {np.round(a['reference_loo'], 3).tolist()}, one flight's sd "
            f"{a['sd_single_flight']:.3f}; mean share change {ch}"
        )
    if "combined_z" in fl:
        print(
            f"    combined over the airframes: loss {fl['combined_loss']:.3f}, z {fl['combined_z']:.2f} "
            f"(z_eq {fl['combined_z_eq']:.2f})"
        )


def _print_refusal(d, rows) -> None:
    """Why the best rotor_thrust_loss fit is not claimed (the attribution's thresholds), and the
    held-out shrink the fit of rotor m3 would give if it were taken (a diagnostic, not a claim)."""
    at = d.attribution
    th = at.thresholds
    best = max(rows, key=lambda t: t["heldout_explained"])
    if not any(c.effect == "rotor_thrust_loss" for c in at.claims):
        fails = []
        if best["z"] < th["z_min"]:
            fails.append(f"z {best['z']:.2f} < {th['z_min']:g}")
        if best["heldout_explained"] < th["min_explained"]:
            fails.append(f"held-out explained {best['heldout_explained']:.3f} < {th['min_explained']:g}")
        if best["heldout_share"] < th["min_share"]:
            fails.append(f"share of the gap {best['heldout_share']:.3f} < {th['min_share']:g}")
        print(f"  not claimed (best rotor {best['rotor']}): " + ("; ".join(fails) or "-"))
    m3 = next((t for t in rows if t.get("rotor") == "m3"), None)
    if m3 is None or not d.heldout:
        return
    from eval.gap.attribute import Claim, shrink, subtract

    cl = Claim(
        "rotor_thrust_loss", dict(m3["params"]), "m3", m3["rotor_index"], m3["heldout_explained"],
        float("nan"), {}, [], None,
    )  # fmt: skip
    after = subtract(d.heldout, [cl], d.calibration.model)
    for metric in ("excess_rms", "rms"):
        sh = shrink(d.heldout, after, channels=list(at.channels), reference=d.references, metric=metric)
        print(
            f"  held-out shrink with the m3 fit taken (not claimed), {metric}: before {sh['before']:.3f}, "
            f"after {sh['after']:.3f}, ratio {sh['ratio']:.3f}"
        )


def crazypad(out: Path, boot: int) -> None:
    root = ROOT / "crazypad"
    refs, _ = read_paths([root / "normal_flight"], "--reference")
    for cut in ("1mm", "2mm"):
        t0 = time.time()
        diag_f, _ = read_paths([root / f"cut_propeller_M3_{cut}"])
        d = diagnose(
            [root / f"cut_propeller_M3_{cut}"],
            [root / "normal_flight"],
            "crazyflie",
            flights=(diag_f, refs),
            n_boot=boot,
            attribution_boot=boot,
        )
        print(f"CrazyPAD cut {cut} (reference normal_flight, {len(refs)} flights)")
        print(f"  split: {d.split.note}; excluded {len(d.split.excluded)} (no motor columns)")
        if d.rotors is not None:
            print(f"  rotor labels (sim index -> log): {d.rotors.labels}")
        if cut == "1mm":
            _print_calibration(d)
        _print_common(d)
        at = d.attribution
        if at is not None:
            rows = [t for t in at.tried if t.get("effect") == "rotor_thrust_loss" and t.get("step") == 1]
            for t in rows:
                print(
                    f"    tried rotor_thrust_loss rotor {t.get('rotor')}: thrust_loss "
                    f"{t['params']['thrust_loss']:.3f}, fit explained {t['fit_explained']:.3f}, "
                    f"held-out explained {t['heldout_explained']:.3f}, share of the gap "
                    f"{t['heldout_share']:.3f}, z {t['z']:.2f}"
                )
            if not rows:
                why = at.skipped.get("rotor_thrust_loss", "not in the candidate library")
                print(f"    rotor_thrust_loss not fitted: {why}")
            else:
                _print_refusal(d, rows)
        for p, what in ((2.0, "thrust ~ command^2"), (1.0, "thrust ~ command, the firmware's law")):
            implied = _share_implied_loss(d, "m3", p)
            if implied:
                print(
                    f"  cross-check, per-command thrust loss implied by the m3 share ({what}; no yaw trim, "
                    f"pooled reference): median {np.median(implied):.3f} "
                    f"(per flight {np.round(implied, 3).tolist()})"
                )
        fl = flight_level_test(refs, diag_f)
        print(
            "  flight-level test (each airframe against its own normal flights; "
            "the candidate's trim signature):"
        )
        _print_flight_level(fl)
        print("  the same on the yaw trim alone (the rotor's torque; a battery seated otherwise leaves it):")
        _print_flight_level(flight_level_test(refs, diag_f, only="trim_yaw"))
        others = []
        for lab in ("m1", "m2", "m4"):
            o = flight_level_test(refs, diag_f, label=lab)
            per = ", ".join(
                f"{u} {a['mean_loss']:+.3f} (z_eq {a['z_eq']:.2f})" for u, a in o["airframes"].items()
            )
            others.append(
                f"{lab}: {per}"
                + (f", combined z_eq {o['combined_z_eq']:.2f}" if "combined_z_eq" in o else "")
            )
        print("    the same test on the other rotors: " + "; ".join(others))
        for unit in sorted({x.flight.metadata.get("airframe") for x in diag_f if "esc" in x.flight} - {None}):
            du = diagnose(
                [], [], "crazyflie",
                flights=(
                    [x for x in diag_f if x.flight.metadata.get("airframe") == unit],
                    [x for x in refs if x.flight.metadata.get("airframe") == unit],
                ),
                n_boot=boot, attribution_boot=boot, candidates=["rotor_thrust_loss", "com_offset"],
            )  # fmt: skip
            at_u = du.attribution
            rows_u = (
                [t for t in at_u.tried if t.get("step") == 1 and t["effect"] == "rotor_thrust_loss"]
                if at_u is not None
                else []
            )
            tried = "; ".join(
                f"{t['rotor']} {t['params']['thrust_loss']:.3f} "
                f"(held-out explained {t['heldout_explained']:.3f}, "
                f"share {t['heldout_share']:.3f}, z {t['z']:.2f})"
                for t in rows_u
                if t["params"]["thrust_loss"] > 0
            )
            claims = (
                ", ".join(
                    f"{c.effect} {c.rotor or ''} {c.params}"
                    + "".join(
                        f" (not told apart from {x['rotor']} with {x['with']}: ratio {x['ratio']:.2f})"
                        for x in c.rotor_confounded
                    )
                    for c in at_u.claims
                )
                if at_u
                else ""
            )
            sh = du.shrink
            print(
                f"  airframe {unit} alone ({len(du.fit)} fit, {len(du.heldout)} held out, reference its own "
                f"{len(du.references)} normal flights): "
                f"{'CLAIM ' + claims if claims else 'nothing claimed'}; "
                f"tried {tried or '-'}; shrink ratio {sh.get('ratio')}"
            )
        write_report(d, out / f"crazypad_{cut}")
        print(f"  ({time.time() - t0:.0f} s; report {out / f'crazypad_{cut}'})\n")


def _fa_explained(d) -> float | None:
    at = d.attribution
    model = d.calibration.model
    if at is None or not at.claims or model is None:
        return None
    from eval.gap.attribute import subtract
    from eval.gap.replay import attitude

    after = subtract(d.heldout, at.claims, model)
    num = den = 0.0
    for rb, ra in zip(d.heldout, after, strict=True):
        f = rb.flight
        if "setpoint" not in f or "residual_force" not in f["setpoint"].fields:
            continue
        ch = [rb.channels.get(f"specific_force_{a}") for a in "xyz"]
        ca = [ra.channels.get(f"specific_force_{a}") for a in "xyz"]
        if any(c is None for c in ch + ca):
            continue
        t = ch[0].t
        delta_b = np.stack([ch[i].residual - ca[i].residual for i in range(3)], 1)
        d_ned = rotate_to_inertial(attitude(f, t), delta_b)
        sp = f["setpoint"]
        raw = np.asarray(sp.fields["residual_force"], float)
        fa = np.stack([np.interp(t, sp.t, raw[:, i]) for i in range(3)], 1)
        fa = fa / (model.mass or 1.0)
        valid = ch[0].valid
        num += float(np.sum((fa[valid] - d_ned[valid]) ** 2))
        den += float(np.sum(fa[valid] ** 2))
    return 1.0 - num / den if den > 0 else None


def neuralfly(out: Path, boot: int) -> None:
    t0 = time.time()
    root = ROOT / "neural-fly"
    refs, _ = read_paths(sorted(root.glob("*_nowind.csv")), "--reference")
    diag_f, _ = read_paths(sorted(root.glob("*_35wind.csv")) + sorted(root.glob("*_70wind.csv")))
    d = diagnose(
        [], [], "neural-fly", flights=(diag_f, refs), heldout=["_70wind"], n_boot=boot, attribution_boot=boot
    )
    print("Neural-Fly (reference nowind; fit 35wind = 4.2 m/s; held out 70wind = 8.5 m/s)")
    _print_calibration(d)
    _print_common(d)
    fa = _fa_explained(d)
    print(
        "  share of the log's residual force fa explained on the held-out flights: "
        + (f"{fa:.3f}" if fa is not None else "- (no claim with a force delta)")
    )
    write_report(d, out / "neuralfly")
    print(f"  ({time.time() - t0:.0f} s; report {out / 'neuralfly'})\n")


def neuromhe(out: Path, boot: int) -> None:
    t0 = time.time()
    root = ROOT / "neuromhe-px4"
    dirs = sorted(p for p in root.iterdir() if p.is_dir())
    refs, _ = read_paths([p for p in dirs if not p.name.endswith("_downwash")], "--reference")
    dw, _ = read_paths([p for p in dirs if p.name.endswith("_downwash")])
    d = diagnose([], [], "neuromhe", flights=(dw, refs), n_boot=boot, attribution_boot=boot)
    print(f"NeuroMHE ({len(refs)} plain flights as reference, {len(dw)} downwash flights)")
    _print_calibration(d)
    _print_common(d)
    for n in d.notes:
        if "span" in n:
            print(f"  note: {n}")
    for t in d.attribution.tried if d.attribution else []:
        ps = ", ".join(f"{k} {v:.3g}" for k, v in t["params"].items())
        print(
            f"  tried {t['effect']} ({ps}): span signature explained, fit {t['fit_explained']:.3f}, "
            f"held out {t['heldout_explained']:.3f}; cells {'; '.join(t['decided_by'])}"
        )
    loc = d.localisation
    for r in d.fit + d.heldout:
        folder = r.name.rstrip("/").split("/")[-1]
        win = AUTHORS_DOWNWASH_S.get(folder)
        t0f = r.flight.t_start
        mine = [s for s in (loc.spans if loc else []) if s.flight == r.name]
        spans = sorted(mine, key=lambda s: -s.peak)[:5]
        print(
            f"  {folder}: authors' downwash window "
            + (f"{win[0]:.1f}-{win[1]:.1f} s" if win else "not given")
            + f"; {len(spans)} strongest spans:"
        )
        for s in spans:
            a, b = s.t_start - t0f, s.t_end - t0f
            extra = ""
            if win:
                inter = max(0.0, min(b, win[1]) - max(a, win[0]))
                share_in, cover = inter / (b - a), inter / (win[1] - win[0])
                extra = f", {share_in:.0%} inside the window, covers {cover:.0%} of it"
            print(f"    {s.channel:16s} {s.band:5s} {a:6.1f}-{b:6.1f} s (peak {s.peak:.0f}{extra})")
    write_report(d, out / "neuromhe")
    print(f"  ({time.time() - t0:.0f} s; report {out / 'neuromhe'})\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="/tmp/gap_real")
    ap.add_argument("--boot", type=int, default=30, help="bootstrap resamples (calibration, attribution)")
    ap.add_argument("--only", default="crazypad,neuralfly,neuromhe")
    a = ap.parse_args()
    if not ROOT.is_dir():
        raise SystemExit(f"real logs not found at {ROOT}")
    out = Path(a.out)
    for name in a.only.split(","):
        {"crazypad": crazypad, "neuralfly": neuralfly, "neuromhe": neuromhe}[name.strip()](out, a.boot)


if __name__ == "__main__":
    main()
