"""A stream: one clock and named fields sampled on it.

A :class:`Stream` has ``t`` (seconds, float64, strictly increasing, finite) and fields, each an
array whose first axis has ``len(t)`` samples (``(n,)`` for a scalar, ``(n, k)`` for a vector or
per-sensor columns). Every field declares a :class:`FieldSpec`: its unit (from
:data:`flightlog.units.KNOWN_UNITS`), its frame (from :data:`flightlog.units.KNOWN_FRAMES`) and how
it is resampled (``linear`` for continuous signals, ``hold`` for commands and labels, ``quat`` for
unit quaternions in (w, x, y, z) order).

Validation happens on construction and names the stream and field at fault.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .errors import ValidationError
from .units import KNOWN_FRAMES, KNOWN_UNITS

INTERPOLATIONS = ("linear", "hold", "quat")


@dataclass(frozen=True)
class FieldSpec:
    """Unit, frame and resampling rule of one field."""

    unit: str
    frame: str = ""
    interp: str = "linear"

    def to_dict(self) -> dict[str, str]:
        return {"unit": self.unit, "frame": self.frame, "interp": self.interp}

    @classmethod
    def coerce(cls, spec: FieldSpec | str | Mapping[str, str]) -> FieldSpec:
        """Accept a FieldSpec, a bare unit string, or a ``{"unit", "frame", "interp"}`` mapping."""
        if isinstance(spec, FieldSpec):
            return spec
        if isinstance(spec, str):
            interp = "hold" if spec in ("bool", "label") else "linear"
            return cls(unit=spec, interp=interp)
        return cls(**dict(spec))


class Stream:
    """Samples of named fields on one strictly increasing clock.

    Parameters
    ----------
    name:
        Stream name, e.g. ``"imu"``.
    t:
        Sample times in seconds; converted to float64.
    fields:
        Field name -> array with ``len(t)`` rows.
    specs:
        Field name -> :class:`FieldSpec` (or a unit string, or a mapping).
    """

    __slots__ = ("name", "t", "fields", "specs")

    def __init__(
        self,
        name: str,
        t: np.ndarray,
        fields: Mapping[str, np.ndarray],
        specs: Mapping[str, FieldSpec | str | Mapping[str, str]],
    ) -> None:
        if not name or "/" in name:
            raise ValidationError(f"invalid stream name {name!r}")
        self.name = name
        where = f"stream '{name}'"
        t_arr = np.asarray(t)
        if t_arr.ndim != 1:
            raise ValidationError(f"{where}: time 't' must be 1-D, got shape {t_arr.shape}")
        if t_arr.size == 0:
            raise ValidationError(f"{where}: has no samples")
        if not np.issubdtype(t_arr.dtype, np.number):
            raise ValidationError(f"{where}: time 't' is not numeric (dtype {t_arr.dtype})")
        t_arr = t_arr.astype(np.float64, copy=False)
        if not np.all(np.isfinite(t_arr)):
            i = int(np.flatnonzero(~np.isfinite(t_arr))[0])
            raise ValidationError(f"{where}: time 't' is not finite at sample {i}")
        if t_arr.size > 1:
            dt = np.diff(t_arr)
            if not np.all(dt > 0):
                i = int(np.flatnonzero(dt <= 0)[0])
                raise ValidationError(
                    f"{where}: time 't' is not strictly increasing at sample {i + 1} "
                    f"({t_arr[i]:.6f} s then {t_arr[i + 1]:.6f} s)"
                )
        self.t = t_arr
        if set(fields) != set(specs):
            missing = sorted(set(fields) ^ set(specs))
            raise ValidationError(f"{where}: fields and specs disagree on {missing}")
        if not fields:
            raise ValidationError(f"{where}: has no fields")
        self.fields: dict[str, np.ndarray] = {}
        self.specs: dict[str, FieldSpec] = {}
        for key, values in fields.items():
            fwhere = f"{where} field '{key}'"
            if not key or "/" in key or key == "t":
                raise ValidationError(f"{where}: invalid field name {key!r}")
            try:
                spec = FieldSpec.coerce(specs[key])
            except (TypeError, ValueError):
                raise ValidationError(f"{fwhere}: invalid spec {specs[key]!r}") from None
            if spec.unit not in KNOWN_UNITS:
                raise ValidationError(f"{fwhere}: unknown unit {spec.unit!r}")
            if spec.frame not in KNOWN_FRAMES:
                raise ValidationError(f"{fwhere}: unknown frame {spec.frame!r}")
            if spec.interp not in INTERPOLATIONS:
                raise ValidationError(f"{fwhere}: unknown interpolation {spec.interp!r}")
            arr = np.asarray(values)
            if arr.ndim == 0 or arr.shape[0] != t_arr.size:
                raise ValidationError(
                    f"{fwhere}: has {arr.shape[0] if arr.ndim else 0} samples, time has {t_arr.size}"
                )
            if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_):
                raise ValidationError(f"{fwhere}: is not numeric (dtype {arr.dtype})")
            if np.issubdtype(arr.dtype, np.inexact) and not np.all(np.isfinite(arr)):
                bad = np.flatnonzero(~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1))
                raise ValidationError(
                    f"{fwhere}: has non-finite values (NaN or inf) at sample {int(bad[0])} "
                    f"(t = {t_arr[bad[0]]:.6f} s), {bad.size} samples in all"
                )
            if spec.interp == "quat" and (arr.ndim != 2 or arr.shape[1] != 4):
                raise ValidationError(f"{fwhere}: a quaternion field needs shape (n, 4), got {arr.shape}")
            self.fields[key] = arr
            self.specs[key] = spec

    # ------------------------------------------------------------------ basic properties
    def __len__(self) -> int:
        return int(self.t.size)

    def __getitem__(self, key: str) -> np.ndarray:
        if key == "t":
            return self.t
        try:
            return self.fields[key]
        except KeyError:
            from .errors import MissingStreamError

            raise MissingStreamError(
                f"stream '{self.name}' has no field '{key}' (has {sorted(self.fields)})"
            ) from None

    def __contains__(self, key: str) -> bool:
        return key in self.fields

    def __repr__(self) -> str:
        return f"Stream({self.name!r}, n={len(self)}, rate={self.rate_hz:.1f} Hz, fields={list(self.fields)})"

    @property
    def duration(self) -> float:
        """Time from first to last sample, in seconds."""
        return float(self.t[-1] - self.t[0])

    @property
    def rate_hz(self) -> float:
        """Mean sample rate in Hz (0 for a single sample)."""
        return (len(self) - 1) / self.duration if len(self) > 1 and self.duration > 0 else 0.0

    def gaps(self, factor: float = 5.0) -> list[tuple[float, float]]:
        """Intervals ``(t_start, t_end)`` where the step exceeds ``factor`` times the median step."""
        if len(self) < 3:
            return []
        dt = np.diff(self.t)
        med = float(np.median(dt))
        idx = np.flatnonzero(dt > factor * med)
        return [(float(self.t[i]), float(self.t[i + 1])) for i in idx]

    def equals(self, other: Stream) -> bool:
        """Bit-identical comparison of time, fields, dtypes and specs."""
        if self.name != other.name or set(self.fields) != set(other.fields):
            return False
        if self.t.dtype != other.t.dtype or not np.array_equal(self.t, other.t):
            return False
        for k, v in self.fields.items():
            w = other.fields[k]
            if v.dtype != w.dtype or v.shape != w.shape or v.tobytes() != w.tobytes():
                return False
            if self.specs[k] != other.specs[k]:
                return False
        return True

    # ------------------------------------------------------------------ operations
    def slice(self, t0: float | None = None, t1: float | None = None) -> Stream:
        """Samples with ``t0 <= t <= t1``; raises if none remain."""
        lo = 0 if t0 is None else int(np.searchsorted(self.t, t0, side="left"))
        hi = len(self) if t1 is None else int(np.searchsorted(self.t, t1, side="right"))
        if hi <= lo:
            raise ValidationError(f"stream '{self.name}': no samples between {t0} s and {t1} s")
        return Stream(self.name, self.t[lo:hi], {k: v[lo:hi] for k, v in self.fields.items()}, self.specs)

    def with_fields(
        self, fields: Mapping[str, np.ndarray], specs: Mapping[str, FieldSpec | str | Mapping[str, str]]
    ) -> Stream:
        """This stream with more fields on the same clock; only the new fields are checked (the
        stream's own were when it was made)."""
        clash = sorted(set(fields) & set(self.fields))
        if clash:
            raise ValidationError(f"stream '{self.name}': already has fields {clash}")
        added = Stream(self.name, self.t, fields, specs)
        out = object.__new__(Stream)
        out.name, out.t = self.name, self.t
        out.fields = {**self.fields, **added.fields}
        out.specs = {**self.specs, **added.specs}
        return out

    def shift(self, dt: float) -> Stream:
        """The same samples with time shifted by ``dt`` seconds."""
        return Stream(self.name, self.t + dt, self.fields, self.specs)

    def resample(self, t_new: np.ndarray) -> Stream:
        """This stream on the clock ``t_new``, each field by its own rule.

        ``linear``: linear interpolation, held constant beyond the ends. ``hold``: zero-order hold
        (the last sample at or before each time; the first sample before the stream starts).
        ``quat``: spherical interpolation (scipy ``Slerp``), clamped at the ends, output (w,x,y,z).
        """
        from .resample import resample_field

        t_new = np.asarray(t_new, dtype=np.float64)
        fields = {k: resample_field(self.t, v, t_new, self.specs[k].interp) for k, v in self.fields.items()}
        return Stream(self.name, t_new, fields, self.specs)
