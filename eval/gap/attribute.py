"""Attribute a gap to candidate effects: fit, held-out score, forward selection, bootstrap, shrink.

Input: the replayed channels (:func:`eval.gap.replay.replay`) of a *fit* split and a *held-out*
split of the diagnosed flights, the calibrated nominal model, optionally *reference* flights known
to be nominal, and the candidate effects (:data:`eval.gap.candidates.CANDIDATES`; a
:class:`~eval.gap.candidates.base.Candidate`'s ``delta`` is the change of each channel's measured
value the effect causes, so the part of the residual it explains).

Noise and weighting
-------------------
Each channel's residual and delta are divided by the channel's noise ``sigma_c`` so that channels
of different units add up (a weighted sample has unit noise variance):

* with reference flights: the std of the reference flights' residual on their valid samples,
  pooled over the flights (flight-to-flight offsets count as noise);
* without: the fit split's residual after a robust high-pass -- minus its running median over
  1 s -- then ``1.4826 MAD`` (the std of Gaussian noise); a slow gap (a bias, a thrust loss) is
  not counted as noise, coloured noise slower than 1 s is (so the noise floor is then low and
  the share of the gap explained, below, conservative).

Only the valid samples of a channel (:attr:`ChannelResidual.valid`) are compared. A channel that
declares a slow sensor drift (:attr:`eval.gap.replay.Channel.drift_s`: ``baro_height``, the
barometer's own bias wandering per power-up) is compared after a zero-phase high-pass at
``1 / drift_s`` Hz (:func:`detrend`), applied alike to its residual, to every delta and in the
noise estimate and the shrink (:func:`compared_residual`): the drift is a nuisance, and a
generalised least squares under it would whiten the residual by about that high-pass. Left in,
it inflated the barometer's noise (0.14 m against the sensor's white 0.1 m) and the standard
error of a lag's fit by its flight-long correlation.

Band-power comparison (a hook)
------------------------------
An effect whose delta has a phase the log cannot fix (a rotor imbalance: a vibration at the rotor
frequency) declares ``compare`` (a :class:`BandPower`, a ``(lo, hi)`` or ``(lo, hi, window_s)``
tuple or a ``{"lo", "hi", "window_s"}`` mapping; attribute ``compare`` or ``band`` of the
candidate). Each of its channels is then compared as *band power*: the residual and the delta are
band-passed (:func:`eval.gap.localise.band_filter`) and their mean square taken per window of
``window_s``; the compared element is ``(P_res,w - P_noise) / sd`` against ``P_delta,w / sd``, with
``P_noise`` and ``sd`` the mean and std of the window power of the reference residual (without
references: white noise of the high-pass ``sigma_c``: ``P_noise = sigma^2 2 B / fs``,
``sd = P_noise / sqrt(B W)``). The power of independent signals adds, so subtracting the delta's
power is the linear operation the selection needs. Such a channel is named
``"<channel>@<lo>-<hi>Hz_power"`` in :attr:`Attribution.channels`.

Fit
---
On the fit split, per candidate and (``per_rotor``) per rotor, ``theta`` minimises the weighted
squared difference between residual and delta over the candidate's channels, within the
:class:`ParamSpec` bounds: candidates flagged ``linear`` by a bounded linear least squares
(:func:`scipy.optimize.lsq_linear` on the Cholesky factor of the normal equations, which are summed
per bootstrap unit; the basis ``delta(e_j) - delta(0)`` is evaluated once), the others
(and every band-power candidate) by :func:`scipy.optimize.least_squares` (trust region reflective)
from ``initial``, from the candidate's own ``initial_theta(results, model)`` where it has one (an
attribute, or a function of that name in its module: e.g. a grid over a pendulum's length), and
from the points at 1/4 and 3/4 of the finite bounds (``n_starts``): each start a short run (a
quarter of :data:`NFEV` evaluations), the best continued up to :data:`NFEV`. Bootstrap refits start
from the full fit with :data:`BOOT_NFEV` evaluations. A candidate whose parameters have a direction
without signature on the flights moves each fit to its reported point along it
(``canonical_theta(results, theta)``, found like ``initial_theta``).

Score (held-out)
----------------
With ``y`` the weighted residual and ``d`` the weighted delta on the held-out split, the
improvement is ``dSSR = sum (y^2 - (y - d)^2)`` over the candidate's channels (zero elsewhere: the
delta is zero there). Candidates are ranked by ``dSSR`` (a channel a candidate worsens counts
against it). Two shares are reported over the *evaluation channels* ``E``: the gap's channels
(``channels`` argument, e.g. the localised ones; default: the channels some usable candidate acts
on whose fit-split residual departs from its noise -- excess energy ``sum (y^2 - 1)`` at least
``gap_z`` = 3 standard errors over ``block_s`` blocks, the standard error that of the reference
flights' blocks (nominal flights: the null), else of the fit split's own -- or all of them when
none does), plus the *signature channels* of the effects already claimed and of the step's best
candidate: those of its channels where its fit on the fit split gains at least
``SIGNATURE_FRACTION`` (5 %) of its total gain (a candidate's channel it does not act on in these
flights, e.g. the accelerometer channels of ``imu_scale_bias`` where the biases are calibrated at
rest, adds only noise to the denominators). One set per step, so every candidate of a step shares
the denominators and ranks the same by them as by ``dSSR``:

* ``heldout_explained = dSSR / SSR_E(y)``: the issue's share of the held-out residual energy,
  ``1 - SSR(residual - delta) / SSR(residual)`` (noise included, so it stays below 1 - noise share);
* ``heldout_share = dSSR / (SSR_E(y) - N_E)``: the share of the *gap* energy, the residual energy
  above its noise floor (``N_E`` the number of compared elements: each has unit noise variance);
  at most 1 (:func:`_gap_share`: where the residual left is below the noise floor, the noise being
  overestimated for these flights, the delta explains all of the gap).

Significance: ``z = dSSR / se``. With ``y = d + e`` (``e`` the held-out residual left after the
delta), ``dSSR = sum d^2 + 2 sum d e``: its random part is ``2 sum d e``, and ``se`` is the
block-robust standard error of that part, ``sqrt(n_b) std_b(2 sum_{t in b} d e)`` over blocks of
``block_s`` seconds (``SE_METHOD = "noise"``; its mean over the blocks is a bias of the fitted
delta, not noise: a delta built on a noisy prediction, as a clock shift of the mocap-derived
channels, is anti-correlated with what it leaves). The spread of the blocks' dSSR itself
(``sqrt(n_b) std(dSSR_b)``, ``SE_METHOD = "bootstrap"``) would also count how unevenly the effect
spreads over the blocks: an effect confined to a few blocks (a wake over a span, the near-floor
flow at takeoff and landing, yaw bursts) reached z ~ 2 however well it was fitted. Likewise the
spread of the held-out flights' dSSR is not counted (it is, with ``"bootstrap"``, over three or more
flights): it measures how much of the effect each flight carries, not the noise (three Neural-Fly
flights at 8.5 m/s, 56-82 % of each one's force residual explained by the fitted wind, gave z 3.7
by it against 19 by the blocks). Added: the variance that flight-to-flight
offsets of the residual add, ``4 sum_{f,c} var_c (sum_t d_{f,c,t})^2``, with ``var_c`` the variance
over flights of the per-flight mean weighted residual of channel ``c`` -- the larger of the
reference flights' and the fit split's after the candidate's fit (a constant delta fitted on the
fit flights' offsets is not an effect). Under noise alone the fitted delta is independent of the
held-out noise, so ``E[dSSR] = -sum d^2 <= 0`` and ``z`` is about standard normal below zero:
``z_min = 4`` passes with probability ~3e-5 per candidate tried.

Forward selection and claims
----------------------------
Step ``s``: every remaining candidate (and rotor) is fitted on the fit residual left after the
claims so far (their fitted deltas subtracted), scored on the held-out residual left likewise; the
best by ``dSSR`` is claimed when ``z >= z_min``, its step's ``heldout_explained >= min_explained``
and its step's share of the (original) gap energy ``>= min_share``, and -- with reference flights
-- its fitted delta improves the *reference* residual by less than ``max_reference_ratio`` (0.5)
of what it improves the held-out one, per compared element (``reference_ratio`` in ``tried``): a
structure the nominal flights share (a timing or filter mismatch of the nominal model itself) is
not a gap of the diagnosed flights; and -- a linear candidate -- its fit is not held at a bound
of its physical range that the unbounded fit would cross by more than two standard errors while
gaining more than ``PINNED_GAIN`` (10 %) more on the fit split (:func:`_pinned`, ``pinned`` in
``tried``: the residual is then not of the candidate's shape, e.g. an anemometer gain
error of -50 % and offsets of 1 m/s fitted to a turbulent wind). Else the selection stops (and after
``max_effects``).
``unexplained`` is True when nothing is claimed or the claims together
explain less than ``unexplained_below`` of the gap energy. The thresholds are calibrated on
synthetic noise (``tests/test_gap_attribute.py``: white and coloured noise with flight offsets,
several seeds, no claim), not on any real flight.

Bootstrap, confidence, confounders
----------------------------------
For each claim, ``n_boot`` resamples of the fit split's *units* (flights when there are three or
more, else ``unit_s`` long chunks of them), each refitted and re-scored on the held-out split:
``confidence`` = share of resamples in which the claimed effect and rotor has the largest
``dSSR``; ``param_ci`` = the 5-95 % percentiles of its refitted parameters. Refitting is done for
the winner and those of the ``boot_top`` best (the runner-up among them) whose ``dSSR`` is at least
a quarter of the winner's (the rest never come close: they cannot win a resample).
``runner_up``: the best candidate of another effect in the step. Per channel, both explained
shares ``dSSR_c / SSR_c`` of the step's held-out residual
(:attr:`Claim.channel_explained`, :attr:`Claim.runner_up_channel_explained`); ``decided_by``: the
channels where the claim's share exceeds the runner-up's by the most, largest first, those within
half of the largest difference (at most 3); for a per-rotor claim the same against the next best
rotor of the effect (:attr:`Claim.rotor_decided_by`).

Confounded rotors
-----------------
A per-rotor claim's rotor is told from the next best rotor by ``rotor_decided_by``; where
another candidate acts on those channels it can mimic the difference (a centre of mass moved
along the diagonal of two rotors of one spin makes the roll and pitch of either rotor's loss).
So for every linear, not per-rotor candidate acting on them, each other rotor of the claimed
effect is fitted *together* with it on the fit split (one bounded least squares,
:func:`_joint_dssr`), and the same for the claimed rotor; a rotor whose joint held-out dSSR is at
least :data:`JOINT_TIE` of the claimed rotor's is listed in :attr:`Claim.rotor_confounded` with
the candidate and the ratio: the logs do not tell those rotors apart once that candidate is
allowed. The claim keeps its rotor (the best alone); the report says which others it is not told
from.

Shrink
------
:func:`subtract` moves the claims' fitted deltas into the prediction (``predicted + delta``, so
``residual = measured - predicted - delta``; band-power claims instead scale the residual's band
part per window so its power drops by the delta's, i.e. the *measured* side is adjusted);
:func:`shrink` compares the held-out residual before and after (metric in its docstring), over
the claims' *signature channels* (:attr:`Attribution.shrink_channels`,
:func:`signature_channels`): those where subtracting a claim's fitted delta lowers the fit
split's weighted residual energy by at least ``SIGNATURE_FRACTION`` (5 %) of the claim's total
drop, decided on the fit split alone.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import linalg, ndimage
from scipy import optimize as sopt
from scipy import signal as sps

from .candidates import CANDIDATES, Candidate
from .localise import band_filter
from .phases import motor_input
from .replay import CHANNELS, ChannelResidual, ReplayResult

__all__ = [
    "Attribution",
    "BandPower",
    "Claim",
    "attribute",
    "channel_noise",
    "compared_residual",
    "detrend",
    "shrink",
    "signature_channels",
    "subtract",
]

MIN_EXPLAINED = 0.1
MIN_SHARE = 0.3
Z_MIN = 4.0
UNEXPLAINED_BELOW = 0.6
MAX_EFFECTS = 3
HIGHPASS_S = 1.0
GAP_Z = 3.0
MAX_REFERENCE_RATIO = 0.5
NFEV = 40  # function evaluations of one nonlinear fit (bootstrap refits: BOOT_NFEV from the fit)
BOOT_NFEV = 8
SIGNATURE_FRACTION = 0.05  # a signature channel's share of a claim's fit-split energy drop


# --------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------
@dataclass
class Claim:
    """One claimed effect (module docstring, "Forward selection")."""

    effect: str
    params: dict[str, float]
    rotor: str | None
    rotor_index: int | None
    heldout_explained: float
    confidence: float
    param_ci: dict[str, tuple[float, float]]
    decided_by: list[str]
    runner_up: str | None
    heldout_share: float = float("nan")  # share of the gap energy (above noise) this step explains
    z: float = float("nan")  # held-out improvement in units of its bootstrap standard error
    fit_explained: float = float("nan")
    channel_explained: dict[str, float] = field(default_factory=dict)  # dSSR_c / SSR_c, held-out
    runner_up_rotor: str | None = None
    runner_up_channel_explained: dict[str, float] = field(default_factory=dict)
    rotor_runner_up: str | None = None  # per-rotor claims: the next best rotor of the same effect
    rotor_decided_by: list[str] = field(default_factory=list)  # channels that told the rotors apart
    # per-rotor claims: the rotors not told apart from the claimed one once another candidate is
    # fitted alongside (module docstring, "Confounded rotors"): {"rotor", "with", "ratio"}
    rotor_confounded: list[dict[str, Any]] = field(default_factory=list)
    candidate: Candidate | None = field(default=None, repr=False, compare=False)

    def to_summary(self, extra: bool = False) -> dict[str, Any]:
        out: dict[str, Any] = {
            "effect": self.effect,
            "params": {k: float(v) for k, v in self.params.items()},
            "rotor": self.rotor,
            "heldout_explained": float(self.heldout_explained),
            "confidence": float(self.confidence),
        }
        if extra:
            out.update(
                rotor_index=self.rotor_index,
                param_ci={k: [float(a), float(b)] for k, (a, b) in self.param_ci.items()},
                decided_by=list(self.decided_by),
                runner_up=self.runner_up,
                heldout_share=float(self.heldout_share),
                z=float(self.z),
                rotor_confounded=[dict(c) for c in self.rotor_confounded],
            )
        return out


@dataclass
class Attribution:
    """The attribution of one diagnosis (module docstring)."""

    claims: list[Claim]
    unexplained: bool
    tried: list[dict]
    channels: list[str]
    skipped: dict[str, str] = field(default_factory=dict)  # candidate -> why it was not tried
    noise: dict[str, dict[str, Any]] = field(default_factory=dict)  # channel key -> sigma, source
    gap_share: float = 0.0  # share of the held-out gap energy the claims explain together
    heldout_explained: float = 0.0  # the same of the residual energy (noise included)
    thresholds: dict[str, float] = field(default_factory=dict)
    gap_channels: list[str] = field(default_factory=list)  # the evaluation channels (docstring)
    # the claims' signature channels, decided on the fit split (:func:`signature_channels`): the
    # channels the shrink is measured over
    shrink_channels: list[str] = field(default_factory=list)

    def to_summary(self, extra: bool = False) -> list[dict]:
        """summary.json ``attribution``: one entry per claim, ranked, keys ``effect, params,
        rotor, heldout_explained, confidence`` (``extra``: also CI, decided_by, runner-up)."""
        return [c.to_summary(extra) for c in self.claims]


@dataclass(frozen=True)
class BandPower:
    """Compare a channel as band power in ``lo..hi`` Hz per window of ``window_s`` (module
    docstring, "Band-power comparison")."""

    lo: float
    hi: float
    window_s: float = 0.5

    def key(self, channel: str) -> str:
        return f"{channel}@{self.lo:g}-{self.hi:g}Hz_power"


def compare_spec(candidate: Candidate) -> BandPower | None:
    """The candidate's band-power declaration (``compare`` or ``band`` attribute), or None."""
    spec = getattr(candidate, "compare", None)
    if spec is None:
        spec = getattr(candidate, "band", None)
    if spec is None or spec == "raw":
        return None
    if isinstance(spec, BandPower):
        return spec
    if isinstance(spec, Mapping):
        return BandPower(float(spec["lo"]), float(spec["hi"]), float(spec.get("window_s", 0.5)))
    if hasattr(spec, "lo") and hasattr(spec, "hi"):
        return BandPower(float(spec.lo), float(spec.hi), float(getattr(spec, "window_s", 0.5)))
    vals = tuple(float(v) for v in spec)
    return BandPower(*vals)


# --------------------------------------------------------------------------------------------
# noise
# --------------------------------------------------------------------------------------------
def _fs(t: np.ndarray) -> float:
    return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else 1.0


def _drift_s(channel: str) -> float | None:
    """The channel's drift time scale (:attr:`eval.gap.replay.Channel.drift_s`), None without."""
    c = CHANNELS.get(channel)
    d = getattr(c, "drift_s", None) if c is not None else None
    return float(d) if d else None


@functools.lru_cache(maxsize=64)
def _drift_sos(fs: float, drift_s: float) -> np.ndarray:
    return sps.butter(2, min(1.0 / drift_s / (fs / 2.0), 0.9), "highpass", output="sos")


def detrend(x: np.ndarray, t: np.ndarray, drift_s: float | None) -> np.ndarray:
    """``x`` (samples on the times ``t``) less its drift slower than ``drift_s``: a 2nd-order
    zero-phase Butterworth high-pass at ``1 / drift_s`` Hz (module docstring, "Noise and
    weighting"); linear, so a residual and a delta are detrended alike. The sequence is extended
    by its mirror image over ``drift_s`` at both ends before filtering. Gaps in ``t`` are closed up
    (the samples are filtered as one sequence); a sequence too short for the filter loses its mean
    only. ``drift_s`` None: ``x`` unchanged."""
    x = np.asarray(x, float)
    if not drift_s or len(x) < 2:
        return x
    fs = float(round(_fs(np.asarray(t, float)), 6))
    sos = _drift_sos(fs, float(drift_s))
    if len(x) <= 3 * (2 * len(sos) + 1):
        return x - x.mean()
    # the ends mirrored over one drift time (the default 9-sample odd extension left a transient
    # of 0.8 m at the end of a reference flight's baro_height, twice the noise's std over 4 s)
    return sps.sosfiltfilt(sos, x, padtype="even", padlen=min(len(x) - 1, int(fs * drift_s)))


def compared_residual(c: ChannelResidual) -> np.ndarray:
    """The residual on the channel's valid samples as the attribution compares it: detrended
    where the channel declares a drift (:func:`detrend`), else as replayed."""
    return detrend(c.residual[c.valid], c.t[c.valid], _drift_s(c.channel))


def _highpass_sigma(rs: Sequence[ChannelResidual]) -> float:
    parts = []
    for c in rs:
        x = compared_residual(c)
        if len(x) < 5:
            continue
        n = max(3, int(round(HIGHPASS_S * _fs(c.t))) | 1)
        parts.append(x - ndimage.median_filter(x, size=min(n, len(x)), mode="nearest"))
    if not parts:
        return float("nan")
    x = np.concatenate(parts)
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


@functools.lru_cache(maxsize=256)
def _sos(fs: float, lo: float, hi: float) -> np.ndarray:
    """The 4th-order Butterworth of :func:`eval.gap.localise.band_filter` (designed once)."""
    nyq = fs / 2.0
    if lo <= 0:
        return sps.butter(4, hi / nyq, "lowpass", output="sos")
    if hi >= 0.9 * nyq - 1e-9:
        return sps.butter(4, lo / nyq, "highpass", output="sos")
    return sps.butter(4, [lo / nyq, hi / nyq], "bandpass", output="sos")


def _band_filter(x: np.ndarray, fs: float, lo: float, hi: float) -> np.ndarray:
    if len(x) < 30:
        return band_filter(x, fs, lo, hi)
    return sps.sosfiltfilt(_sos(float(fs), float(lo), float(hi)), x)


def _windows(n: int, fs: float, spec: BandPower) -> tuple[int, int]:
    nw = max(4, int(round(spec.window_s * fs)))
    return nw, n // nw


def _band_power(
    x: np.ndarray, valid: np.ndarray, t: np.ndarray, spec: BandPower
) -> tuple[np.ndarray, np.ndarray]:
    """Window mean square of the band-passed ``x`` (invalid samples 0) and window validity."""
    fs = _fs(t)
    nw, nwin = _windows(len(t), fs, spec)
    hi = min(spec.hi, 0.9 * fs / 2.0)
    if nwin < 1 or hi <= spec.lo:
        return np.zeros(0), np.zeros(0, bool)
    bp = _band_filter(np.where(valid, x, 0.0), fs, spec.lo, hi)
    p = np.mean((bp[: nwin * nw] ** 2).reshape(nwin, nw), axis=1)
    ok = valid[: nwin * nw].reshape(nwin, nw).mean(axis=1) >= 0.5
    return p, ok


def channel_noise(
    reference: Sequence[ReplayResult],
    fit: Sequence[ReplayResult],
    channels: Sequence[str],
    bands: Mapping[str, BandPower] | None = None,
) -> dict[str, dict[str, Any]]:
    """Noise per channel key (module docstring, "Noise and weighting"): ``{"sigma", "source"}``
    for a raw channel; for a band-power key (``bands``: key -> spec on its raw channel, the
    channel being the part of the key before ``@``) ``{"power", "sd", "sigma", "source"}``."""
    out: dict[str, dict[str, Any]] = {}
    for ch in channels:
        ref = [r.channels[ch] for r in reference if ch in r.channels and r.channels[ch].valid.sum() > 5]
        if ref:
            x = np.concatenate([compared_residual(c) for c in ref])
            out[ch] = {"sigma": float(np.std(x)), "source": "reference residual std"}
        else:
            rs = [r.channels[ch] for r in fit if ch in r.channels]
            out[ch] = {
                "sigma": _highpass_sigma(rs),
                "source": f"fit residual, {HIGHPASS_S:g} s median high-pass, MAD",
            }
    for key, spec in (bands or {}).items():
        ch = key.split("@", 1)[0]
        ref = [r.channels[ch] for r in reference if ch in r.channels]
        pw = []
        for c in ref:
            p, ok = _band_power(c.residual, c.valid, c.t, spec)
            pw.append(p[ok])
        pw = np.concatenate(pw) if pw else np.zeros(0)
        sigma = out.get(ch, {}).get("sigma", float("nan"))
        if len(pw) >= 10 and np.std(pw) > 0:
            out[key] = {
                "power": float(np.mean(pw)),
                "sd": float(np.std(pw)),
                "sigma": sigma,
                "source": "reference window band power (mean, std)",
            }
        else:
            rs = [r.channels[ch] for r in fit if ch in r.channels]
            s = _highpass_sigma(rs) if ch not in out else sigma
            fs = float(np.median([_fs(c.t) for c in rs])) if rs else 1.0
            b = max(min(spec.hi, 0.9 * fs / 2.0) - spec.lo, 1e-9)
            p0 = s * s * 2.0 * b / fs
            out[key] = {
                "power": p0,
                "sd": p0 / np.sqrt(b * spec.window_s),
                "sigma": s,
                "source": "white noise of the fit residual's high-pass sigma",
            }
    return out


# --------------------------------------------------------------------------------------------
# the data the fits see
# --------------------------------------------------------------------------------------------
@dataclass
class _Series:
    """One channel key of one flight: the compared elements (weighted residual) and how a delta
    on the channel's clock becomes comparable elements."""

    key: str
    channel: str
    flight: int
    t: np.ndarray  # the channel's clock: delta is evaluated on it
    valid: np.ndarray
    te: np.ndarray  # time of each element
    y: np.ndarray  # weighted residual per element
    scale: float  # sigma (raw) or sd (band power)
    spec: BandPower | None = None
    wmask: np.ndarray | None = None  # band power: the valid windows

    @property
    def drift_s(self) -> float | None:  # raw: detrended as the residual (compared_residual)
        return _drift_s(self.channel)

    def transform(self, d: np.ndarray) -> np.ndarray:
        d = np.asarray(d, float)
        if self.spec is None:
            return detrend(d[self.valid], self.te, self.drift_s) / self.scale
        p, _ = _band_power(d, self.valid, self.t, self.spec)
        return p[self.wmask] / self.scale


def _build_series(
    results: Sequence[ReplayResult], keys: Mapping[str, BandPower | None], noise: Mapping[str, dict]
) -> dict[tuple[int, str], _Series]:
    out = {}
    for i, r in enumerate(results):
        for key, spec in keys.items():
            ch = key.split("@", 1)[0]
            c = r.channels.get(ch)
            if c is None or c.valid.sum() < 5:
                continue
            nz = noise[key]
            if spec is None:
                s = nz["sigma"]
                if not np.isfinite(s) or s <= 0:
                    continue
                out[(i, key)] = _Series(key, ch, i, c.t, c.valid, c.t[c.valid], compared_residual(c) / s, s)
            else:
                p, ok = _band_power(c.residual, c.valid, c.t, spec)
                if not ok.any() or not nz["sd"] > 0:
                    continue
                nw, nwin = _windows(len(c.t), _fs(c.t), spec)
                te = c.t[: nwin * nw].reshape(nwin, nw).mean(axis=1)[ok]
                y = (p[ok] - nz["power"]) / nz["sd"]
                out[(i, key)] = _Series(key, ch, i, c.t, c.valid, te, y, nz["sd"], spec, ok)
    return out


def _block_excess(
    results: Sequence[ReplayResult], series: Mapping[tuple[int, str], _Series], block_s: float
) -> dict[str, np.ndarray]:
    """Per channel key: the excess energy ``sum (y^2 - 1)`` of every ``block_s`` block of every
    flight."""
    per: dict[str, list[np.ndarray]] = {}
    for (i, key), s in series.items():
        bk = np.floor((s.te - results[i].flight.t_start) / block_s).astype(int)
        _, inv = np.unique(bk, return_inverse=True)
        per.setdefault(key, []).append(np.bincount(inv, weights=s.y**2 - 1.0))
    return {k: np.concatenate(v) for k, v in per.items()}


def _departing_keys(
    fit: Sequence[ReplayResult],
    fser: Mapping[tuple[int, str], _Series],
    block_s: float,
    z_min: float,
    reference: Sequence[ReplayResult] = (),
    rser: Mapping[tuple[int, str], _Series] | None = None,
) -> list[str]:
    """The channel keys whose fit-split residual departs from its noise: the excess energy
    ``sum (y^2 - 1)`` over the fit flights in units of its standard error over ``block_s`` blocks,
    at least ``z_min``. The standard error is that of nominal flights: ``sqrt(n_b) sd_ref``, with
    ``sd_ref`` the spread of the block excess energy of the reference flights (at least 5 blocks),
    else ``sqrt(n_b) std`` of the fit split's own blocks (which also counts how unevenly a gap
    spreads over the blocks: a gap confined to a few blocks is then hardly seen)."""
    ref = _block_excess(reference, rser, block_s) if reference and rser else {}
    out = []
    for key, e in _block_excess(fit, fser, block_s).items():
        er = ref.get(key)
        if er is not None and len(er) >= 5 and np.std(er) > 0:
            sd = float(np.std(er, ddof=1))
        elif len(e) > 1 and np.std(e) > 0:
            sd = float(np.std(e, ddof=1))
        else:
            continue
        if e.sum() / (np.sqrt(len(e)) * sd) >= z_min:
            out.append(key)
    return out


def _groups(series: Sequence[_Series]) -> list[list[_Series]]:
    """Series of one flight grouped by identical clocks (one delta call per clock)."""
    groups: list[list[_Series]] = []
    for s in series:
        for g in groups:
            if g[0].t is s.t or (len(g[0].t) == len(s.t) and np.array_equal(g[0].t, s.t)):
                g.append(s)
                break
        else:
            groups.append([s])
    return groups


@dataclass
class _Entry:
    """One candidate and rotor: its data and its fits."""

    cand: Candidate
    rotor: int | None
    keys: list[str]
    fit_series: list[_Series]
    held_series: list[_Series]
    fit_groups: dict[int, list[list[_Series]]]
    held_groups: dict[int, list[list[_Series]]]
    basis_fit: dict[int, np.ndarray] | None = None  # linear: id(series) -> (n, p), and offset
    sig_keys: list[str] | None = None  # the keys its last fit acts on (fit split; module docstring)
    basis_held: dict[int, np.ndarray] | None = None

    @property
    def label(self) -> tuple[str, int | None]:
        return (self.cand.name, self.rotor)

    def linear(self) -> bool:
        return bool(self.cand.linear) and compare_spec(self.cand) is None


def _eval_delta(
    entry: _Entry,
    results: Sequence[ReplayResult],
    model: Any,
    groups: Mapping[int, list[list[_Series]]],
    theta: Mapping[str, float],
    flights: Sequence[int] | None = None,
) -> dict[int, np.ndarray]:
    """Weighted delta per series (keyed by ``id(series)``) on the given flights."""
    out = {}
    for i, gs in groups.items():
        if flights is not None and i not in flights:
            continue
        fl = results[i].flight
        for g in gs:
            d = entry.cand.delta(fl, model, g[0].t, theta, entry.rotor)
            for s in g:
                v = d.get(s.channel)
                if v is None:
                    out[id(s)] = np.zeros(len(s.y))
                else:
                    v = np.broadcast_to(np.asarray(v, float), s.t.shape)
                    out[id(s)] = np.nan_to_num(s.transform(v))
    return out


def _linear_basis(entry: _Entry, results, model, groups) -> dict[int, np.ndarray]:
    cand = entry.cand
    names = cand.param_names()
    zero = {n: 0.0 for n in names}
    d0 = _eval_delta(entry, results, model, groups, zero)
    cols = []
    for n in names:
        th = dict(zero)
        th[n] = 1.0
        dj = _eval_delta(entry, results, model, groups, th)
        cols.append({k: dj[k] - d0[k] for k in dj})
    return {k: np.stack([c[k] for c in cols] + [d0[k]], axis=1) for k in d0}  # last column: offset


# --------------------------------------------------------------------------------------------
# fitting
# --------------------------------------------------------------------------------------------
def _inside(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    return np.clip(x, lo + 1e-9 * span, hi - 1e-9 * span)


def _hook(cand: Candidate, name: str) -> Callable | None:
    """A candidate's optional function ``name``: its attribute, else a function of that name in the
    module of its ``delta``. ``initial_theta(results, model) -> theta``: its own starting point
    (e.g. :func:`eval.gap.candidates.payload_pendulum.initial_theta`, a grid over the swing
    length); ``canonical_theta(results, theta) -> theta``: where its parameters have a direction
    without signature on these flights (e.g. :func:`eval.gap.candidates.wind.canonical_theta`: the
    wind's speed where the flights declare it), the fitted point moved along it to the one
    reported."""
    hook = getattr(cand, name, None)
    if hook is None:
        mod = sys.modules.get(getattr(cand.delta, "__module__", "") or "")
        hook = getattr(mod, name, None)
    return hook if callable(hook) else None


def _canonical(cand: Candidate, results: Sequence[ReplayResult], th: np.ndarray) -> np.ndarray:
    hook = _hook(cand, "canonical_theta")
    if hook is None:
        return th
    out = hook(results, cand.theta(th))
    lo, hi = cand.bounds()
    return np.clip(np.array([float(out[p.name]) for p in cand.params]), lo, hi)


def _starts(cand: Candidate, n_starts: int, hint: Mapping[str, float] | None = None) -> list[np.ndarray]:
    lo, hi = cand.bounds()
    x0 = np.array([p.initial for p in cand.params], float)
    out = [_inside(x0, lo, hi)]
    if hint:
        xh = np.array([float(hint.get(p.name, p.initial)) for p in cand.params], float)
        if np.all(np.isfinite(xh)):
            out.insert(0, _inside(xh, lo, hi))
    fin = np.isfinite(lo) & np.isfinite(hi)
    for frac in (0.25, 0.75, 0.5, 0.1, 0.9)[: max(0, n_starts - 1)]:
        x = np.where(fin, lo + frac * (hi - lo), x0)
        out.append(_inside(x, lo, hi))
    return out


class _Fitter:
    """Fits one entry on the fit split with per-element weights (bootstrap counts)."""

    def __init__(
        self, entry: _Entry, results, model, y_fit: Mapping[int, np.ndarray], units: Mapping[int, np.ndarray]
    ):
        self.e = entry
        self.results = results
        self.model = model
        self.y = y_fit  # current weighted residual per series id
        self.units = units  # unit index per element per series id
        self.lo, self.hi = entry.cand.bounds()
        self._g: tuple[np.ndarray, np.ndarray] | None = None

    def _gram(self) -> tuple[np.ndarray, np.ndarray]:
        """Per bootstrap unit: ``A_u^T A_u`` and ``A_u^T b_u`` of the linear fit (computed once)."""
        if self._g is None:
            p = len(self.e.cand.params)
            n_u = 1 + max((int(self.units[id(s)].max()) for s in self.e.fit_series if len(s.y)), default=0)
            G = np.zeros((n_u, p, p))
            g = np.zeros((n_u, p))
            for s in self.e.fit_series:
                B = self.e.basis_fit[id(s)]
                A = B[:, :-1]
                b = self.y[id(s)] - B[:, -1]
                u = self.units[id(s)]
                for k in np.unique(u):
                    m = u == k
                    G[k] += A[m].T @ A[m]
                    g[k] += A[m].T @ b[m]
            self._g = (G, g)
        return self._g

    def _fit_linear(self, counts: np.ndarray | None, x0: np.ndarray) -> np.ndarray:
        """Bounded weighted least squares from the normal equations: ``min x^T M x - 2 x^T v``
        within the bounds, solved as ``|L^T x - L^-1 v|`` (``M = L L^T``) by
        :func:`scipy.optimize.lsq_linear`."""
        G, g = self._gram()
        c = np.ones(len(G)) if counts is None else np.asarray(counts[: len(G)], float)
        if len(c) < len(G):
            c = np.concatenate([c, np.zeros(len(G) - len(c))])
        M = np.tensordot(c, G, axes=1)
        v = c @ g
        tr = float(np.trace(M))
        if not tr > 0:
            return _inside(x0, self.lo, self.hi)
        M = M + np.eye(len(v)) * 1e-12 * tr
        try:
            x = np.linalg.solve(M, v)
            if np.all(x >= self.lo) and np.all(x <= self.hi):
                return x
        except np.linalg.LinAlgError:
            pass
        L = np.linalg.cholesky(M)
        rhs = linalg.solve_triangular(L, v, lower=True)
        return sopt.lsq_linear(L.T, rhs, bounds=(self.lo, self.hi), method="bvls").x

    def fit(
        self, counts: np.ndarray | None, x0s: Sequence[np.ndarray], max_nfev: int | None = None
    ) -> np.ndarray:
        e = self.e
        if e.linear():
            return self._fit_linear(counts, x0s[0])
        ss = [s for s in e.fit_series]
        w = {
            id(s): (np.ones(len(s.y)) if counts is None else counts[self.units[id(s)]].astype(float))
            for s in ss
        }
        flights = sorted({s.flight for s in ss if w[id(s)].any()})
        groups = {i: e.fit_groups[i] for i in flights}

        def fun(x):
            d = _eval_delta(e, self.results, self.model, groups, e.cand.theta(x))
            parts = [np.sqrt(w[id(s)]) * (self.y[id(s)] - d[id(s)]) for s in ss if id(s) in d]
            return np.concatenate(parts) if parts else np.zeros(1)

        def run(x0, nfev):
            try:
                return sopt.least_squares(
                    fun,
                    _inside(x0, self.lo, self.hi),
                    bounds=(self.lo, self.hi),
                    method="trf",
                    max_nfev=nfev,
                    x_scale="jac",
                )
            except ValueError:
                return None

        # several starts: each a short run, the best one continued (``max_nfev``: the budget of
        # function evaluations of one run, finite-difference Jacobians not counted)
        budget = max_nfev if max_nfev is not None else NFEV
        first = budget if len(x0s) == 1 else max(3, budget // 4)
        runs = [r for r in (run(x0, first) for x0 in x0s) if r is not None]
        if not runs:
            return _inside(x0s[0], self.lo, self.hi)
        best = min(runs, key=lambda r: r.cost)
        if len(x0s) > 1 and best.status == 0:  # stopped by the budget: continue it
            more = run(best.x, budget)
            if more is not None and more.cost <= best.cost:
                best = more
        return best.x


#: a rotor is not told apart from the claimed one when, each fitted together with another
#: candidate, it explains at least this share of the claimed rotor's held-out dSSR
JOINT_TIE = 0.9


def _joint_dssr(entries: Sequence[_Entry], y_fit, y_held) -> float:
    """Held-out dSSR of linear ``entries`` fitted together on the fit split: one bounded least
    squares over the union of their series (each entry's basis where it has the series, zero
    where it does not), scored like a single entry."""

    def stack(split: str) -> tuple[list[int], list[np.ndarray]]:
        ids: dict[int, int] = {}
        for e in entries:
            for sr in e.fit_series if split == "fit" else e.held_series:
                ids.setdefault(id(sr), len(sr.y))
        blocks = []
        for k, n in ids.items():
            cols, off = [], np.zeros(n)
            for e in entries:
                B = (e.basis_fit if split == "fit" else e.basis_held).get(k)
                p = len(e.cand.params)
                cols.append(B[:, :-1] if B is not None else np.zeros((n, p)))
                if B is not None:
                    off = off + B[:, -1]
            blocks.append((np.concatenate(cols, axis=1), off))
        return list(ids), blocks

    fk, fb = stack("fit")
    A = np.concatenate([a for a, _ in fb])
    b = np.concatenate([y_fit[k] - o for k, (_, o) in zip(fk, fb, strict=True)])
    lo = np.concatenate([e.cand.bounds()[0] for e in entries])
    hi = np.concatenate([e.cand.bounds()[1] for e in entries])
    x = sopt.lsq_linear(A, b, bounds=(lo, hi), method="bvls").x
    hk, hb = stack("held")
    out = 0.0
    for k, (a, o) in zip(hk, hb, strict=True):
        d = a @ x + o
        out += float(np.sum(d * (2.0 * y_held[k] - d)))
    return out


def _confounded_rotors(
    best_e: _Entry, fits, decided: Sequence[str], y_fit, y_held, rotor_labels
) -> list[dict]:
    """The rotors of the claimed per-rotor effect that another linear candidate, fitted together
    with each, leaves as good as the claimed one (module docstring, "Confounded rotors"): for each
    candidate that acts on the channels that told the rotors apart (``decided``), the joint
    held-out dSSR of the other rotor with it against the claimed rotor's with it."""
    rotors = [r[0] for r in fits if r[0].cand is best_e.cand and r[0].rotor != best_e.rotor and r[0].linear()]
    others = [
        r[0]
        for r in fits
        if r[0].cand is not best_e.cand
        and not r[0].cand.per_rotor
        and r[0].linear()
        and set(r[0].keys) & set(decided)
    ]
    out = []
    for c in others:
        base = _joint_dssr([best_e, c], y_fit, y_held)
        if not base > 0:
            continue
        for e in rotors:
            ratio = _joint_dssr([e, c], y_fit, y_held) / base
            if ratio >= JOINT_TIE:
                out.append(
                    {"rotor": _label(e.rotor, rotor_labels), "with": c.cand.name, "ratio": float(ratio)}
                )
    return out


def _deltas(entry: _Entry, results, model, theta: np.ndarray, split: str) -> dict[int, np.ndarray]:
    if entry.linear():
        basis = entry.basis_fit if split == "fit" else entry.basis_held
        return {k: B[:, :-1] @ theta + B[:, -1] for k, B in basis.items()}
    groups = entry.fit_groups if split == "fit" else entry.held_groups
    return _eval_delta(entry, results, model, groups, entry.cand.theta(theta))


@dataclass
class _Score:
    dssr: float
    per_key: dict[str, float]
    per_block: np.ndarray
    per_flight: np.ndarray
    offset_var: float = 0.0  # variance of dSSR from flight-to-flight offsets of the residual
    # per block, the noise part of dSSR: 2 sum d (y - d), the residual left after the delta
    per_block_noise: np.ndarray | None = None


def _score(
    series: Sequence[_Series],
    y: Mapping[int, np.ndarray],
    d: Mapping[int, np.ndarray],
    blocks: Mapping[int, np.ndarray],
    n_blocks: int,
    n_flights: int,
    offset_var: Mapping[str, float] | None = None,
) -> _Score:
    per_key: dict[str, float] = {}
    pb = np.zeros(n_blocks)
    pn = np.zeros(n_blocks)
    pf = np.zeros(n_flights)
    dsum: dict[tuple[int, str], float] = {}
    for s in series:
        dd = d.get(id(s))
        if dd is None:
            continue
        yy = y[id(s)]
        g = dd * (2.0 * yy - dd)
        per_key[s.key] = per_key.get(s.key, 0.0) + float(g.sum())
        np.add.at(pb, blocks[id(s)], g)
        np.add.at(pn, blocks[id(s)], 2.0 * dd * (yy - dd))
        pf[s.flight] += float(g.sum())
        dsum[(s.flight, s.key)] = dsum.get((s.flight, s.key), 0.0) + float(dd.sum())
    ov = 0.0
    if offset_var:
        ov = 4.0 * sum(offset_var.get(k, 0.0) * v * v for (_, k), v in dsum.items())
    return _Score(float(sum(per_key.values())), per_key, pb, pf, ov, pn)


#: how the held-out dSSR's standard error is estimated over blocks (module docstring,
#: "Significance"): "noise" (default) from the noise part of each block, "bootstrap" the spread of
#: the blocks' dSSR (which also counts how unevenly the effect itself spreads over the blocks)
SE_METHOD = "noise"


def _se(sc: _Score) -> float:
    """Standard error of the held-out dSSR (module docstring, "Significance")."""
    pb = sc.per_block
    if SE_METHOD == "noise" and sc.per_block_noise is not None and len(pb) > 1:
        se = float(np.sqrt(len(pb)) * np.std(sc.per_block_noise, ddof=1))
    else:
        se = float(np.sqrt(len(pb)) * np.std(pb, ddof=1)) if len(pb) > 1 else np.inf
    if SE_METHOD != "noise":
        pf = sc.per_flight
        if len(pf) >= 3:
            se = max(se, float(np.sqrt(len(pf)) * np.std(pf, ddof=1)))
    return float(np.sqrt(se * se + sc.offset_var))


def _shares(sc: _Score, ssr: Mapping[str, float]) -> dict[str, float]:
    return {k: v / ssr[k] for k, v in sc.per_key.items() if ssr.get(k, 0.0) > 0}


def _gap_share(dssr: float, gap: float) -> float:
    """``dSSR`` over the gap energy (module docstring, ``heldout_share``), at most 1: where the
    residual left after the delta is below the noise floor (``dSSR > gap``: the noise estimated on
    other flights is larger than these flights', e.g. a barometer's lag that also smooths its
    noise) the delta explains all of the gap."""
    if dssr > 0:
        return dssr / max(gap, dssr)
    return dssr / gap if gap > 0 else 0.0


def _reference_ratio(
    e: _Entry,
    theta: np.ndarray,
    sc: _Score,
    reference: Sequence[ReplayResult],
    rser: Mapping[tuple[int, str], _Series],
    model: Any,
) -> float:
    """The improvement per compared element the fitted delta brings to the *reference* flights'
    residual over the one it brings to the held-out flights' (module docstring, "Forward
    selection"); NaN without reference flights."""
    ss = [s for (i, k), s in rser.items() if k in e.keys and e.cand.needs(reference[i].flight) is None]
    n_h = sum(len(s.y) for s in e.held_series)
    if not ss or n_h == 0 or sc.dssr <= 0:
        return float("nan")
    groups = {i: _groups([s for s in ss if s.flight == i]) for i in sorted({s.flight for s in ss})}
    d = _eval_delta(e, reference, model, groups, e.cand.theta(theta))
    gain = sum(float(np.sum(d[id(s)] * (2.0 * s.y - d[id(s)]))) for s in ss if id(s) in d)
    n_r = sum(len(s.y) for s in ss)
    return (gain / n_r) / (sc.dssr / n_h)


#: refuse a claim whose fit is held by its physical bounds (:func:`_pinned`): when the unbounded
#: fit would gain more than ``PINNED_GAIN`` of the bounded fit's gain on the fit split
REJECT_PINNED = True
PINNED_GAIN = 0.1


def _pinned(e: _Entry, y_fit, units, fit, model, theta: np.ndarray) -> list[str]:
    """The parameters of a linear candidate's fit held at a bound of their physical range
    (:class:`ParamSpec` ``lo``/``hi``) that the unbounded least squares carries beyond it by more
    than two of its standard errors (the weighted residual has unit noise variance, so the
    covariance is the inverse of the normal matrix), where the unbounded fit also gains more than
    ``PINNED_GAIN`` (10 %) of the bounded fit's gain on the fit split: the candidate is stretched
    to its limit there, and the residual is not of its shape (a gain error of -50 %, an offset of
    1 m/s). A parameter
    without a signature in these flights (a bias the calibration at rest absorbs) has a huge
    standard error and is not counted; nor is a nonlinear candidate's (empty list)."""
    if not e.linear() or e.basis_fit is None:
        return []
    G, g = _Fitter(e, fit, model, y_fit, units)._gram()
    M, v = G.sum(axis=0), g.sum(axis=0)
    tr = float(np.trace(M))
    if not tr > 0:
        return []
    Mr = M + np.eye(len(v)) * 1e-12 * tr
    try:
        free = np.linalg.solve(Mr, v)
        se = np.sqrt(np.maximum(np.diag(np.linalg.inv(Mr)), 0.0))
    except np.linalg.LinAlgError:
        return []
    # the bounds must matter: the unbounded fit gains materially more on the fit split
    x = np.asarray(theta, float)
    gain_bounded = 2.0 * x @ v - x @ M @ x
    gain_free = 2.0 * free @ v - free @ M @ free
    if not gain_free - gain_bounded > PINNED_GAIN * max(gain_bounded, 0.0):
        return []
    lo, hi = e.cand.bounds()
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    out = []
    for j, p in enumerate(e.cand.params):
        at_lo = theta[j] <= lo[j] + 1e-6 * span[j] and free[j] < lo[j] - 2.0 * se[j]
        at_hi = theta[j] >= hi[j] - 1e-6 * span[j] and free[j] > hi[j] + 2.0 * se[j]
        if at_lo or at_hi:
            out.append(p.name)
    return out


def _decided(win: Mapping[str, float], other: Mapping[str, float]) -> list[str]:
    """Channels where ``win``'s explained share exceeds ``other``'s by the most: largest first,
    those within half of the largest difference, at most 3."""
    adv = {k: win.get(k, 0.0) - other.get(k, 0.0) for k in set(win) | set(other)}
    pos = sorted([(v, k) for k, v in adv.items() if v > 0], reverse=True)
    return [k for v, k in pos[:3] if v >= 0.5 * pos[0][0]]


def _offset_var(
    series: Mapping[tuple[int, str], _Series], y: Mapping[int, np.ndarray] | None = None
) -> dict[str, float]:
    """Per channel key: the variance over flights of the per-flight mean of the weighted
    residual (``y``: the residual to use per series id, default the series' own), for keys seen in
    two flights or more."""
    means: dict[str, list[float]] = {}
    for s in series.values():
        yy = s.y if y is None else y[id(s)]
        if len(yy):
            means.setdefault(s.key, []).append(float(np.mean(yy)))
    return {k: float(np.var(v, ddof=1)) for k, v in means.items() if len(v) >= 2}


# --------------------------------------------------------------------------------------------
# attribute
# --------------------------------------------------------------------------------------------
def _resolve(candidates) -> list[Candidate]:
    if candidates is None:
        return list(CANDIDATES.values())
    out = []
    for c in candidates:
        if isinstance(c, str):
            if c not in CANDIDATES:
                raise ValueError(
                    f"attribute: no candidate effect {c!r} (known: {', '.join(sorted(CANDIDATES))})"
                )
            out.append(CANDIDATES[c])
        else:
            out.append(c)
    return out


def _n_rotors(fit: Sequence[ReplayResult], model: Any) -> int:
    share = getattr(model, "motor_share", ()) or ()
    if len(share):
        return len(share)
    for r in fit:
        m = motor_input(r.flight)
        if m is not None:
            return int(m[2].shape[1])
    return 4


def _label(rotor: int | None, rotor_labels) -> str | None:
    if rotor is None:
        return None
    if rotor_labels is not None and rotor < len(rotor_labels):
        return str(rotor_labels[rotor])
    return f"m{rotor + 1}"


def attribute(
    fit: Sequence[ReplayResult],
    heldout: Sequence[ReplayResult],
    model: Any,
    *,
    reference: Sequence[ReplayResult] = (),
    candidates: Sequence[str | Candidate] | None = None,
    rotor_labels: Sequence[str] | None = None,
    seed: int = 0,
    n_boot: int = 100,
    min_explained: float = MIN_EXPLAINED,
    min_share: float = MIN_SHARE,
    z_min: float = Z_MIN,
    unexplained_below: float = UNEXPLAINED_BELOW,
    max_effects: int = MAX_EFFECTS,
    channels: Sequence[str] | None = None,
    n_starts: int = 3,
    boot_top: int = 4,
    block_s: float = 2.0,
    unit_s: float = 5.0,
    gap_z: float = GAP_Z,
    max_reference_ratio: float = MAX_REFERENCE_RATIO,
    progress: Callable[[str, int, int], None] | None = None,
) -> Attribution:
    """Fit, score and select candidate effects (module docstring). ``fit``, ``heldout`` and
    ``reference`` are replayed flights; ``candidates`` names (or :class:`Candidate` objects;
    default every registered one); ``channels`` the gap's channels (e.g. the localised ones);
    ``progress(stage, i, n)`` is called as each stage advances (``i`` of ``n`` done): ``prepare``
    (linear bases, per candidate and rotor), ``fit step <s>`` (per candidate and rotor) and
    ``bootstrap step <s>`` (per resample) of each selection step ``s``. A candidate whose delta
    raises on these flights is skipped (:attr:`Attribution.skipped` says why)."""
    fit, heldout, reference = list(fit), list(heldout), list(reference)
    if not fit or not heldout:
        raise ValueError("attribute: needs at least one fit and one held-out flight")
    cands = _resolve(candidates)
    thresholds = dict(
        min_explained=min_explained, min_share=min_share, z_min=z_min, unexplained_below=unexplained_below
    )
    skipped: dict[str, str] = {}
    keymap: dict[str, BandPower | None] = {}
    usable: list[tuple[Candidate, list[str]]] = []
    for c in cands:
        spec = compare_spec(c)
        ok_f = [r for r in fit if c.needs(r.flight) is None]
        ok_h = [r for r in heldout if c.needs(r.flight) is None]
        if not ok_f or not ok_h:
            reasons = {c.needs(r.flight) for r in fit + heldout} - {None}
            skipped[c.name] = "the flights do not support it: " + "; ".join(sorted(map(str, reasons)))
            continue
        present = [
            ch
            for ch in c.channels
            if any(ch in r.channels for r in ok_f) and any(ch in r.channels for r in ok_h)
        ]
        if not present:
            skipped[c.name] = f"none of its channels ({', '.join(c.channels)}) replayed on both splits"
            continue
        keys = [spec.key(ch) if spec is not None else ch for ch in present]
        for k in keys:
            keymap[k] = spec
        usable.append((c, keys))
    noise = channel_noise(
        reference,
        fit,
        sorted({k for k, s in keymap.items() if s is None}),
        {k: s for k, s in keymap.items() if s is not None},
    )
    fser = _build_series(fit, keymap, noise)
    hser = _build_series(heldout, keymap, noise)
    rser = _build_series(reference, keymap, noise) if reference else {}
    ref_ov = _offset_var(rser) if reference else {}
    if channels is not None:
        # the gap's channels that no candidate acts on still count in the denominators
        extra = [k for k in channels if k not in keymap and "@" not in k]
        if extra:
            more = channel_noise(reference, fit, extra)
            noise.update(more)
            hser.update(_build_series(heldout, {k: None for k in extra}, more))
    held_keys = {k for (_, k) in hser}
    if channels is not None:
        gap_keys = [k for k in channels if k in held_keys]
    else:
        gap_keys = [k for k in _departing_keys(fit, fser, block_s, gap_z, reference, rser) if k in held_keys]
        gap_keys = gap_keys or [k for k in keymap if k in held_keys]

    # bootstrap units on the fit split, blocks on the held-out split
    by_unit: dict[tuple, int] = {}
    units: dict[int, np.ndarray] = {}
    flight_units = len(fit) >= 3
    for s in fser.values():
        if flight_units:
            ids = np.full(len(s.te), by_unit.setdefault((s.flight, 0), len(by_unit)))
        else:
            t0 = fit[s.flight].flight.t_start
            ch = np.floor((s.te - t0) / unit_s).astype(int)
            for k in np.unique(ch):
                by_unit.setdefault((s.flight, int(k)), len(by_unit))
            ids = np.array([by_unit[(s.flight, int(k))] for k in ch], int)
        units[id(s)] = ids
    n_units = len(by_unit)
    by_block: dict[tuple, int] = {}
    blocks: dict[int, np.ndarray] = {}
    for s in hser.values():
        t0 = heldout[s.flight].flight.t_start
        bk = np.floor((s.te - t0) / block_s).astype(int)
        for k in np.unique(bk):
            by_block.setdefault((s.flight, int(k)), len(by_block))
        blocks[id(s)] = np.array([by_block[(s.flight, int(k))] for k in bk], int)
    n_blocks = len(by_block)

    n_rot = _n_rotors(fit, model)
    entries: list[_Entry] = []
    for c, keys in usable:
        for rotor in range(n_rot) if c.per_rotor else [None]:
            fs_ = [s for (i, k), s in fser.items() if k in keys and c.needs(fit[i].flight) is None]
            hs_ = [s for (i, k), s in hser.items() if k in keys and c.needs(heldout[i].flight) is None]
            if not fs_ or not hs_:
                skipped.setdefault(c.name, "no valid samples of its channels")
                continue
            fg = {i: _groups([s for s in fs_ if s.flight == i]) for i in sorted({s.flight for s in fs_})}
            hg = {i: _groups([s for s in hs_ if s.flight == i]) for i in sorted({s.flight for s in hs_})}
            entries.append(_Entry(c, rotor, keys, fs_, hs_, fg, hg))

    y_fit = {id(s): s.y.copy() for s in fser.values()}
    y_held = {id(s): s.y.copy() for s in hser.values()}
    all_held = list(hser.values())
    ssr0 = {k: 0.0 for k in {s.key for s in all_held}}
    nel = dict.fromkeys(ssr0, 0)
    for s in all_held:
        ssr0[s.key] += float(np.sum(s.y**2))
        nel[s.key] += len(s.y)
    ssr0_fit = {}
    for s in fser.values():
        ssr0_fit[s.key] = ssr0_fit.get(s.key, 0.0) + float(np.sum(s.y**2))

    def own(e: _Entry) -> list[str]:
        return list(e.sig_keys or e.keys)

    def eval_set(e: _Entry, claimed: Sequence[_Entry]) -> list[str]:
        ks = list(dict.fromkeys(list(gap_keys) + own(e) + [k for c in claimed for k in own(c)]))
        return [k for k in ks if k in ssr0]

    total_steps = len(entries)
    if progress:
        progress("prepare", 0, total_steps)
    broken: set[tuple[str, int | None]] = set()  # entries whose delta failed on these flights

    def fail(e: _Entry, exc: Exception) -> None:
        broken.add(e.label)
        skipped.setdefault(e.cand.name, f"its delta failed on these flights: {type(exc).__name__}: {exc}")

    for j, e in enumerate(entries):
        if e.linear():
            try:
                e.basis_fit = _linear_basis(e, fit, model, e.fit_groups)
                e.basis_held = _linear_basis(e, heldout, model, e.held_groups)
            except Exception as exc:  # a candidate's bug or a flight it cannot handle: skip it
                fail(e, exc)
        if progress:
            progress("prepare", j + 1, total_steps)

    def _fit_entry(e: _Entry) -> tuple[_Entry, np.ndarray, _Score, float]:
        """Fit one entry on the current fit residual and score it on the held-out one."""
        f = _Fitter(e, fit, model, y_fit, units)
        hint = None
        hook = None if e.linear() else _hook(e.cand, "initial_theta")
        if hook is not None:
            try:
                fit_now = subtract(fit, claims, model) if claims else fit
                hint = hook(fit_now, model)
            except Exception as exc:  # a starting point is optional: fall back to the grid
                skipped.setdefault(f"{e.cand.name}.initial_theta", f"not used: {exc}")
        th = f.fit(None, _starts(e.cand, 1 if e.linear() else n_starts, hint))
        th = _canonical(e.cand, fit, th)
        dfit = _deltas(e, fit, model, th, "fit")
        per_key: dict[str, float] = {}
        for s in e.fit_series:
            if id(s) in dfit:
                g = float(np.sum(dfit[id(s)] * (2 * y_fit[id(s)] - dfit[id(s)])))
                per_key[s.key] = per_key.get(s.key, 0.0) + g
        fit_gain = sum(per_key.values())
        pos = sum(max(g, 0.0) for g in per_key.values())
        e.sig_keys = [k for k in e.keys if pos > 0 and per_key.get(k, 0.0) >= SIGNATURE_FRACTION * pos]
        # flight-to-flight offsets: the larger of the reference's and the fit leftover's
        left = {(s.flight, s.key): s for s in e.fit_series}
        ov = dict(ref_ov)
        for k, v in _offset_var(
            left, {id(s): y_fit[id(s)] - dfit.get(id(s), 0.0) for s in e.fit_series}
        ).items():
            ov[k] = max(v, ov.get(k, 0.0))
        dh = _deltas(e, heldout, model, th, "held")
        sc = _score(e.held_series, y_held, dh, blocks, n_blocks, len(heldout), ov)
        return e, th, sc, fit_gain

    claims: list[Claim] = []
    claimed_entries: list[_Entry] = []
    tried: list[dict] = []
    rng = np.random.default_rng(seed)
    gap_claimed = 0.0  # held-out dSSR of the claims together
    step = 0
    while step < max_effects:
        step += 1
        remaining = [
            e for e in entries if e.label not in {c.label for c in claimed_entries} and e.label not in broken
        ]
        if not remaining:
            break
        fits: list[tuple[_Entry, np.ndarray, _Score, float]] = []
        for j, e in enumerate(remaining):
            try:
                fits.append(_fit_entry(e))
            except Exception as exc:  # a candidate's bug or a flight it cannot handle: skip it
                fail(e, exc)
            if progress:
                progress(f"fit step {step}", j + 1, len(remaining))
        if not fits:
            break
        fits.sort(key=lambda r: -r[2].dssr)

        best_e, best_th, best_sc, _ = fits[0]
        # one evaluation set per step (the gap's channels, the claims' and the best candidate's):
        # shares of the original residual and gap energy there, common to every entry of the step
        ks = eval_set(best_e, claimed_entries)
        den = sum(ssr0[k] for k in ks)
        gap = den - sum(nel[k] for k in ks)
        fit_den = sum(ssr0_fit.get(k, 0.0) for k in ks)
        rows = []
        for e, th, sc, fg in fits:
            se = _se(sc)
            rows.append(
                {
                    "step": step,
                    "effect": e.cand.name,
                    "rotor": _label(e.rotor, rotor_labels),
                    "rotor_index": e.rotor,
                    "params": e.cand.theta(th),
                    "fit_explained": fg / fit_den if fit_den > 0 else 0.0,
                    "heldout_explained": sc.dssr / den if den > 0 else 0.0,
                    "heldout_share": _gap_share(sc.dssr, gap),
                    "z": sc.dssr / se if se > 0 else 0.0,
                    "channels": list(e.keys),
                    "evaluation_channels": list(ks),
                }
            )
        tried += rows
        row = rows[0]
        best_fe = row["fit_explained"]
        step_expl = row["heldout_explained"]
        step_share = row["heldout_share"]
        ref_ratio = _reference_ratio(best_e, best_th, best_sc, reference, rser, model)
        row["reference_ratio"] = ref_ratio
        pinned = _pinned(best_e, y_fit, units, fit, model, best_th) if REJECT_PINNED else []
        row["pinned"] = pinned
        if not (
            row["z"] >= z_min
            and step_expl >= min_explained
            and step_share >= min_share
            and not ref_ratio >= max_reference_ratio
            and not pinned
        ):
            break
        # runner-up: the best entry of another effect
        ru = next((r for r in fits[1:] if r[0].cand.name != best_e.cand.name), None)
        # bootstrap over fit units
        # (the winner, the runner-up and the entries within reach: a quarter of the winner's dSSR)
        top = [r for r in fits[1:boot_top] if r[2].dssr >= 0.25 * best_sc.dssr]
        top = [fits[0]] + top
        if ru is not None and ru[2].dssr >= 0.25 * best_sc.dssr and all(r[0] is not ru[0] for r in top):
            top = top + [ru]
        fitters = {id(r[0]): _Fitter(r[0], fit, model, y_fit, units) for r in top}
        wins = 0
        boot_th = []
        if progress:
            progress(f"bootstrap step {step}", 0, n_boot)
        for b in range(n_boot):
            counts = np.bincount(rng.integers(0, n_units, n_units), minlength=n_units)
            best_b, best_l = -np.inf, None
            for e, th0, _, _ in top:
                try:
                    th = _canonical(e.cand, fit, fitters[id(e)].fit(counts, [th0], max_nfev=BOOT_NFEV))
                    dh = _deltas(e, heldout, model, th, "held")
                except Exception:  # failed on this resample: it does not win it
                    continue
                sc = _score(e.held_series, y_held, dh, blocks, n_blocks, len(heldout))
                if e is best_e:
                    boot_th.append(th)
                if sc.dssr > best_b:
                    best_b, best_l = sc.dssr, e.label
            wins += best_l == best_e.label
            if progress:
                progress(f"bootstrap step {step}", b + 1, n_boot)
        conf = wins / n_boot if n_boot else float("nan")
        if boot_th:
            bt = np.array(boot_th)
            ci = {
                p.name: (float(np.percentile(bt[:, j], 5)), float(np.percentile(bt[:, j], 95)))
                for j, p in enumerate(best_e.cand.params)
            }
        else:
            ci = {p.name: (float("nan"), float("nan")) for p in best_e.cand.params}
        # per-channel explained shares of the current held-out residual, winner and runner-up
        ssr_cur: dict[str, float] = {}
        for sr in all_held:
            ssr_cur[sr.key] = ssr_cur.get(sr.key, 0.0) + float(np.sum(y_held[id(sr)] ** 2))

        win_sh = _shares(best_sc, ssr_cur)
        ru_sh = _shares(ru[2], ssr_cur) if ru is not None else {}
        decided = _decided(win_sh, ru_sh) if ru is not None else []
        # a per-rotor claim: which channels told its rotor from the next best rotor
        rr = next((r for r in fits[1:] if r[0].cand is best_e.cand and r[0].rotor != best_e.rotor), None)
        rotor_decided = _decided(win_sh, _shares(rr[2], ssr_cur)) if rr is not None else []
        confounded = (
            _confounded_rotors(best_e, fits, rotor_decided, y_fit, y_held, rotor_labels)
            if best_e.cand.per_rotor and best_e.linear()
            else []
        )
        claims.append(
            Claim(
                effect=best_e.cand.name,
                params=best_e.cand.theta(best_th),
                rotor=_label(best_e.rotor, rotor_labels),
                rotor_index=best_e.rotor,
                heldout_explained=float(step_expl),
                confidence=float(conf),
                param_ci=ci,
                decided_by=decided,
                runner_up=ru[0].cand.name if ru is not None else None,
                heldout_share=float(step_share),
                z=float(row["z"]),
                fit_explained=float(best_fe),
                channel_explained=win_sh,
                runner_up_rotor=_label(ru[0].rotor, rotor_labels) if ru is not None else None,
                runner_up_channel_explained=ru_sh,
                rotor_runner_up=_label(rr[0].rotor, rotor_labels) if rr is not None else None,
                rotor_decided_by=rotor_decided,
                rotor_confounded=confounded,
                candidate=best_e.cand,
            )
        )
        claimed_entries.append(best_e)
        gap_claimed += best_sc.dssr
        # subtract the claimed delta from both splits
        for split, ydict in (("fit", y_fit), ("held", y_held)):
            d = _deltas(best_e, fit if split == "fit" else heldout, model, best_th, split)
            for k, v in d.items():
                if k in ydict:
                    ydict[k] = ydict[k] - v
    ks = list(
        dict.fromkeys([k for k in gap_keys if k in ssr0] + [k for c in claimed_entries for k in own(c)])
    )
    ks = ks or list(ssr0)
    den = sum(ssr0[k] for k in ks)
    gap = den - sum(nel[k] for k in ks)
    gshare = _gap_share(gap_claimed, gap)
    unexplained = (not claims) or gshare < unexplained_below
    sig_chans = signature_channels(fit, claims, model, reference=reference) if claims else []
    return Attribution(
        claims=claims,
        unexplained=bool(unexplained),
        tried=tried,
        channels=list(keymap),
        skipped=skipped,
        noise=noise,
        gap_share=float(gshare) if claims else 0.0,
        heldout_explained=float(gap_claimed / den) if den > 0 and claims else 0.0,
        thresholds=thresholds,
        gap_channels=list(ks),
        shrink_channels=sig_chans,
    )


# --------------------------------------------------------------------------------------------
# subtract and shrink
# --------------------------------------------------------------------------------------------
def _claim_candidate(claim: Claim) -> Candidate:
    if claim.candidate is not None:
        return claim.candidate
    if claim.effect not in CANDIDATES:
        raise ValueError(f"subtract: no candidate effect {claim.effect!r}")
    return CANDIDATES[claim.effect]


def subtract(results: Sequence[ReplayResult], claims: Sequence[Claim], model: Any) -> list[ReplayResult]:
    """Copies of ``results`` with the claims' fitted deltas added to the prediction: a channel's
    ``predicted`` becomes ``predicted + delta`` (its ``measured`` unchanged), so ``residual`` is
    what the nominal model *with the effects* leaves. A band-power claim (module docstring)
    cannot be added phase by phase: its channels' band-passed residual is scaled per window so
    that its power drops by the delta's (not below 0), i.e. ``measured`` is adjusted there.
    Flights a candidate does not support are left unchanged for it."""
    out = []
    for r in results:
        chans = dict(r.channels)
        for cl in claims:
            cand = _claim_candidate(cl)
            if cand.needs(r.flight) is not None:
                continue
            spec = compare_spec(cand)
            todo = [ch for ch in cand.channels if ch in chans]
            groups: list[list[str]] = []
            for ch in todo:
                for g in groups:
                    if np.array_equal(chans[g[0]].t, chans[ch].t):
                        g.append(ch)
                        break
                else:
                    groups.append([ch])
            for g in groups:
                t = chans[g[0]].t
                d = cand.delta(r.flight, model, t, cl.params, cl.rotor_index)
                for ch in g:
                    if ch not in d:
                        continue
                    c = chans[ch]
                    dv = np.broadcast_to(np.nan_to_num(np.asarray(d[ch], float)), t.shape)
                    if spec is None:
                        chans[ch] = ChannelResidual(
                            c.channel, c.unit, c.t, c.measured, c.predicted + dv, c.valid
                        )
                    else:
                        chans[ch] = ChannelResidual(
                            c.channel, c.unit, c.t, _scale_band(c, dv, spec), c.predicted, c.valid
                        )
        out.append(ReplayResult(r.name, r.flight, chans, dict(r.skipped)))
    return out


def signature_channels(
    fit: Sequence[ReplayResult],
    claims: Sequence[Claim],
    model: Any,
    *,
    reference: Sequence[ReplayResult] = (),
    min_fraction: float = SIGNATURE_FRACTION,
) -> list[str]:
    """The channels where the claims' signatures lie, decided on the *fit* split (the held-out
    split is not looked at): for each claim in turn (the earlier claims' deltas subtracted first,
    :func:`subtract`), the drop of the noise-weighted residual energy ``sum (r / sigma_c)^2`` of
    each of its raw channels when its fitted delta is subtracted (``sigma_c`` as in
    :func:`channel_noise`); a channel is kept when its drop is at least ``min_fraction`` of the
    claim's total positive drop. A channel the effect acts on only weakly (a mass change seen in
    the in-plane drag), or where the fitted delta does not help, is left out, so that the shrink
    (:func:`shrink`) is measured where the claimed effect is and not diluted by nominal misfit in
    channels it cannot explain. Union over the claims, in order."""
    out: list[str] = []
    cur = list(fit)
    for cl in claims:
        cand = _claim_candidate(cl)
        nxt = subtract(cur, [cl], model)
        chans = [ch for ch in cand.channels if any(ch in r.channels for r in cur)]
        sig = {k: v["sigma"] for k, v in channel_noise(reference, cur, chans).items()}
        gains: dict[str, float] = {}
        for ch in chans:
            s = sig.get(ch, float("nan"))
            if not (np.isfinite(s) and s > 0):
                continue
            g = 0.0
            for a, b in zip(cur, nxt, strict=True):
                ca, cb = a.channels.get(ch), b.channels.get(ch)
                if ca is None or cb is None:
                    continue
                if not np.array_equal(ca.valid, cb.valid):
                    continue
                ra, rb = compared_residual(ca) / s, compared_residual(cb) / s
                g += float(np.sum(ra * ra) - np.sum(rb * rb))
            gains[ch] = g
        total = sum(max(g, 0.0) for g in gains.values())
        if total > 0:
            out += [ch for ch, g in gains.items() if g >= min_fraction * total and ch not in out]
        cur = nxt
    return out


def _scale_band(c: ChannelResidual, d: np.ndarray, spec: BandPower) -> np.ndarray:
    fs = _fs(c.t)
    nw, nwin = _windows(len(c.t), fs, spec)
    hi = min(spec.hi, 0.9 * fs / 2.0)
    if nwin < 1 or hi <= spec.lo:
        return c.measured
    r = c.residual
    bp = _band_filter(r, fs, spec.lo, hi)
    pr, _ = _band_power(r, c.valid, c.t, spec)
    pd, _ = _band_power(d, c.valid, c.t, spec)
    g = np.sqrt(np.clip(pr - pd, 0.0, None) / np.where(pr > 0, pr, 1.0))
    gain = np.ones(len(r))
    gain[: nwin * nw] = np.repeat(g, nw)
    return c.measured - bp * (1.0 - gain)


def shrink(
    before: Sequence[ReplayResult],
    after: Sequence[ReplayResult],
    channels: Sequence[str] | None = None,
    *,
    reference: Sequence[ReplayResult] = (),
    noise: Mapping[str, float] | None = None,
    metric: str = "excess_rms",
) -> dict[str, Any]:
    """How far the residual shrinks from ``before`` to ``after`` (the same flights, e.g. held-out,
    replayed without and with the claimed effects: :func:`subtract`).

    Each channel's residual is divided by its noise ``sigma_c`` (``noise``, else the reference
    flights' residual std, else the high-pass estimate on ``before``: module docstring) and the
    valid samples of all ``channels`` (default: those in both sets) pooled into ``ms`` = mean of
    the squared weighted residual.

    * ``metric="excess_rms"`` (default): ``sqrt(max(ms - 1, 0))``, the noise-weighted RMS of the
      residual *above its noise floor* (1 = the noise level): 0 when only noise is left;
    * ``metric="rms"``: ``sqrt(ms)``, noise included (never below about 1).

    Returns ``{"metric", "before", "after", "ratio"}`` with ``ratio = after / before``."""
    if metric not in ("excess_rms", "rms"):
        raise ValueError(f"shrink: unknown metric {metric!r} (excess_rms, rms)")
    chans = (
        list(channels)
        if channels is not None
        else sorted(
            set.intersection(*[set(r.channels) for r in list(before) + list(after)]) if before else set()
        )
    )
    if noise is None:
        nz = channel_noise(reference, before, chans)
        sig = {k: v["sigma"] for k, v in nz.items()}
    else:
        sig = dict(noise)

    def ms(results):
        tot, n = 0.0, 0
        for r in results:
            for ch in chans:
                c = r.channels.get(ch)
                s = sig.get(ch, float("nan"))
                if c is None or not np.isfinite(s) or s <= 0:
                    continue
                x = compared_residual(c) / s
                tot += float(np.sum(x * x))
                n += len(x)
        return tot / n if n else float("nan")

    mb, ma = ms(before), ms(after)
    if metric == "excess_rms":
        vb, va = np.sqrt(max(mb - 1.0, 0.0)), np.sqrt(max(ma - 1.0, 0.0))
        name = "noise-weighted held-out residual RMS above the noise floor over " + ",".join(chans)
    else:
        vb, va = np.sqrt(mb), np.sqrt(ma)
        name = "noise-weighted held-out residual RMS over " + ",".join(chans)
    return {
        "metric": name,
        "before": float(vb),
        "after": float(va),
        "ratio": float(va / vb) if vb > 0 else float("nan"),
    }
