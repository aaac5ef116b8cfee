"""The engine shared by the sensor models: truth intake, clocks, interpolation, random streams.

One model class per sensor (``ImuModel``, ``AnemometerModel``, ...) derives from
:class:`ClockedSensorModel`. The same code path serves both uses:

* **bulk** -- ``simulate_<sensor>(truth, params, rng)`` builds the model and feeds it the whole
  truth trajectory in one call (vectorised over the flight);
* **streaming** -- the in-loop controller builds ``<Sensor>Model(params, rng)`` and calls
  :meth:`ClockedSensorModel.step` with each truth sample as the physics advances; each call
  returns the measurements whose time stamps have been reached.

Both give the same numbers (bit for bit in practice) for the same random generator because

1. the per-truth-sample physics (:meth:`ClockedSensorModel._features`) is elementwise;
2. interpolation at a sensor instant ``r`` always uses the truth segment ``t_a < r <= t_b``
   with the same formula ``f_a + (f_b - f_a) / (t_b - t_a) * (r - t_a)`` (``numpy.interp``'s);
3. recursive filters (``scipy.signal.lfilter`` / ``sosfilt``) carry their state between chunks,
   which makes them exactly chunk-invariant;
4. random numbers come from three child generators split off the given one at construction:
   *static* (turn-on biases, mounting errors, phases; a fixed number of draws, whatever the
   switches), *internal* (one row of a fixed width per internal-clock sample) and *output* (one
   row per output sample). Drawing ``(a, K)`` then ``(b, K)`` normals from a numpy ``Generator``
   gives the same numbers as drawing ``(a + b, K)``, so the chunking does not matter. Switching an
   effect off does not change the draws, so the other effects keep their realisation (useful to
   the gap diagnosis, which toggles one effect at a time).

Interpolation rules per feature column: ``linear`` (continuous signals), ``hold`` (zero-order hold:
the last truth sample at or before the instant; commands) and ``quat`` (spherical interpolation).
Before the first truth sample the first value is held.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from flightlog import FieldSpec, Flight, Stream
from flightlog.errors import MissingStreamError, ValidationError

from ._math import jit, slerp
from .clock import ClockParams, last_index_at_or_before

TruthLike = Flight | Stream | Mapping[str, Any]


# ---------------------------------------------------------------------------------------- truth
class _TruthArrays(dict):
    """The dict :func:`truth_arrays` returns; remembers which fields were found finite, so that
    the models sharing one truth (the suite) check each field once."""

    finite: set[str]

    def __init__(self, *args: Any):
        super().__init__(*args)
        self.finite = set()


def truth_arrays(truth: TruthLike) -> dict[str, np.ndarray]:
    """The truth as ``{"t": (n,), field: (n, ...)}`` float arrays, from a Flight, Stream or dict.

    A :class:`~flightlog.Flight` must hold a ``truth`` stream. Raises
    :class:`~flightlog.errors.ValidationError` for a missing, non-1-D or non-increasing ``t``.
    """
    if isinstance(truth, Flight):
        truth = truth["truth"]
    if isinstance(truth, Stream):
        out = _TruthArrays({"t": truth.t})
        out.update(truth.fields)
        return out
    if not isinstance(truth, Mapping):
        raise ValidationError(f"truth must be a Flight, a Stream or a mapping, got {type(truth).__name__}")
    if "t" not in truth:
        raise MissingStreamError(f"truth: has no time 't' (has {sorted(truth)})")
    out = _TruthArrays((k, np.asarray(v)) for k, v in truth.items())
    if out["t"].ndim == 0:  # one sample given without its leading axis
        out = _TruthArrays((k, v[None, ...]) for k, v in out.items())
    t = np.asarray(out["t"], dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValidationError(f"truth: time 't' must be 1-D and non-empty, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValidationError("truth: time 't' is not finite")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise ValidationError(f"truth: time 't' is not strictly increasing at sample {i + 1}")
    out["t"] = t
    return out


def truth_field(
    truth: Mapping[str, np.ndarray],
    name: str,
    trailing: tuple[int | None, ...],
    model: str,
    default: float | np.ndarray | None = None,
) -> np.ndarray:
    """Field ``name`` of ``truth`` as float64 ``(n, *trailing)``; ``None`` in trailing: any size.

    A missing field is replaced by ``default`` broadcast to the shape when a default is given,
    otherwise :class:`~flightlog.errors.MissingStreamError` names it and the model needing it.
    """
    n = truth["t"].shape[0]
    if name not in truth:
        if default is None:
            raise MissingStreamError(f"truth: missing field '{name}' needed by the {model} model")
        shape = (n,) + tuple(1 if s is None else s for s in trailing)
        return np.broadcast_to(np.asarray(default, dtype=np.float64), shape).copy()
    arr = np.asarray(truth[name], dtype=np.float64)
    ok = arr.ndim == 1 + len(trailing) and arr.shape[0] == n
    if ok:
        for s, a in zip(trailing, arr.shape[1:], strict=False):
            ok = ok and (s is None or s == a)
    if not ok:
        want = "(n" + "".join(f", {'k' if s is None else s}" for s in trailing) + ")"
        raise ValidationError(
            f"truth field '{name}': has shape {arr.shape}, the {model} model needs {want} with n = {n}"
        )
    checked = getattr(truth, "finite", None)
    if checked is None or name not in checked:
        if not np.isfinite(arr).all():
            raise ValidationError(
                f"truth field '{name}': has non-finite values (needed by the {model} model)"
            )
        if checked is not None and arr is truth[name]:
            checked.add(name)
    return arr


# ------------------------------------------------------------------------------- random streams
def spawn_generators(rng: np.random.Generator, n: int) -> list[np.random.Generator]:
    """``n`` independent child generators seeded from ``rng`` (consumes ``rng`` deterministically)."""
    if not isinstance(rng, np.random.Generator):
        raise ValidationError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    seeds = rng.integers(0, 2**63 - 1, size=(n, 4), dtype=np.int64)
    return [np.random.default_rng([int(x) for x in row]) for row in seeds]


# ---------------------------------------------------------------------------- Gauss-Markov noise
class GaussMarkov:
    """Sums of first-order Gauss-Markov processes on a uniform clock, exactly discretised.

    Each pole ``p`` (correlation time ``tau_p``, stationary standard deviation ``sigma_p,c`` on
    channel ``c``) follows ``b[k] = phi_p b[k-1] + sigma_p,c sqrt(1 - phi_p^2) w[k]``,
    ``phi_p = exp(-dt / tau_p)``, started from its stationary distribution; the output is the sum
    over poles. The drive ``w`` comes in as rows of ``n_poles * n_channels`` standard normals.
    """

    def __init__(self, taus_s: np.ndarray, sigmas: np.ndarray, dt_s: float, initial_normals: np.ndarray):
        self.taus_s = np.asarray(taus_s, dtype=np.float64).reshape(-1)
        self.sigmas = np.asarray(sigmas, dtype=np.float64).reshape(self.taus_s.size, -1)
        self.n_poles, self.n_channels = self.sigmas.shape
        phi = np.exp(-dt_s / self.taus_s)
        self._phi = np.repeat(phi, self.n_channels)  # column p * C + c
        self._gain = (self.sigmas * np.sqrt(1.0 - phi**2)[:, None]).reshape(-1)
        b_prev = self.sigmas * np.asarray(initial_normals, dtype=np.float64).reshape(self.sigmas.shape)
        self._state = b_prev.reshape(-1).copy()  # b[k-1] per column p * C + c

    @property
    def n_drive(self) -> int:
        return self.n_poles * self.n_channels

    def step(self, w: np.ndarray) -> np.ndarray:
        """Bias samples (n, n_channels) for drive rows ``w`` (n, n_drive)."""
        out = np.empty((w.shape[0], self.n_channels))
        _gauss_markov_kernel(np.asarray(w, dtype=np.float64), self._gain, self._phi, self._state, out)
        return out


@jit
def _gauss_markov_kernel(w, gain, phi, state, out):  # pragma: no cover - compiled
    """``b[k] = phi b[k-1] + gain w[k]`` per column (state updated in place), summed over poles."""
    c_n = out.shape[1]
    n_poles = state.shape[0] // c_n
    for k in range(w.shape[0]):
        for j in range(state.shape[0]):
            state[j] = w[k, j] * gain[j] + phi[j] * state[j]
        for c in range(c_n):
            acc = state[c]
            for p in range(1, n_poles):
                acc = acc + state[p * c_n + c]
            out[k, c] = acc


def flicker_poles(tau_min_s: float, tau_max_s: float, poles_per_decade: float) -> tuple[np.ndarray, float]:
    """Correlation times of a Gauss-Markov bank approximating flicker noise, and ``ln r``.

    Poles are log-spaced from ``tau_min`` to ``tau_max`` with ratio ``r``; giving every pole the
    variance ``B^2 ln(r) / pi`` makes the summed two-sided PSD ``sum 2 s^2 T / (1 + (2 pi f T)^2)``
    approach ``B^2 / (2 pi f)`` between the corner frequencies, the flicker (bias-instability)
    spectrum of IEEE Std 952-1997 Annex C whose Allan deviation is flat at
    ``sqrt(2 ln 2 / pi) B = 0.664 B``.
    """
    if not (tau_min_s > 0 and tau_max_s >= tau_min_s and poles_per_decade > 0):
        raise ValidationError(
            f"bias band: need 0 < tau_min <= tau_max and poles_per_decade > 0, got "
            f"{tau_min_s}, {tau_max_s}, {poles_per_decade}"
        )
    decades = np.log10(tau_max_s / tau_min_s)
    n = max(1, int(round(decades * poles_per_decade)) + 1)
    if n == 1:
        return np.array([tau_max_s]), np.log(10.0) / poles_per_decade
    taus = np.logspace(np.log10(tau_min_s), np.log10(tau_max_s), n)
    return taus, float(np.log(taus[1] / taus[0]))


# --------------------------------------------------------------------------------- model engine
@dataclass
class SensorChunk:
    """Measurements emitted by one :meth:`ClockedSensorModel.feed` call (possibly none)."""

    t: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    truth: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.size)


class ChunkStore:
    """The rows of chunks appended in order, kept in arrays that grow geometrically: no list of
    every piece held until the end and no concatenation then (which would hold every stream
    twice). Small pieces (the streaming models' one-step chunks) are gathered up to
    :data:`FLUSH_ROWS` rows and written together, which keeps an append cheap.

    :meth:`reserve` sizes the arrays once when the final number of rows is known (a flight of
    known length); rows past it are still taken, by growing. :meth:`columns` returns views.
    """

    FLUSH_ROWS = 2048

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] | None = None
        self._n = 0
        self._reserved = 0
        self._pending: list[Mapping[str, np.ndarray]] = []
        self._pending_rows = 0

    def __len__(self) -> int:
        return self._n + self._pending_rows

    def reserve(self, rows: int) -> None:
        """Room for ``rows`` rows in all (taken at the first write, or now if already started)."""
        self._reserved = max(self._reserved, int(rows))
        if self._arrays is not None and self._capacity < self._reserved:
            self._grow(self._reserved)

    @property
    def _capacity(self) -> int:
        return next(iter(self._arrays.values())).shape[0] if self._arrays else 0

    def _grow(self, capacity: int) -> None:
        grown = {}
        for key, a in self._arrays.items():
            b = np.empty((capacity,) + a.shape[1:], dtype=a.dtype)
            b[: self._n] = a[: self._n]
            grown[key] = b
        self._arrays = grown

    def append(self, columns: Mapping[str, np.ndarray]) -> None:
        """Append the rows of ``columns`` (every array with the same number of rows)."""
        m = len(next(iter(columns.values())))
        if m == 0:
            return
        self._pending.append(columns)
        self._pending_rows += m
        if self._pending_rows >= self.FLUSH_ROWS:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        m = self._pending_rows
        first = self._pending[0]
        if self._arrays is None:
            cap = max(self._reserved, m)
            self._arrays = {
                k: np.empty((cap,) + np.shape(v)[1:], dtype=np.asarray(v).dtype) for k, v in first.items()
            }
        elif self._n + m > self._capacity:
            self._grow(max(2 * self._capacity, self._n + m))
        for key, a in self._arrays.items():
            np.concatenate([piece[key] for piece in self._pending], out=a[self._n : self._n + m])
        self._n += m
        self._pending = []
        self._pending_rows = 0

    def columns(self) -> dict[str, np.ndarray]:
        """Every column so far (views of the first ``len(self)`` rows)."""
        self._flush()
        return {k: a[: self._n] for k, a in (self._arrays or {}).items()}


@dataclass
class SensorResult:
    """A sensor's stream, the sensor-side truth on the same stamps, and its static calibration."""

    stream: Stream
    sensor_truth: dict[str, np.ndarray]
    calibration: dict[str, Any]


FeatureGroup = tuple[str, int, int]  # (interpolation mode, first column, end column)


_MODES = {"linear": 0, "hold": 1, "quat": 2}


@jit
def _block_mean(rows, pos, m, out):  # pragma: no cover - compiled
    """``out[i] = (rows[p - m + 1] + ... + rows[p]) / m`` for ``p = pos[i]``, summed in that order."""
    for i in range(pos.shape[0]):
        p0 = pos[i] - (m - 1)
        for c in range(rows.shape[1]):
            acc = rows[p0, c]
            for j in range(1, m):
                acc = acc + rows[p0 + j, c]
            out[i, c] = acc / m


@jit
def _interp_kernel(th, fh, r, modes, out, ia, ib):  # pragma: no cover - compiled
    """Truth ``(th, fh)`` at the increasing instants ``r`` (module docstring's rules).

    Writes the ``linear`` (mode 0) and ``hold`` (mode 1) columns of ``out`` and, for every
    instant, the segment ``ia``, ``ib`` it falls in (``ia == ib == 0`` before the first sample),
    from which the caller interpolates the ``quat`` (mode 2) columns.
    """
    n = th.shape[0]
    idx = 0  # numpy.searchsorted(th, r[k], "left"), walked forward since r increases
    for k in range(r.shape[0]):
        rk = r[k]
        if k > 0 and rk < r[k - 1]:
            idx = 0
        while idx < n and th[idx] < rk:
            idx += 1
        i_b = min(idx, n - 1)
        i_a = max(i_b - 1, 0)
        ia[k] = i_a
        ib[k] = i_b
        if idx == 0:
            for c in range(fh.shape[1]):
                out[k, c] = fh[0, c]
            continue
        ta = th[i_a]
        tb = th[i_b]
        span = tb - ta
        for c in range(fh.shape[1]):
            fa = fh[i_a, c]
            fb = fh[i_b, c]
            if modes[c] == 0:
                out[k, c] = (fb - fa) / span * (rk - ta) + fa
            elif modes[c] == 1:
                out[k, c] = fb if rk == tb else fa
            else:
                out[k, c] = 0.0


class ClockedSensorModel:
    """Base of every clocked sensor model (see the module docstring for the contract).

    Subclasses set the class attributes and implement :meth:`_features`, :meth:`_internal` and
    :meth:`_output`; they call :meth:`_setup` from their ``__init__`` once their static draws are
    made.
    """

    sensor: ClassVar[str] = ""
    stream_name: ClassVar[str] = ""
    specs: ClassVar[dict[str, FieldSpec]] = {}
    truth_specs: ClassVar[dict[str, FieldSpec]] = {}

    def __init__(self, params: Any, rng: np.random.Generator):
        self.params = params
        self._rng_static, self._rng_internal, self._rng_output = spawn_generators(rng, 3)
        self._store = ChunkStore()

    # --------------------------------------------------------------- configuration (subclass)
    def _setup(
        self,
        clock: ClockParams,
        feature_groups: Sequence[FeatureGroup],
        oversample: int = 1,
        decimation: str = "pick",
        latency_s: float = 0.0,
        n_internal_noise: int = 0,
        n_output_noise: int = 0,
    ) -> None:
        if int(oversample) != oversample or oversample < 1:
            raise ValidationError(f"{self.sensor}: oversample must be a positive integer, got {oversample}")
        if decimation not in ("pick", "mean"):
            raise ValidationError(f"{self.sensor}: decimation must be 'pick' or 'mean', got {decimation!r}")
        if not (latency_s >= 0 and np.isfinite(latency_s)):
            raise ValidationError(f"{self.sensor}: latency must be >= 0, got {latency_s}")
        self.clock = clock
        self.m = int(oversample)
        self.decimation = decimation
        self.latency_s = float(latency_s)
        self.feature_groups = list(feature_groups)
        self.n_internal_noise = int(n_internal_noise)
        self.n_output_noise = int(n_output_noise)
        self.dt_internal = clock.period_s / self.m
        self.dt_output = clock.period_s
        self._j0 = -(self.m - 1) if decimation == "mean" else 0
        self._started = False
        self._first = 0.0
        self._j_next = self._j0
        self._t_hist = np.empty(0)
        self._f_hist: np.ndarray | None = None
        self._block: np.ndarray | None = None  # last m-1 internal rows (mean decimation)
        self._modes: np.ndarray | None = None  # interpolation mode per feature column

    def _features(self, truth: Mapping[str, np.ndarray]) -> np.ndarray:
        """Per-truth-sample quantities to interpolate, (n, k); elementwise only."""
        raise NotImplementedError

    def _internal(self, t: np.ndarray, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Internal-clock stage (filters, vibration, clipping), (n_int, p); default identity."""
        return x

    def _output(
        self, t: np.ndarray, y: np.ndarray, w: np.ndarray
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Output-clock stage: fields and sensor-side truth for the stamps ``t``."""
        raise NotImplementedError

    def calibration(self) -> dict[str, Any]:
        """Static (turn-on) errors drawn for this unit, JSON-friendly."""
        return {}

    # --------------------------------------------------------------------------- public API
    def step(self, sample: Mapping[str, Any]) -> SensorChunk:
        """Feed one truth sample (``{"t": float, field: value}``); returns the new measurements."""
        return self.feed(sample)

    def feed(self, truth: TruthLike) -> SensorChunk:
        """Feed truth samples later than those already fed; returns the new measurements."""
        return self.feed_arrays(truth_arrays(truth))

    def feed_arrays(self, d: Mapping[str, np.ndarray]) -> SensorChunk:
        """:meth:`feed` for truth already normalised by :func:`truth_arrays` (no second check)."""
        t = d["t"]
        if self._t_hist.size and t[0] <= self._t_hist[-1]:
            raise ValidationError(
                f"{self.sensor}: truth time went backwards ({t[0]:.6f} s after {self._t_hist[-1]:.6f} s)"
            )
        f = np.asarray(self._features(d), dtype=np.float64)
        if not self._started:
            self._started = True
            self._first = float(t[0]) + self.clock.offset_s
            self._f_hist = f[:0]
        self._t_hist = np.concatenate([self._t_hist, t])
        self._f_hist = np.concatenate([self._f_hist, f], axis=0)
        chunk = self._advance(float(t[-1]))
        self._trim_history()
        if len(chunk):
            self._store.append(
                {"t": chunk.t}
                | {"f:" + k: v for k, v in chunk.fields.items()}
                | {"s:" + k: v for k, v in chunk.truth.items()}
            )
        return chunk

    def output_samples(self, duration_s: float) -> int:
        """At least the number of output samples ``duration_s`` seconds of truth give."""
        return int(math.ceil(max(duration_s, 0.0) / self.clock.period_s)) + 2

    def reserve(self, duration_s: float) -> None:
        """Room for the output samples of ``duration_s`` seconds of truth (a flight of known
        length): the stream is then written in place as it is produced."""
        self._store.reserve(self.output_samples(duration_s))

    def result(self) -> SensorResult:
        """Everything emitted so far as one stream plus the sensor-side truth."""
        if not len(self._store):
            raise ValidationError(
                f"{self.sensor}: no sample emitted (truth shorter than the clock offset "
                f"{self.clock.offset_s} s, or no truth fed)"
            )
        cols = self._store.columns()
        fields = {k[2:]: v for k, v in cols.items() if k.startswith("f:")}
        truth = {k[2:]: v for k, v in cols.items() if k.startswith("s:")}
        stream = Stream(self.stream_name, cols["t"], fields, {k: self.specs[k] for k in fields})
        return SensorResult(stream, truth, self.calibration())

    def run(self, truth: TruthLike) -> SensorResult:
        """Bulk form: feed the whole truth at once and return the result."""
        self.feed(truth)
        return self.result()

    # ------------------------------------------------------------------------------ internals
    def _stamps_internal(self, j: np.ndarray) -> np.ndarray:
        return self._first + j * self.dt_internal

    def _advance(self, t_last: float) -> SensorChunk:
        j_last = last_index_at_or_before(self._first, self.dt_internal, t_last)
        if j_last < self._j_next:
            return SensorChunk(np.empty(0))
        j = np.arange(self._j_next, j_last + 1, dtype=np.int64)
        self._j_next = j_last + 1
        stamps = self._stamps_internal(j.astype(np.float64))
        x = self._interpolate(stamps - self.latency_s)
        w = self._rng_internal.standard_normal((j.size, self.n_internal_noise))
        y = np.asarray(self._internal(stamps, x, w), dtype=np.float64)
        # output rows: the internal samples j >= 0 with j % m == 0, i.e. j = j_out, j_out + m, ...
        j_out = max(int(j[0]), 0)
        j_out += -j_out % self.m
        is_out = np.arange(j_out - int(j[0]), j.size, self.m)  # their rows in y
        if self.decimation == "mean" and self.m > 1:
            rows = y if self._block is None else np.concatenate([self._block, y], axis=0)
            offset = rows.shape[0] - y.shape[0]
            pos = is_out + offset
            y_out = np.empty((pos.size, rows.shape[1]))
            _block_mean(rows, pos, self.m, y_out)
            self._block = rows[-(self.m - 1) :]
        else:
            y_out = y[is_out]
        if y_out.shape[0] == 0:
            return SensorChunk(np.empty(0))
        k = (j[is_out] // self.m).astype(np.float64)
        t_out = self._first + k * self.dt_output
        w_out = self._rng_output.standard_normal((t_out.size, self.n_output_noise))
        fields, truth = self._output(t_out, y_out, w_out)
        return SensorChunk(t_out, fields, truth)

    def _interpolate(self, r: np.ndarray) -> np.ndarray:
        fh = self._f_hist
        if self._modes is None:
            self._modes = np.zeros(fh.shape[1], dtype=np.int64)
            for mode, c0, c1 in self.feature_groups:
                if mode not in _MODES:  # pragma: no cover - configuration error
                    raise ValidationError(f"{self.sensor}: unknown interpolation {mode!r}")
                self._modes[c0:c1] = _MODES[mode]
        out = np.empty((r.size, fh.shape[1]))
        ia = np.empty(r.size, dtype=np.int64)
        ib = np.empty(r.size, dtype=np.int64)
        _interp_kernel(self._t_hist, fh, r, self._modes, out, ia, ib)
        for mode, c0, c1 in self.feature_groups:
            if mode == "quat":
                th = self._t_hist
                ta, tb = th[ia], th[ib]
                before = ia == ib  # only before the first sample (times strictly increase)
                span = np.where(before, 1.0, tb - ta)
                s = np.clip((r - ta) / span, 0.0, 1.0)
                v = slerp(fh[ia, c0:c1], fh[ib, c0:c1], s)
                out[:, c0:c1] = np.where(before[:, None], fh[0, c0:c1], v)
        return out

    def _trim_history(self) -> None:
        r_next = self._first + self._j_next * self.dt_internal - self.latency_s
        idx = int(np.searchsorted(self._t_hist, r_next, side="left"))
        keep = max(idx - 1, 0)
        if keep > 0:
            self._t_hist = self._t_hist[keep:]
            self._f_hist = self._f_hist[keep:]


def params_check(condition: bool, sensor: str, message: str) -> None:
    """Raise a one-line :class:`ValidationError` ``"<sensor> parameters: <message>"`` if false."""
    if not condition:
        raise ValidationError(f"{sensor} parameters: {message}")


# ------------------------------------------------------------------------------------- registry
#: effect name -> (sensor, name of the boolean switch on that sensor's parameter dataclass)
SENSOR_EFFECT_SWITCHES: dict[str, tuple[str, str]] = {}


def register_sensor_effects(sensor: str, params_cls: type, switches: Mapping[str, str]) -> None:
    """Register ``<sensor>_<switch>`` in :data:`sim.effects.registry.EFFECTS` for each switch.

    ``switches`` maps the name of a boolean field of ``params_cls`` to a one-line description;
    the registry's ``default_on`` is that field's default.
    """
    import dataclasses

    from sim.effects.registry import register_effect

    defaults = {f.name: f.default for f in dataclasses.fields(params_cls)}
    for switch, description in switches.items():
        if not isinstance(defaults.get(switch), bool):
            raise TypeError(f"{params_cls.__name__}.{switch} is not a boolean switch")
        name = f"{sensor}_{switch}"
        register_effect(name, f"sensor:{sensor}", params_cls, description, default_on=defaults[switch])
        SENSOR_EFFECT_SWITCHES[name] = (sensor, switch)
