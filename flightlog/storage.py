"""HDF5 storage of one flight per file.

Layout (schema version 1)::

    /                        attrs: format = "aio-flight", schema_version = 1,
                                    metadata = JSON text of Flight.metadata,
                                    software_version = version of the "aio-testbed" package
    /streams/<name>/t        float64 (n,), seconds, strictly increasing
    /streams/<name>/<field>  (n, ...) array of the field's own dtype,
                             attrs: unit, frame, interp (see flightlog.stream.FieldSpec)

Groups are created with ``track_order=True`` so streams and fields come back in the order they
were written. The numbers are stored as they are: dtypes (float64/float32/ints/bool), shapes,
signed zeros and subnormals all round-trip bit-identically. Metadata is JSON text: nested dicts,
lists, numbers, strings, booleans and null survive (tuples come back as lists, as with any JSON).

Storage choice (measured on the 2-core development machine; ``python bench/bench_load.py`` prints
the figures for every variant): the default is contiguous, uncompressed datasets. Flight data
compress poorly with lossless byte codecs, and every filter forces chunking and costs
decompression time on every load:

* benchmark flight (3 min, every stream at the paper's rates, random values, 114 MB): lzf 3 %
  smaller and ~5x slower to load, gzip 11 % smaller and ~4-5x slower (and ~7x slower to save);
* real DIDO IMU and ground truth (400 Hz, tiled to 3 min, 19 MB): lzf 20 % smaller and ~4x
  slower, gzip 28 % smaller and ~4x slower.

Contiguous storage lets HDF5 read each field with one ``read`` call, which makes
:func:`load_flight` (with full validation) about as fast as ``numpy.load`` of the same arrays.
``save_flight(..., compression="lzf")`` (or ``"gzip"``, both with the shuffle filter and ~1 MB
chunks) remains for archives where disk size matters more than load time; ``load_flight`` reads
such files unchanged.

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
``"linear"``); ``unit`` is required. The raw numbers carry no checksum inside the file (that would
need chunking and slow loading down); datasets keep a SHA-256 of every file in their manifest
(:mod:`flightlog.dataset`).
"""

from __future__ import annotations

import json
import os
import uuid
from functools import lru_cache
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .errors import FlightLogError, FormatError, ValidationError
from .flight import Flight
from .stream import Stream

SCHEMA_VERSION = 1
FORMAT_NAME = "aio-flight"
PACKAGE_NAME = "aio-testbed"

#: HDF5 object-format bounds: 1.10 format (checksummed metadata), readable by HDF5 >= 1.10.
_LIBVER = ("v110", "v114")
_COMPRESSIONS = (None, "lzf", "gzip")
#: Target chunk size in bytes when a compression filter is requested.
_CHUNK_BYTES = 1 << 20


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


# ---------------------------------------------------------------------------------------- writing
def _chunks_for(shape: tuple[int, ...], itemsize: int) -> tuple[int, ...] | None:
    """Chunk shape of about ``_CHUNK_BYTES`` along the sample axis (None if a dim is zero)."""
    if 0 in shape:
        return None
    row = itemsize * int(np.prod(shape[1:], dtype=np.int64))
    rows = max(1, min(shape[0], _CHUNK_BYTES // max(row, 1)))
    return (rows,) + tuple(shape[1:])


def _write_stream(group: h5py.Group, stream: Stream, compression: str | None) -> None:
    g = group.create_group(stream.name, track_order=True)
    g.create_dataset("t", data=stream.t)
    for key, values in stream.fields.items():
        arr = np.asarray(values)
        kwargs: dict[str, Any] = {}
        if compression is not None and arr.size > 0:
            chunks = _chunks_for(arr.shape, arr.dtype.itemsize)
            if chunks is not None:
                kwargs = {"chunks": chunks, "compression": compression, "shuffle": arr.dtype.itemsize > 1}
        ds = g.create_dataset(key, data=arr, **kwargs)
        spec = stream.specs[key]
        ds.attrs["unit"] = spec.unit
        ds.attrs["frame"] = spec.frame
        ds.attrs["interp"] = spec.interp


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save_flight(
    flight: Flight, path: str | Path, *, compression: str | None = None, fsync: bool = True
) -> Path:
    """Write ``flight`` to the HDF5 file ``path`` atomically and return the path.

    ``compression`` is None (default, fastest to load), ``"lzf"`` or ``"gzip"``. With ``fsync``
    the data reach the disk before the rename, so a crash leaves either the old or the new file.
    The parent folder is created if needed.
    """
    if not isinstance(flight, Flight):
        raise ValidationError(f"{path}: save_flight needs a Flight, got {type(flight).__name__}")
    if compression not in _COMPRESSIONS:
        raise ValidationError(f"{path}: unknown compression {compression!r} (use one of {_COMPRESSIONS})")
    path = Path(path)
    for name, stream in flight.streams.items():
        for key in (name, *stream.fields):
            if key in (".", ".."):
                raise ValidationError(f"{path}: name {key!r} in stream '{name}' cannot be stored in HDF5")
    metadata_json = json.dumps(flight.metadata, allow_nan=False)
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
                _write_stream(streams, stream, compression)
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
    """The whole dataset as a numpy array, in one read for contiguous data."""
    if ds.shape is None or ds.ndim == 0:
        raise FormatError(f"{where}: is a scalar or empty dataset, expected one row per sample")
    out = np.empty(ds.shape, dtype=ds.dtype)
    if out.size:
        ds.read_direct(out)
    return out


def _read_header(f: h5py.File) -> dict[str, Any]:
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
    if version_int != SCHEMA_VERSION:
        raise FormatError(
            f"unsupported schema version {version_int} (this software reads version {SCHEMA_VERSION})"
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
    return metadata


def _read_stream(name: str, g: h5py.Group) -> Stream:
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
        fields[key] = _read_array(ds, fwhere)
    if t is not None and t.dtype != np.float64:
        raise FormatError(f"{where}: time 't' has dtype {t.dtype}, expected float64")
    return Stream(name, t, fields, specs)


def load_flight(path: str | Path) -> Flight:
    """Read a flight written by :func:`save_flight`; the result is validated like any Flight."""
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
            metadata = _read_header(f)
            streams = []
            for name, g in f["streams"].items():
                if not isinstance(g, h5py.Group):
                    raise FormatError(f"'/streams/{name}' is not a stream group ({type(g).__name__})")
                streams.append(_read_stream(name, g))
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
