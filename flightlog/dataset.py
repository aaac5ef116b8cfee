"""A dataset: a folder of flight files plus ``manifest.json``.

::

    <root>/manifest.json    {"format": "aio-dataset", "schema_version": 1, "created": ISO 8601 UTC,
                             "software_version": ..., "config": <generating configuration>,
                             "flights": [{"id", "file", "duration_s", "split", "sha256",
                                          "n_streams"}, ...]}
    <root>/<flight_id>.h5   one flight each (flightlog.storage layout)

Every flight file is written atomically by :func:`flightlog.storage.save_flight`, then hashed
(SHA-256 of the whole file) and recorded. The manifest is rewritten on every :meth:`Dataset.add`
(or once for many flights, :meth:`Dataset.write` then :meth:`Dataset.record`) through a temporary
file and :func:`os.replace`, so it is never half written. Writers are
serialised by a per-folder lock inside the process and, where the OS offers it, an advisory
``fcntl.flock`` on the dataset folder itself across processes (no lock file is left in the
folder); under the lock the manifest is re-read from disk and merged, so several writers (threads
or processes) adding different flights all end up in it.

Splits are by whole flight (the paper trains on 2 flights, validates on 1 and tests on 1 of 4,
Sec. V-B); :func:`split_ids` assigns them deterministically.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import threading
import uuid
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from .errors import ChecksumError, FormatError, ValidationError
from .flight import Flight
from .storage import load_flight, make_folder, save_flight, software_version, write_bytes_atomic

try:  # POSIX advisory locks for writers in other processes
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

MANIFEST_NAME = "manifest.json"
DATASET_FORMAT = "aio-dataset"
DATASET_SCHEMA_VERSION = 1
SPLIT_NAMES = ("train", "val", "test")
_ENTRY_KEYS = ("id", "file", "duration_s", "split", "sha256", "n_streams")
_ID_PATTERN = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")

_LOCKS: dict[str, threading.Lock] = {}
_LOCKS_GUARD = threading.Lock()


def _folder_lock(root: Path) -> threading.Lock:
    key = str(root.resolve())
    with _LOCKS_GUARD:
        return _LOCKS.setdefault(key, threading.Lock())


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _json_normalised(value: Any, what: str) -> Any:
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{what} is not JSON-serialisable: {exc}") from None


def _write_json_atomic(path: Path, doc: Mapping[str, Any]) -> None:
    """The manifest, indented, with each flight entry on one line (written by the C encoder: the
    indenting one is pure Python, 4x slower on a manifest of 10 000 flights)."""
    opts = {"ensure_ascii": False, "allow_nan": False}
    head = {k: v for k, v in doc.items() if k != "flights"}
    buf = io.StringIO()
    json.dump(head, buf, indent=1, **opts)
    if "flights" in doc:
        text = buf.getvalue()
        buf = io.StringIO()
        buf.write(text[: text.rindex("}")].rstrip() + (",\n" if head else "\n"))
        lines = ",\n".join("  " + json.dumps(e, **opts) for e in doc["flights"])
        buf.write(' "flights": [\n' + lines + ("\n ]\n}" if lines else " ]\n}"))
    buf.write("\n")
    write_bytes_atomic(path, buf.getvalue().encode("utf-8"))


def _read_manifest(root: Path) -> dict[str, Any]:
    path = root / MANIFEST_NAME
    where = str(path)
    if not root.is_dir():
        raise FormatError(f"{root}: no such dataset folder")
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except FileNotFoundError:
        raise FormatError(f"{where}: no manifest (not a dataset folder, or never created)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(f"{where}: unreadable manifest ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict) or doc.get("format") != DATASET_FORMAT:
        raise FormatError(f"{where}: not an {DATASET_FORMAT} manifest")
    if doc.get("schema_version") != DATASET_SCHEMA_VERSION:
        raise FormatError(
            f"{where}: unsupported manifest schema version {doc.get('schema_version')!r} "
            f"(this software reads version {DATASET_SCHEMA_VERSION})"
        )
    flights = doc.get("flights")
    if not isinstance(flights, list):
        raise FormatError(f"{where}: 'flights' is not a list")
    seen = set()
    for i, entry in enumerate(flights):
        if not isinstance(entry, dict) or any(k not in entry for k in _ENTRY_KEYS):
            raise FormatError(f"{where}: flight entry {i} lacks one of {list(_ENTRY_KEYS)}")
        fid, file = entry["id"], entry["file"]
        if not isinstance(fid, str) or not _ID_PATTERN.match(fid) or fid in seen:
            raise FormatError(f"{where}: flight entry {i} has an invalid or repeated id {fid!r}")
        if not isinstance(file, str) or Path(file).name != file:
            raise FormatError(f"{where}: flight '{fid}' has an invalid file name {file!r}")
        seen.add(fid)
    if "config" not in doc:
        raise FormatError(f"{where}: has no 'config'")
    return doc


#: the lock file of earlier versions (an flock on ``<root>/.manifest.lock``, left in every
#: dataset); removed under the folder lock when a dataset is created or resumed
_OLD_LOCK_NAME = ".manifest.lock"


class _ManifestLock:
    """The in-process lock of a folder plus, on POSIX, an exclusive flock on the folder itself.

    Locking the directory's own descriptor leaves nothing behind, and has none of the races of
    removing a lock file after use (a writer waiting on the removed file's lock while a third one
    locks a new file of the same name)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.lock = _folder_lock(root)
        self.fd: int | None = None

    def __enter__(self) -> _ManifestLock:
        self.lock.acquire()
        try:
            if fcntl is not None:
                self.fd = os.open(self.root, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
                fcntl.flock(self.fd, fcntl.LOCK_EX)
        except BaseException:
            if self.fd is not None:
                os.close(self.fd)
                self.fd = None
            self.lock.release()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            if self.fd is not None:
                fcntl.flock(self.fd, fcntl.LOCK_UN)
                os.close(self.fd)
                self.fd = None
        finally:
            self.lock.release()


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    """A nested configuration as ``{"a.b": value}`` (lists and scalars are leaves)."""
    if isinstance(value, Mapping) and value:
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): value}


def config_differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """``"key: old -> new"`` for every setting that differs between two configurations (nested
    keys dotted, ``(unset)`` for a key only one of them has), sorted by key."""
    a, b = _flatten(old), _flatten(new)
    unset = "(unset)"
    out = []
    for key in sorted(set(a) | set(b)):
        if a.get(key, unset) != b.get(key, unset) or (key in a) != (key in b):
            va = json.dumps(a[key]) if key in a else unset
            vb = json.dumps(b[key]) if key in b else unset
            out.append(f"{key}: {va} -> {vb}")
    return out


class Dataset:
    """A folder of flights with a manifest of ids, durations, splits and checksums.

    Build one with :meth:`create` or :meth:`open`, not with the constructor.
    """

    def __init__(self, root: Path, manifest: dict[str, Any]) -> None:
        self.root = Path(root)
        self._manifest = manifest

    # ------------------------------------------------------------------ construction
    @classmethod
    def create(cls, root: str | Path, config: Mapping[str, Any], *, exist_ok: bool = False) -> Dataset:
        """Make the folder and an empty manifest recording ``config`` (the generating configuration).

        If a manifest already exists: with ``exist_ok`` and the same configuration the existing
        dataset is opened (without re-hashing; use :meth:`has_valid` to resume), otherwise
        :class:`FormatError` is raised.
        """
        root = Path(root)
        config_json = _json_normalised(dict(config), f"{root}: dataset config")
        make_folder(root)
        with _ManifestLock(root):
            if (root / MANIFEST_NAME).exists():
                existing = _read_manifest(root)
                if not exist_ok:
                    raise FormatError(f"{root}: a dataset already exists here (manifest.json)")
                if existing["config"] != config_json:
                    diffs = config_differences(existing["config"], config_json)
                    raise FormatError(
                        f"{root}: a dataset with a different configuration already exists here "
                        f"(existing -> requested: {'; '.join(diffs)}); use another folder or the "
                        "existing settings"
                    )
                (root / _OLD_LOCK_NAME).unlink(missing_ok=True)
                return cls(root, existing)
            manifest = {
                "format": DATASET_FORMAT,
                "schema_version": DATASET_SCHEMA_VERSION,
                "created": datetime.now(UTC).isoformat(timespec="seconds"),
                "software_version": software_version(),
                "config": config_json,
                "flights": [],
            }
            _write_json_atomic(root / MANIFEST_NAME, manifest)
        return cls(root, manifest)

    @classmethod
    def open(cls, root: str | Path, verify: bool = True) -> Dataset:
        """Read the manifest; with ``verify`` re-hash every listed file.

        Raises :class:`FormatError` for a missing or unreadable manifest or a missing flight file
        and :class:`ChecksumError` for a file whose SHA-256 differs from the manifest's.
        """
        root = Path(root)
        ds = cls(root, _read_manifest(root))
        if verify:
            for entry in ds._manifest["flights"]:
                ds._verify(entry)
        return ds

    # ------------------------------------------------------------------ reading
    @property
    def config(self) -> dict[str, Any]:
        """The generating configuration recorded at creation."""
        return self._manifest["config"]

    @property
    def entries(self) -> list[dict[str, Any]]:
        """The manifest's flight entries (copies), in the order they were added."""
        return [dict(e) for e in self._manifest["flights"]]

    @property
    def manifest(self) -> dict[str, Any]:
        """The whole manifest as last read or written."""
        return json.loads(json.dumps(self._manifest))

    def ids(self, split: str | None = None) -> list[str]:
        """Flight ids, all or those of one split, in manifest order."""
        return [e["id"] for e in self._manifest["flights"] if split is None or e["split"] == split]

    @property
    def splits(self) -> dict[str, list[str]]:
        """Split name -> flight ids."""
        out: dict[str, list[str]] = {}
        for e in self._manifest["flights"]:
            out.setdefault(e["split"], []).append(e["id"])
        return out

    def __len__(self) -> int:
        return len(self._manifest["flights"])

    def __contains__(self, flight_id: str) -> bool:
        return any(e["id"] == flight_id for e in self._manifest["flights"])

    def __repr__(self) -> str:
        counts = ", ".join(f"{k}: {len(v)}" for k, v in self.splits.items())
        return f"Dataset({str(self.root)!r}, {len(self)} flights; {counts})"

    def entry(self, flight_id: str) -> dict[str, Any]:
        """The manifest entry of one flight (a copy)."""
        for e in self._manifest["flights"]:
            if e["id"] == flight_id:
                return dict(e)
        raise FormatError(f"{self.root}: no flight '{flight_id}' in the manifest ({len(self)} flights)")

    def path(self, flight_id: str) -> Path:
        """Path of a flight's file."""
        return self.root / self.entry(flight_id)["file"]

    def _verify(self, entry: Mapping[str, Any]) -> None:
        path = self.root / entry["file"]
        if not path.is_file():
            raise FormatError(f"{path}: missing (listed in the manifest as flight '{entry['id']}')")
        digest = sha256_file(path)
        if digest != entry["sha256"]:
            raise ChecksumError(
                f"{path}: checksum mismatch (manifest {entry['sha256'][:12]}..., file {digest[:12]}...)"
            )

    def load(self, flight_id: str, verify: bool = True) -> Flight:
        """Load one flight, checking its SHA-256 against the manifest first (with ``verify``)."""
        entry = self.entry(flight_id)
        if verify:
            self._verify(entry)
        return load_flight(self.root / entry["file"])

    def has_valid(self, flight_id: str) -> bool:
        """True if the flight is listed, its file exists and matches its checksum."""
        try:
            self._verify(self.entry(flight_id))
        except (FormatError, ChecksumError, OSError):
            return False
        return True

    def reload(self) -> Dataset:
        """Re-read the manifest from disk (e.g. after other processes added flights)."""
        self._manifest = _read_manifest(self.root)
        return self

    # ------------------------------------------------------------------ writing
    def add(self, flight: Flight, flight_id: str, split: str) -> Path:
        """Save ``flight`` as ``<flight_id>.h5``, hash it and record it in the manifest
        (:meth:`write` then :meth:`record`).

        An existing entry with the same id is replaced (regeneration after an interruption).
        """
        entry = self.write(flight, flight_id, split)
        self.record([entry])
        return self.root / entry["file"]

    def write(self, flight: Flight, flight_id: str, split: str) -> dict[str, Any]:
        """Save ``flight`` as ``<flight_id>.h5`` and hash it, without recording it: returns the
        manifest entry for :meth:`record`. Parallel writers (processes, Ray tasks) write and hash
        their flights this way and leave the manifest to one process, which records many entries
        in one rewrite: the rewrite costs time in proportion to the entries already listed, so one
        per flight would make a large dataset's generation quadratic (``bench/bench_scale.py``).
        A flight written but not recorded is flown again by a resumed run."""
        if not isinstance(flight_id, str) or not _ID_PATTERN.match(flight_id):
            raise ValidationError(
                f"{self.root}: invalid flight id {flight_id!r} (letters, digits, '_', '-', '.'; "
                "not starting with '.' or '-')"
            )
        if not isinstance(split, str) or not split:
            raise ValidationError(f"{self.root}: flight '{flight_id}': split must be a non-empty string")
        if not isinstance(flight, Flight):
            raise ValidationError(
                f"{self.root}: flight '{flight_id}' is not a Flight ({type(flight).__name__})"
            )
        file = f"{flight_id}.h5"
        path = self.root / file
        entry = {
            "id": flight_id,
            "file": file,
            "duration_s": float(flight.duration),
            "split": split,
            "sha256": "",
            "n_streams": len(flight.streams),
        }
        # Written and hashed under a private name first, outside the lock, so that parallel
        # writers only queue for the rename; renaming under the lock keeps a recording of the same
        # id from listing the hash of another writer's file. A killed writer leaves only a
        # temporary (``.*.tmp-*``), which the generator removes.
        staged = self.root / f".{file}.tmp-staged-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        try:
            save_flight(flight, staged)
            entry["sha256"] = sha256_file(staged)
        except BaseException:
            staged.unlink(missing_ok=True)
            raise
        with _ManifestLock(self.root):
            os.replace(staged, path)
        return entry

    def record(self, entries: Sequence[Mapping[str, Any]]) -> None:
        """List the flights :meth:`write` wrote (their entries) in the manifest, in one rewrite under
        the folder lock; an entry replaces one of the same id. Entries are kept sorted by id, so
        the manifest does not depend on which writer finished first."""
        if not entries:
            return
        new = {}
        for e in entries:
            if not isinstance(e, Mapping) or any(k not in e for k in _ENTRY_KEYS):
                raise ValidationError(f"{self.root}: a flight entry lacks one of {list(_ENTRY_KEYS)}")
            new[e["id"]] = dict(e)
        with _ManifestLock(self.root):
            manifest = _read_manifest(self.root)
            flights = [e for e in manifest["flights"] if e["id"] not in new]
            flights.extend(new.values())
            flights.sort(key=lambda e: e["id"])
            manifest["flights"] = flights
            _write_json_atomic(self.root / MANIFEST_NAME, manifest)
            self._manifest = manifest


def split_ids(
    ids: Iterable[str],
    fractions: Sequence[float] | Mapping[str, float] = (0.5, 0.25, 0.25),
    seed: int = 0,
) -> dict[str, list[str]]:
    """Assign whole flights to splits, deterministically.

    ``fractions`` is ``(train, val, test)`` or a mapping split name -> fraction; they must be
    non-negative and sum to 1. The flights are ordered by SHA-256 of ``"<seed>:<id>"`` (the same
    result on every machine and for any input order) and cut into consecutive runs whose sizes
    are the fractions times the count, rounded by largest remainder (ties to the earlier split).
    With 4 flights and the default fractions this is the paper's 2 / 1 / 1.
    """
    ids = list(ids)
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ValidationError(f"split_ids: repeated flight ids {dup}")
    if isinstance(fractions, Mapping):
        names, fr = list(fractions), [float(v) for v in fractions.values()]
    else:
        fr = [float(v) for v in fractions]
        if len(fr) != len(SPLIT_NAMES):
            raise ValidationError(
                f"split_ids: need {len(SPLIT_NAMES)} fractions (train, val, test), got {len(fr)}"
            )
        names = list(SPLIT_NAMES)
    if any(not (f >= 0.0) for f in fr) or abs(sum(fr) - 1.0) > 1e-9:
        raise ValidationError(f"split_ids: fractions must be >= 0 and sum to 1, got {fr}")
    n = len(ids)
    exact = [f * n for f in fr]
    counts = [int(x) for x in exact]
    order = sorted(range(len(fr)), key=lambda i: (-(exact[i] - counts[i]), i))
    for i in order[: n - sum(counts)]:
        counts[i] += 1
    ranked = sorted(ids, key=lambda i: hashlib.sha256(f"{seed}:{i}".encode()).hexdigest())
    out: dict[str, list[str]] = {}
    start = 0
    for name, count in zip(names, counts, strict=True):
        out[name] = ranked[start : start + count]
        start += count
    return out
