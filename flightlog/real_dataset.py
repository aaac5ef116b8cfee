"""A dataset (:class:`flightlog.dataset.Dataset`) from a folder of real logs, split by flight.

:func:`dataset_from_logs` walks a folder (recursively, in sorted order), reads every log that
:func:`flightlog.readers.read_flight` knows (project HDF5 flights written by ``aio convert``,
DIDO ``data.hdf5``, PX4 ULog, a PX4 ulog2csv export, Neural-Fly or Crazyflie CSV; chosen by
content), converts each to the data model and adds it to a new dataset with a manifest. This is
what ``aio dataset make --from DIR --out DATASET`` runs; ``aio train DATASET`` then trains on it.

* One log, one flight. A DIDO sequence is its ``data.hdf5`` (the folder's name is the id); a
  ulog2csv export is the group of ``<log>_<topic>_<n>.csv`` files of one ``<log>`` in a folder.
  Files no reader knows (READMEs, pictures) are skipped silently; a file a reader recognises but
  cannot read (truncated, NaN ...) is an error naming it, unless ``skip_bad`` is set, in which case
  it is reported and left out.
* Flight ids: the log's path relative to the folder, without its suffix, with ``/`` as ``__`` and
  any character outside ``[A-Za-z0-9_.-]`` as ``_`` (so they are stable and readable).
* Splits by whole flight, deterministic: :func:`flightlog.dataset.split_ids` over the ids
  (the same ids and seed give the same split on every machine and for any listing order).
* The manifest's ``config`` records ``{"kind": "real-logs", "from", "splits", "seed", "logs":
  {id: {"path", "format"}}}``; each flight keeps its reader's metadata (``source``, ``format``,
  ``mocap_provenance`` ...), so a real flight never poses as simulated: it has no ``truth``
  stream, and the estimators take their targets from its ``mocap`` stream.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .dataset import Dataset, split_ids
from .errors import FlightLogError, FormatError, ValidationError

#: File suffixes that may hold a log (the content decides; the suffix only keeps the walk short).
LOG_SUFFIXES = (".h5", ".hdf5", ".ulg", ".csv")
_BAD_ID_CHAR = re.compile(r"[^A-Za-z0-9_.\-]")


def flight_id(rel: Path) -> str:
    """A manifest id from a log's path relative to the folder (module docstring); only a log
    suffix (:data:`LOG_SUFFIXES`) is removed, so dots in folder names stay."""
    if rel.suffix.lower() in LOG_SUFFIXES:
        rel = rel.with_suffix("")
    parts = list(rel.parts)
    text = "__".join(parts) or "flight"
    text = _BAD_ID_CHAR.sub("_", text)
    return text if text[0] not in ".-" else f"_{text}"


def _has(flight: Any, need: str) -> bool:
    name, _, fld = need.partition(".")
    return name in flight.streams and (not fld or fld in flight.streams[name].fields)


def find_logs(root: str | Path) -> list[tuple[str, Path, str]]:
    """``(id, path, format)`` of every log under ``root`` (see the module docstring)."""
    from .px4csv import parse_name
    from .readers import DIDO_FILE_NAME, detect_format

    root = Path(root)
    if not root.is_dir():
        raise FormatError(f"{root}: no such folder of logs")
    found: list[tuple[str, Path, str]] = []
    seen_exports: set[tuple[Path, str]] = set()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        if path.suffix.lower() not in LOG_SUFFIXES or any(part.startswith(".") for part in path.parts):
            continue
        rel = path.relative_to(root)
        if path.suffix.lower() == ".csv" and (parsed := parse_name(path.name)):
            key = (path.parent, parsed[0])
            if key in seen_exports:
                continue
            seen_exports.add(key)
            try:
                kind = detect_format(path)
            except FlightLogError:
                continue
            if kind == "px4-csv":
                found.append((flight_id(rel.parent / parsed[0]), path, kind))
                continue
        try:
            kind = detect_format(path)
        except FlightLogError:
            continue
        if kind == "unknown":
            continue
        if kind == "dido" and path.name == DIDO_FILE_NAME and rel.parent != Path("."):
            fid = flight_id(rel.parent)
        else:
            fid = flight_id(rel)
        found.append((fid, path, kind))
    ids = [f[0] for f in found]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise FormatError(f"{root}: two logs map to the same flight id {dup[0]!r}; rename one")
    return found


def dataset_from_logs(
    src: str | Path,
    out: str | Path,
    fractions: Sequence[float] = (0.5, 0.25, 0.25),
    seed: int = 0,
    skip_bad: bool = False,
    log: Callable[[str], None] | None = None,
    require: Sequence[str] = (),
) -> Dataset:
    """Convert every log under ``src`` into a new dataset at ``out``, split by flight.

    ``require``: ``stream`` or ``stream.field`` names a flight must have to be kept (e.g. the
    inputs of the networks to train); the others are left out before the split, and reported."""
    from .readers import read_flight

    src, out = Path(src), Path(out)
    logs = find_logs(src)
    if require:
        from .readers import read_flight as _read

        kept = []
        for fid, path, kind in logs:
            try:
                flight = _read(path)
            except FlightLogError:
                kept.append((fid, path, kind))  # read errors are handled below (skip_bad)
                continue
            lacks = [r for r in require if not _has(flight, r)]
            if lacks:
                if log:
                    log(f"left out {fid}: lacks {', '.join(lacks)}")
                continue
            kept.append((fid, path, kind))
        if logs and not kept:
            raise FormatError(f"{src}: none of the {len(logs)} logs has {', '.join(require)} (--require)")
        logs = kept
    if not logs:
        raise FormatError(f"{src}: no log that the readers know (HDF5, DIDO, ULog, ulog2csv, CSV)")
    if out.resolve() == src.resolve() or src.resolve() in out.resolve().parents:
        raise ValidationError(f"{out}: the dataset would be written inside the folder of logs {src}")
    split = split_ids([fid for fid, _, _ in logs], fractions, seed)
    split_of = {fid: name for name, ids in split.items() for fid in ids}
    config: dict[str, Any] = {
        "kind": "real-logs",
        "from": str(src.resolve()),
        "splits": [float(f) for f in fractions],
        "seed": int(seed),
        "require": list(require),
        "logs": {fid: {"path": str(path.relative_to(src)), "format": kind} for fid, path, kind in logs},
    }
    ds = Dataset.create(out, config)
    skipped = []
    for fid, path, kind in logs:
        try:
            flight = read_flight(path)
        except FlightLogError as exc:
            if not skip_bad:
                raise
            skipped.append(f"{path}: {exc}")
            if log:
                log(f"skipped {exc}")
            continue
        ds.add(flight, fid, split_of[fid])
        if log:
            names = ", ".join(flight.streams)
            log(f"{split_of[fid]:5s} {fid}: {kind}, {flight.duration:.1f} s, streams {names}")
    if skipped and not len(ds):
        raise FormatError(f"{src}: none of the {len(logs)} logs could be read")
    return ds


__all__ = ["LOG_SUFFIXES", "dataset_from_logs", "find_logs", "flight_id"]
