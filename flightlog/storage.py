"""HDF5 storage of one flight per file.

Layout (schema version 2)::

    /                        attrs: format = "aio-flight", schema_version = 2,
                                    metadata = JSON text of Flight.metadata,
                                    software_version = version of the "aio-testbed" package
    /streams/<name>/t        float64 (n,), seconds, strictly increasing
    /streams/<name>/<field>  (n, ...) array, attrs: unit, frame, interp (see
                             flightlog.stream.FieldSpec), and for an encoded field:
                             scale (float64), offset (int64), dtype ("float64" / "float32")

A field is stored in one of three ways (``_encode``), and :func:`load_flight` gives back a float
array in the field's SI unit for every float field:

* **integer counts** when every value is an integer multiple of one step ``q`` (a sensor's
  quantisation: the simulated magnetometer's 3 mG, the barometer's 1 Pa and 0.01 degC, the
  anemometers' 1/140 slm, the ESC telemetry's 100/7 rpm, see ``sim/sensors/*.py``): the smallest
  of int8 / int16 / int32 that holds ``k - offset`` with ``value = (stored + offset) * scale``
  computed in float64, ``scale = q``. The encoder checks that this formula gives back every value
  exactly before it uses it, so quantised values read back exactly (a negative zero reads back as
  +0; under ``precision="exact"`` a field with one is stored as floats instead). The step is found
  from the values (the smallest gap between distinct values of a sample, then refined to the
  float64 number that reproduces them), so any producer's quantised data benefit without
  declaring anything, and a non-quantised field costs one ``numpy.unique`` of at most 8192 values.
* **float32** when the values are float32 numbers already (a PX4 log's topics; float64 arrays
  of float32 numbers carry ``dtype = "float64"`` and read back as float64, bit for bit), or when
  the flight's precision allows it (below): the rounding error is at most half a float32 unit in the
  last place, ``|x32 - x| <= 2**-24 |x|`` (relative 6e-8; ``2**-150`` below float32's smallest
  normal number, 1.2e-38). Values beyond float32's range keep float64. For the simulator's
  streams: the IMU's published accelerometer and gyro (16-bit counts of 4.8e-3 m/s^2 and
  1.1e-3 rad/s before PX4's low-pass, float32 in PX4's ``sensor_combined``) err by at most
  7.6e-6 m/s^2 and 1.9e-6 rad/s up to the +-16 g / +-2000 deg/s ranges, below 1/500 of a count;
  truth positions with coordinates below 16 m (the arena is 8 x 8 x 3 m) by 4.8e-7 m, so float32
  keeps sub-micrometre positions there and needs no shift to an origin; velocities below 16 m/s
  by 4.8e-7 m/s; quaternion components by 3.0e-8 (an attitude error below 1.2e-7 rad).
* **as it is** otherwise (float64, ints, bools): bit-identical.

``t`` is always float64, stored as it is. Precision is the producer's choice, taken from
``flight.metadata["storage_precision"]`` (or the ``precision`` argument of :func:`save_flight`):
``"exact"`` (the default; every array round-trips bit for bit, with its dtype) or ``"float32"``
(float64 fields may be rounded to float32 as above and then read back as float32 arrays, as a
PX4 log's fields are), as one string or a mapping of ``"*"`` / stream name / ``"stream.field"``
to either, the most specific entry winning. The simulator declares ``"float32"`` for its
flights. Reading them back as float64 would cost more load time than the whole read of a
contiguous float32 file (measured with ``bench/bench_load.py``: 1.13x the time of schema 1
instead of 0.57x), and every consumer already takes float32 fields from real logs.

Compression: by default every dataset of at least ``_MIN_COMPRESS_BYTES`` is chunked (about
``_CHUNK_BYTES`` per chunk) and compressed with Blosc (HDF5 filter 32001, from the ``hdf5plugin``
package: its byte shuffle, then LZ4 at level 5, ``"blosc-lz4"``); ``"blosc-zstd"`` is Blosc with
Zstandard at level 1, ``"lzf"`` the shuffle filter and h5py's lzf codec, ``"gzip"`` the shuffle
filter and zlib (level ``_GZIP_LEVEL``, readable by any HDF5 tool without a plugin), and
``compression=None`` writes contiguous datasets. Importing this module imports ``hdf5plugin``,
which registers its filters with the HDF5 library, so a file written with any of these reads back
wherever this module does. The figures behind the default are at ``DEFAULT_COMPRESSION``. Files
written by earlier versions (schema version 1: every field as it is, contiguous) and schema 2
files written with lzf, gzip or no compression read unchanged.

Groups are created with ``track_order=True`` so streams and fields come back in the order they
were written. Metadata is JSON text: nested dicts, lists, numbers, strings, booleans and null
survive (tuples come back as lists, as with any JSON).

Files use the HDF5 1.10 object format (``libver=("v110", "v114")``): metadata blocks carry
checksums, so most corruption of the file structure is detected on open instead of yielding
garbage, and any HDF5 library from 1.10 on reads them.

Writing is atomic: the file is written to ``.<name>.tmp-<pid>-<token>`` in the target folder,
flushed to disk and renamed over ``path`` with :func:`os.replace`. If anything fails (including
``KeyboardInterrupt``) the temporary file is removed and an existing file at ``path`` is left as it
was.

Reading never lets an h5py or OS error escape: a missing, truncated, corrupt or foreign file raises
:class:`~flightlog.errors.FormatError` and a file whose content violates the data model (NaN, a
non-increasing clock, a length mismatch written by some other tool) raises
:class:`~flightlog.errors.ValidationError`; both with one line that starts with the path. Files
written by other tools may omit a field's ``frame`` and ``interp`` attributes (read as ``""`` and
``"linear"``); ``unit`` is required. The raw numbers carry no checksum inside the file; datasets
keep a SHA-256 of every file in their manifest (:mod:`flightlog.dataset`).
"""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

import h5py
import hdf5plugin  # registers the Blosc filter with HDF5 before any file is opened
import numpy as np

from .errors import FlightLogError, FormatError, ValidationError
from .flight import Flight
from .stream import Stream

SCHEMA_VERSION = 2
#: versions this software reads: 1 (every field as it is) and 2 (encoded fields, compression)
READABLE_SCHEMA_VERSIONS = (1, 2)
FORMAT_NAME = "aio-flight"
PACKAGE_NAME = "aio-testbed"

#: HDF5 object-format bounds: 1.10 format (checksummed metadata), readable by HDF5 >= 1.10.
_LIBVER = ("v110", "v114")
#: Blosc codecs (inner codec, level), applied after Blosc's byte shuffle
_BLOSC_CODECS = {"blosc-lz4": ("lz4", 5), "blosc-zstd": ("zstd", 1)}
_COMPRESSIONS = (None, *_BLOSC_CODECS, "lzf", "gzip")
#: The default codec, chosen with ``python bench/bench_load.py`` (a generated 3-minute manual
#: flight, 200.6 s with floor, takeoff and landing, on the shared 2-core development machine under
#: the load of other work; medians of 7-15 rounds, each round loading every file once, of the
#: ratio to the schema 1 load of the same round): schema 1 0.80 MB per second of flight;
#: schema 2 contiguous 0.41 MB/s, loading in 0.55-0.61x the time of schema 1; blosc-lz4
#: 0.219 MB/s, loading in 0.84-0.88x (0.78-0.81x right after the file left the page cache) and
#: saving like schema 1 (0.26 s against 0.20 s); blosc-zstd 0.222 MB/s but 1.5x; lzf 0.216 MB/s
#: and gzip 0.19 MB/s, 2.4-2.7x (h5py's lzf and zlib decompress slowly). blosc-lz4 is the only
#: codec offered here that meets both 0.25 MB per flight-second and loading no slower than
#: schema 1; of the other hdf5plugin codecs tried (the bench's candidates), Blosc with LZ4HC
#: (0.204 MB/s, ~0.8x) saves 4x slower, and Bitshuffle-LZ4, plain LZ4 or Zstd after HDF5's
#: shuffle and Blosc2-LZ4 load no faster. ``compression=None`` is there when load time matters
#: more than disk.
DEFAULT_COMPRESSION = "blosc-lz4"
_GZIP_LEVEL = 4
#: Target chunk size in bytes when a compression filter is used (``bench/bench_load.py`` compares
#: 1 MiB and 4 MiB: no difference in load time beyond the machine's noise, so the smaller one,
#: which keeps a partial read and the memory of a chunk small).
_CHUNK_BYTES = 1 << 18
#: Datasets smaller than this are stored contiguous even with compression (not worth a chunk).
_MIN_COMPRESS_BYTES = 4096
PRECISIONS = ("exact", "float32")
#: metadata key where a producer states the precision its streams need (module docstring)
PRECISION_KEY = "storage_precision"
#: values sampled to look for a quantisation step before checking the whole field
_GRID_SAMPLE = 8192
_INT_TYPES = (np.int8, np.int16, np.int32)


@lru_cache(maxsize=1)
def software_version() -> str:
    """Installed version of the ``aio-testbed`` package, or ``"unknown"`` (looked up once: every
    saved file and every simulated flight's metadata records it)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(PACKAGE_NAME)
    except PackageNotFoundError:
        return "unknown"


def make_folder(path: str | os.PathLike[str]) -> Path:
    """``path`` as a folder, created with its parents if needed; a path that is a file, or lies
    under one, raises one :class:`FormatError` line naming it."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise FormatError(f"{path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FormatError(f"{path}: cannot create the folder: {exc.strerror or exc}") from None
    return path


# ---------------------------------------------------------------------------------------- encoding
def remove_stale_temporaries(folder: str | Path) -> int:
    """Remove the staged files a killed writer left in ``folder`` (the ``.<name>.tmp-*`` of
    :func:`save_flight`, :func:`write_bytes_atomic` and :meth:`flightlog.dataset.Dataset.write`);
    returns how many. Only while no writer is at work there."""
    n = 0
    for p in Path(folder).glob(".*.tmp-*"):
        try:
            p.unlink()
            n += 1
        except OSError:
            pass
    return n


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, flushed to disk,
    then renamed over ``path``; on any failure the temporary file is removed and ``path`` is left
    as it was. Every small output of the project (manifests, model files, reports, figures) goes
    through here; flights have :func:`save_flight`."""
    path = Path(path)
    tmp = path.parent / f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def find_grid(values: np.ndarray, *, keep_zero_sign: bool = True) -> tuple[float, int, np.dtype] | None:
    """``(scale, offset, int dtype)`` such that ``(stored + offset) * scale`` in float64 gives back
    every value of the float array ``values`` (``stored`` the counts minus ``offset``), or None.

    The step is sought on a sample of at most ``_GRID_SAMPLE`` values: the smallest gap between
    their distinct values, refined to the float64 step that reproduces the sample (the ratio of
    its largest value to its count, and that ratio's neighbours), then checked on every value.
    ``keep_zero_sign``: a field holding a negative zero (which counts cannot give back) has no
    grid; otherwise -0 reads back as +0. The step is found when two of the sampled values are at
    most 8 steps apart (always so for a sensor's stream, whose noise visits neighbouring counts);
    a field whose step is not found is stored as floats.
    """
    flat = np.asarray(values).reshape(-1)
    if flat.dtype.kind != "f" or flat.size < 2:
        return None
    half = _GRID_SAMPLE // 2
    sample = np.concatenate([flat[:half], flat[:: max(1, flat.size // half)]]).astype(np.float64)
    distinct = np.unique(sample)
    if distinct.size < 2:
        return None  # constant so far: nothing to gain over compression
    gap = float(np.min(np.diff(distinct)))
    top = float(np.max(np.abs(distinct)))
    if not (gap > 0.0) or not np.isfinite(gap) or top / gap > 2.0**31:
        return None
    for m in range(1, 9):  # the smallest gap seen may be a few steps (a sparse sample)
        q = _refine_step(sample, gap / m, top, keep_zero_sign)
        if q is None:
            continue
        k = np.rint(flat / q)
        if not _reproduces(flat, q, keep_zero_sign, k):
            return None  # the sample lied: the rest is off the grid
        lo, hi = float(k.min()), float(k.max())
        offset = int(np.floor((lo + hi) / 2.0))
        for dt in _INT_TYPES:
            info = np.iinfo(dt)
            if info.min <= lo - offset and hi - offset <= info.max:
                return q, offset, np.dtype(dt)
        return None
    return None


def _refine_step(sample: np.ndarray, guess: float, top: float, keep_zero_sign: bool) -> float | None:
    """The float64 step near ``guess`` whose counts reproduce ``sample``, or None: the ratio of
    the sample's largest value to its count, that ratio's neighbours, and ``guess`` itself."""
    if not (guess > 0.0) or top / guess > 2.0**31:
        return None
    counts = np.rint(sample / guess)
    j = int(np.argmax(np.abs(counts)))
    if counts[j] == 0:
        return None
    ratio = abs(sample[j] / counts[j])
    with np.errstate(over="ignore"):  # the neighbour of the largest float is inf: skipped below
        neighbours = (np.nextafter(ratio, np.inf), np.nextafter(ratio, -np.inf))
    for q in (ratio, *neighbours, guess):
        q = float(q)
        if q > 0.0 and np.isfinite(q) and top / q <= 2.0**31 and _reproduces(sample, q, keep_zero_sign):
            return q
    return None


def _reproduces(x: np.ndarray, q: float, keep_zero_sign: bool, k: np.ndarray | None = None) -> bool:
    """True if the counts ``k = rint(x / q)`` give ``x`` back as the reader computes it,
    ``(k + 0) * q`` (a zero count gives +0): bit for bit with ``keep_zero_sign``, else by value."""
    k = np.rint(x / q) if k is None else k
    back = (k + 0.0) * q
    x64 = x.astype(np.float64, copy=False)
    same = bool(np.array_equal(back, x64))
    if same and keep_zero_sign:  # equal values differ in bits only as -0 against +0
        same = not bool(np.any(np.signbit(x64) & (x64 == 0.0)))
    return same


def _precision_of(precision: str | Mapping[str, str], stream: str, field: str, where: str) -> str:
    if isinstance(precision, str):
        value = precision
    else:
        value = precision.get(f"{stream}.{field}", precision.get(stream, precision.get("*", "exact")))
    if value not in PRECISIONS:
        raise ValidationError(
            f"{where}: unknown precision {value!r} for '{stream}.{field}' (use one of {PRECISIONS})"
        )
    return value


def _encode(arr: np.ndarray, precision: str) -> tuple[np.ndarray, dict[str, Any]]:
    """The array to store for one field and the attributes that say how to read it back."""
    if arr.dtype == np.float64 or arr.dtype == np.float32:
        grid = find_grid(arr, keep_zero_sign=precision == "exact")
        if grid is not None:
            scale, offset, int_dtype = grid
            stored = (np.rint(arr / scale) - offset).astype(int_dtype)
            attrs = {"scale": np.float64(scale), "offset": np.int64(offset), "dtype": arr.dtype.name}
            return stored, attrs
    if arr.dtype == np.float64 and arr.size:
        with np.errstate(over="ignore"):
            as32 = arr.astype(np.float32)
        if not np.all(np.isfinite(as32)):
            return arr, {}  # beyond float32's range: kept as it is
        if precision == "float32":
            return as32, {}
        back = as32.astype(np.float64)
        if np.array_equal(back, arr) and np.array_equal(np.signbit(back), np.signbit(arr)):
            return as32, {"dtype": "float64"}  # float32 numbers held in float64: exact either way
    return arr, {}


def _decode(ds: h5py.Dataset, raw: np.ndarray, where: str) -> np.ndarray:
    """The field's values from what :func:`_encode` stored (schema version 2)."""
    attrs = ds.attrs
    dtype = attrs.get("dtype")
    if dtype is None:
        if "scale" in attrs:
            raise FormatError(f"{where}: has a 'scale' attribute but no 'dtype'")
        return raw
    dtype = _text(dtype, "dtype", where)
    if dtype not in ("float64", "float32"):
        raise FormatError(f"{where}: attribute 'dtype' is {dtype!r}, expected 'float64' or 'float32'")
    if "scale" not in attrs:
        return raw.astype(dtype)
    if raw.dtype.kind not in "iu":
        raise FormatError(f"{where}: a scaled field must be stored as integers, got {raw.dtype}")
    try:
        scale = float(attrs["scale"])
        offset = int(attrs.get("offset", 0))
    except (TypeError, ValueError):
        raise FormatError(f"{where}: 'scale' / 'offset' attributes are not numbers") from None
    if not (np.isfinite(scale) and scale > 0.0):
        raise FormatError(f"{where}: 'scale' attribute {scale!r} is not a positive number")
    out = raw.astype(np.float64)
    if offset:
        out += float(offset)
    out *= scale
    return out if dtype == "float64" else out.astype(np.float32)


# ---------------------------------------------------------------------------------------- writing
def _chunks_for(shape: tuple[int, ...], itemsize: int) -> tuple[int, ...] | None:
    """Chunk shape of about ``_CHUNK_BYTES`` along the sample axis (None if a dim is zero)."""
    if 0 in shape:
        return None
    row = itemsize * int(np.prod(shape[1:], dtype=np.int64))
    rows = max(1, min(shape[0], _CHUNK_BYTES // max(row, 1)))
    return (rows,) + tuple(shape[1:])


def _filter_kwargs(compression: str, itemsize: int) -> dict[str, Any]:
    """``create_dataset`` arguments of the filters of ``compression`` for items of ``itemsize``
    bytes (a shuffle of one-byte items would change nothing, so they are not shuffled)."""
    if compression in _BLOSC_CODECS:
        cname, level = _BLOSC_CODECS[compression]
        shuffle = hdf5plugin.Blosc.SHUFFLE if itemsize > 1 else hdf5plugin.Blosc.NOSHUFFLE
        return dict(hdf5plugin.Blosc(cname=cname, clevel=level, shuffle=shuffle))
    kwargs: dict[str, Any] = {"compression": compression, "shuffle": itemsize > 1}
    if compression == "gzip":
        kwargs["compression_opts"] = _GZIP_LEVEL
    return kwargs


#: HDF5 filter numbers: deflate (zlib) 1, h5py's lzf 32000, Blosc 32001; Blosc's inner codec
#: numbers (c-blosc's ``blosc.h``: BLOSC_LZ4 1, BLOSC_ZSTD 5)
_FILTER_GZIP, _FILTER_LZF, _FILTER_BLOSC = 1, 32000, 32001
_BLOSC_CODE = {1: "lz4", 5: "zstd"}


def compression_of(ds: h5py.Dataset) -> str | None:
    """The name :func:`save_flight` takes for the codec ``ds`` was written with (``"lzf"``,
    ``"blosc-lz4"``, ...), None when it has no compression filter; another codec gives
    ``"filter <number>"`` (or ``"blosc-<number>"`` for Blosc with another inner codec)."""
    plist = ds.id.get_create_plist()
    for i in range(plist.get_nfilters()):
        code, _flags, values, _name = plist.get_filter(i)
        if code == _FILTER_GZIP:
            return "gzip"
        if code == _FILTER_LZF:
            return "lzf"
        if code == _FILTER_BLOSC:
            inner = int(values[6]) if len(values) > 6 else -1
            return f"blosc-{_BLOSC_CODE.get(inner, inner)}"
        if code != h5py.h5z.FILTER_SHUFFLE:
            return f"filter {code}"
    return None


def _create(g: h5py.Group, key: str, arr: np.ndarray, compression: str | None) -> h5py.Dataset:
    kwargs: dict[str, Any] = {}
    if compression is not None and arr.nbytes >= _MIN_COMPRESS_BYTES:
        chunks = _chunks_for(arr.shape, arr.dtype.itemsize)
        if chunks is not None:
            kwargs = {"chunks": chunks, **_filter_kwargs(compression, arr.dtype.itemsize)}
    return g.create_dataset(key, data=arr, **kwargs)


def _write_stream(
    group: h5py.Group, stream: Stream, compression: str | None, precision: str | Mapping[str, str] = "exact"
) -> None:
    g = group.create_group(stream.name, track_order=True)
    _create(g, "t", stream.t, compression)
    for key, values in stream.fields.items():
        arr = np.asarray(values)
        stored, attrs = _encode(arr, _precision_of(precision, stream.name, key, "save_flight"))
        ds = _create(g, key, stored, compression)
        spec = stream.specs[key]
        ds.attrs["unit"] = spec.unit
        ds.attrs["frame"] = spec.frame
        ds.attrs["interp"] = spec.interp
        for name, value in attrs.items():
            ds.attrs[name] = value


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _check_precision(precision: Any, path: Path) -> str | dict[str, str]:
    if isinstance(precision, str):
        ok = precision in PRECISIONS
    elif isinstance(precision, Mapping):
        ok = all(isinstance(k, str) and v in PRECISIONS for k, v in precision.items())
        precision = dict(precision)
    else:
        ok = False
    if not ok:
        raise ValidationError(
            f"{path}: precision must be one of {PRECISIONS} or a mapping of '*', stream or "
            f"'stream.field' to one of them, got {precision!r}"
        )
    return precision


def save_flight(
    flight: Flight,
    path: str | Path,
    *,
    compression: str | None = DEFAULT_COMPRESSION,
    precision: str | Mapping[str, str] | None = None,
    fsync: bool = True,
) -> Path:
    """Write ``flight`` to the HDF5 file ``path`` atomically and return the path.

    ``compression`` is ``"blosc-lz4"`` (default), ``"blosc-zstd"``, ``"lzf"``, ``"gzip"`` or
    None (contiguous). ``precision`` (module docstring) defaults to the flight's
    ``metadata["storage_precision"]``, else ``"exact"``. With ``fsync`` the data reach the disk
    before the rename, so a crash leaves either the old or the new file. The parent folder is
    created if needed.
    """
    if not isinstance(flight, Flight):
        raise ValidationError(f"{path}: save_flight needs a Flight, got {type(flight).__name__}")
    if compression not in _COMPRESSIONS:
        raise ValidationError(f"{path}: unknown compression {compression!r} (use one of {_COMPRESSIONS})")
    path = Path(path)
    precision = _check_precision(
        flight.metadata.get(PRECISION_KEY, "exact") if precision is None else precision, path
    )
    for name, stream in flight.streams.items():
        for key in (name, *stream.fields):
            if key in (".", ".."):
                raise ValidationError(f"{path}: name {key!r} in stream '{name}' cannot be stored in HDF5")
    # keys sorted: the bytes of a file do not depend on the order effects were registered in
    metadata_json = json.dumps(flight.metadata, allow_nan=False, sort_keys=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        with h5py.File(tmp, "w", libver=_LIBVER, track_order=True) as f:
            f.attrs["format"] = FORMAT_NAME
            f.attrs["schema_version"] = np.int64(SCHEMA_VERSION)
            f.attrs["software_version"] = software_version()
            f.attrs["metadata"] = metadata_json
            streams = f.create_group("streams", track_order=True)
            for stream in flight.streams.values():
                _write_stream(streams, stream, compression, precision)
        if fsync:
            _fsync_path(tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise
    return path


def _write_schema1(flight: Flight, path: Path) -> Path:
    """Write ``flight`` to ``path`` in the layout of schema version 1, as its writer made it: every
    array as it is, contiguous, no encoding attributes; not atomic.

    Not for producing data: kept so that the compatibility tests (``tests/test_storage_precision.py``)
    and the load benchmark (``bench/bench_load.py``, whose reference it is) can make files of the
    older version that :func:`load_flight` still reads.
    """
    with h5py.File(path, "w", libver=_LIBVER, track_order=True) as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["schema_version"] = np.int64(1)
        f.attrs["software_version"] = software_version()
        f.attrs["metadata"] = json.dumps(flight.metadata, allow_nan=False)
        streams = f.create_group("streams", track_order=True)
        for s in flight:
            g = streams.create_group(s.name, track_order=True)
            g.create_dataset("t", data=s.t)
            for key, values in s.fields.items():
                ds = g.create_dataset(key, data=values)
                spec = s.specs[key]
                ds.attrs["unit"], ds.attrs["frame"], ds.attrs["interp"] = spec.unit, spec.frame, spec.interp
    return path


# ---------------------------------------------------------------------------------------- reading
def _text(value: Any, name: str, where: str, default: str | None = None) -> str:
    """An attribute value as text; ``default`` when absent (None: absent is an error)."""
    if value is None:
        if default is None:
            raise FormatError(f"{where}: missing attribute '{name}'")
        return default
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    if not isinstance(value, str):
        raise FormatError(f"{where}: attribute '{name}' is not text (got {type(value).__name__})")
    return value


def _read_array(ds: h5py.Dataset, where: str) -> np.ndarray:
    """The whole dataset as a numpy array, in one read."""
    if ds.shape is None or ds.ndim == 0:
        raise FormatError(f"{where}: is a scalar or empty dataset, expected one row per sample")
    out = np.empty(ds.shape, dtype=ds.dtype)
    if out.size:
        ds.read_direct(out)
    return out


def _read_header(f: h5py.File) -> tuple[dict[str, Any], int]:
    attrs = f.attrs
    fmt = attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode("utf-8", errors="replace")
    if fmt != FORMAT_NAME:
        what = "no 'format' attribute" if fmt is None else f"format {fmt!r}"
        raise FormatError(f"not an {FORMAT_NAME} file ({what})")
    version = attrs.get("schema_version")
    if version is None:
        raise FormatError("no 'schema_version' attribute")
    try:
        version_int = int(version)
    except (TypeError, ValueError):
        raise FormatError(f"schema_version {version!r} is not an integer") from None
    if version_int not in READABLE_SCHEMA_VERSIONS:
        readable = ", ".join(map(str, READABLE_SCHEMA_VERSIONS))
        raise FormatError(
            f"unsupported schema version {version_int} (this software reads versions {readable})"
        )
    text = _text(attrs.get("metadata"), "metadata", "root group")
    try:
        metadata = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FormatError(f"metadata is not valid JSON ({exc})") from None
    if not isinstance(metadata, dict):
        raise FormatError(f"metadata is not a JSON object (got {type(metadata).__name__})")
    if "streams" not in f or not isinstance(f["streams"], h5py.Group):
        raise FormatError("has no '/streams' group")
    return metadata, version_int


def _read_stream(name: str, g: h5py.Group, version: int = SCHEMA_VERSION) -> Stream:
    where = f"stream '{name}'"
    if "t" not in g:
        raise FormatError(f"{where}: has no time dataset 't'")
    t = None
    fields: dict[str, np.ndarray] = {}
    specs: dict[str, dict[str, str]] = {}
    for key, ds in g.items():
        if not isinstance(ds, h5py.Dataset):
            raise FormatError(f"{where}: '{key}' is not a dataset ({type(ds).__name__})")
        if key == "t":
            t = _read_array(ds, f"{where} time 't'")
            continue
        fwhere = f"{where} field '{key}'"
        if ds.dtype.kind not in "biufc":
            raise FormatError(f"{fwhere}: dtype {ds.dtype} is not numeric or boolean")
        attrs = ds.attrs
        specs[key] = {
            "unit": _text(attrs.get("unit"), "unit", fwhere),
            "frame": _text(attrs.get("frame"), "frame", fwhere, default=""),
            "interp": _text(attrs.get("interp"), "interp", fwhere, default="linear"),
        }
        raw = _read_array(ds, fwhere)
        fields[key] = _decode(ds, raw, fwhere) if version >= 2 else raw
    if t is not None and t.dtype != np.float64:
        raise FormatError(f"{where}: time 't' has dtype {t.dtype}, expected float64")
    return Stream(name, t, fields, specs)


def load_flight(path: str | Path) -> Flight:
    """Read a flight written by :func:`save_flight` (any readable schema version); the result is
    validated like any Flight. Float fields come back as float arrays in their SI units."""
    path = Path(path)
    try:
        if not path.exists():
            raise FormatError("no such file")
        if path.is_dir():
            raise FormatError("is a folder, not a flight file")
        try:
            f = h5py.File(path, "r")
        except OSError as exc:
            raise FormatError(f"cannot be opened as HDF5 ({_short(exc)})") from None
        with f:
            metadata, version = _read_header(f)
            streams = []
            for name, g in f["streams"].items():
                if not isinstance(g, h5py.Group):
                    raise FormatError(f"'/streams/{name}' is not a stream group ({type(g).__name__})")
                streams.append(_read_stream(name, g, version))
        return Flight(streams, metadata)
    except FlightLogError as exc:
        raise type(exc)(f"{path}: {_short(exc)}") from None
    except (
        OSError,
        KeyError,
        RuntimeError,
        ValueError,
        TypeError,
        AttributeError,
        MemoryError,
        OverflowError,
    ) as exc:
        raise FormatError(
            f"{path}: corrupt or unreadable HDF5 ({type(exc).__name__}: {_short(exc)})"
        ) from None


def _short(exc: BaseException) -> str:
    """The first line of an exception's message."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
