"""The sweep's files in its output folder, and how they are kept consistent when a sweep is interrupted.

* ``sweep_settings.json`` — the settings that determine the results (``key``: axes and sample, run
  settings, the controllers' design fingerprints) and informational extras (``info``). Written
  atomically when a sweep starts in an empty folder; a later run with a different ``key`` is refused.
* ``sweep_journal.csv`` — the store of finished points. One line per point: the CSV row followed by
  ``,<crc32 of the row's text as 8 hex digits>``; the first line is the header, also checksummed. A batch
  is appended with a single ``write`` on an ``O_APPEND`` descriptor followed by ``fsync``; lines whose
  checksum fails (a write torn by a crash) or whose values are not allowed (an unknown status) are dropped on load and the journal is rewritten atomically
  without them before anything new is appended, so their points are simply computed again.
  Every row holds ``code``, the code fingerprint of the process that computed it
  (:mod:`ipoc_cosim.sweep.fingerprint`).
* ``sweep_results.csv`` — the table of every finished point sorted by ``point_id``, plain CSV with a
  header (written atomically at the end of every run, also an interrupted one); ``sweep_results.parquet``
  the same when pyarrow is importable, with the content of ``sweep_settings.json`` as JSON in its schema
  metadata under :data:`PARQUET_SETTINGS_KEY` (:func:`read_parquet_settings`).

Values are written so that reading them back gives the same numbers: floats with ``repr`` (shortest
round trip, ``inf``/``nan`` included), booleans ``True``/``False``.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import zlib
from pathlib import Path
from collections.abc import Iterator, Mapping, Sequence
from typing import Any, Iterable

import numpy as np

from ..atomic import atomic_write, atomic_write_text
from ..errors import InputError
from ..signals import sigint_deferred
from .spec import AXES, STATUSES

__all__ = ["COLUMNS", "COLUMN_NAMES", "FIGURE_FILE", "FORMAT", "JOURNAL_FILE", "LOCK_FILE", "NUMERIC_COLUMNS",
           "PARQUET_SETTINGS_KEY", "PREVIOUS", "RESULTS_CSV", "RESULTS_PARQUET", "RowList", "RowMap", "RowTable",
           "SETTINGS_FILE", "SWEEP_FILES", "Store", "columns", "format_row", "parse_row", "read_parquet_settings",
           "read_results", "results_csv_text", "write_parquet", "write_results_csv"]

FORMAT = "ipoc-cosim-sweep/2"
SETTINGS_FILE = "sweep_settings.json"
JOURNAL_FILE = "sweep_journal.csv"
RESULTS_CSV = "sweep_results.csv"
RESULTS_PARQUET = "sweep_results.parquet"
FIGURE_FILE = "sweep_heatmap.png"
LOCK_FILE = ".sweep.lock"
#: Schema metadata key of the Parquet table that holds the sweep settings (JSON, as sweep_settings.json).
PARQUET_SETTINGS_KEY = b"ipoc_cosim.sweep_settings"
#: Files that belong to a sweep (set aside by ``fresh``).
SWEEP_FILES: tuple[str, ...] = (SETTINGS_FILE, JOURNAL_FILE, RESULTS_CSV, RESULTS_PARQUET, FIGURE_FILE, "sweep_roa.json")
#: What ``fresh`` appends to the names of the previous sweep's files until the new sweep completes.
PREVIOUS = ".previous"
#: An ``fmu_error`` message that blames the worker, not the point (written by earlier versions, which stored
#: such points as final): a module the worker could not import, a worker that died. Recomputed on resume.
_WORKER_FAULT = re.compile(r"\b(ModuleNotFoundError|ImportError|KilledWorker)\b")

#: (name, type) of every result column, in table order; types: int, str, float, bool.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("point_id", "int"), ("controller", "str"),
    *((a, "float") for a in AXES),
    ("status", "str"), ("stabilised", "bool"), ("final_norm", "float"),
    ("peak_xd", "float"), ("exceeds_track", "bool"), ("peak_u", "float"), ("peak_phi", "float"),
    ("peak_dphi", "float"), ("settle_xd", "float"), ("settle_phi", "float"), ("left_box", "bool"),
    ("t_diverged", "float"), ("V0", "float"), ("message", "str"), ("code", "str"),
)
COLUMN_NAMES: tuple[str, ...] = tuple(n for n, _ in COLUMNS)
_TYPES = dict(COLUMNS)
#: The columns compared between runs (everything but the free-text message).
NUMERIC_COLUMNS: tuple[str, ...] = tuple(n for n, t in COLUMNS if t in ("int", "float", "bool"))


# ---- values -----------------------------------------------------------------------------------------
def _format(kind: str, value: Any) -> str:
    if kind == "float":
        return repr(float(value))
    if kind == "bool":
        return "True" if value else "False"
    if kind == "int":
        return str(int(value))
    return str(value)


def _parse(kind: str, text: str) -> Any:
    if kind == "float":
        return float(text)
    if kind == "bool":
        if text not in ("True", "False"):
            raise InputError(f"not a boolean: {text!r}")
        return text == "True"
    if kind == "int":
        return int(text)
    return text


def _csv_line(fields: Sequence[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow(fields)
    return buf.getvalue()


def _checked(body: str) -> str:
    return f"{body},{zlib.crc32(body.encode('utf-8')):08x}\n"


def format_row(row: Mapping[str, Any]) -> list[str]:
    """A result row (column → value) as CSV fields; every column of :data:`COLUMNS` is required."""
    missing = [n for n in COLUMN_NAMES if n not in row]
    if missing:
        raise InputError(f"result row lacks the column(s) {', '.join(missing)}")
    return [_format(kind, row[name]) for name, kind in COLUMNS]


def parse_row(fields: Sequence[str]) -> dict[str, Any]:
    """CSV fields (in :data:`COLUMNS` order) → a result row."""
    if len(fields) != len(COLUMNS):
        raise InputError(f"expected {len(COLUMNS)} fields, got {len(fields)}")
    return {name: _parse(kind, text) for (name, kind), text in zip(COLUMNS, fields)}


def columns(rows: Iterable[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """Rows → column name → array (int64, float64, bool, or object for strings)."""
    if isinstance(rows, RowList):
        return rows.columns()
    rows = list(rows)
    dtype = {"int": np.int64, "float": np.float64, "bool": np.bool_, "str": object}
    return {name: np.array([r[name] for r in rows], dtype=dtype[kind]) for name, kind in COLUMNS}


# ---- result tables ----------------------------------------------------------------------------------
def results_csv_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """The results table as CSV text (header + rows in the given order)."""
    buf = io.StringIO()
    _write_results(buf, rows)
    return buf.getvalue()


def _write_results(stream: Any, rows: Iterable[Mapping[str, Any]]) -> None:
    w = csv.writer(stream, lineterminator="\n")
    w.writerow(COLUMN_NAMES)
    for r in rows:
        w.writerow(format_row(r))


def write_results_csv(path: Path, rows: Iterable[Mapping[str, Any]]) -> Path:
    """Write the results table to ``path`` atomically, row by row (no copy of the whole text in memory)."""
    def fill(handle: Any) -> None:
        text = io.TextIOWrapper(handle, encoding="utf-8", newline="")
        _write_results(text, rows)
        text.flush()
        text.detach()

    return atomic_write(path, fill)


def read_results(path: "str | os.PathLike[str]") -> dict[str, np.ndarray]:
    """Read ``sweep_results.csv`` → column name → array (see :func:`columns`)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"sweep results not found: {path}")
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or tuple(header) != COLUMN_NAMES:
            raise InputError(f"{path} is not a sweep results table (unexpected header)")
        return columns(parse_row(fields) for fields in reader)


def write_parquet(path: Path, rows: Sequence[Mapping[str, Any]],
                  settings: Mapping[str, Any] | None = None) -> Path | None:
    """Write the table as Parquet (atomically) when pyarrow is importable; None otherwise. ``settings``
    (the sweep_settings.json document) goes into the schema metadata as JSON."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    types = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}
    cols = columns(rows)
    table = pa.table({name: pa.array(cols[name], type=types[kind]) for name, kind in COLUMNS})
    if settings is not None:
        meta = dict(table.schema.metadata or {})
        meta[PARQUET_SETTINGS_KEY] = json.dumps(settings).encode("utf-8")
        table = table.replace_schema_metadata(meta)
    return atomic_write(path, lambda handle: pq.write_table(table, handle))


def read_parquet_settings(path: "str | os.PathLike[str]") -> dict[str, Any]:
    """The sweep settings stored in a ``sweep_results.parquet`` (needs pyarrow); ValueError if it has none."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    if PARQUET_SETTINGS_KEY not in meta:
        raise InputError(f"{path} holds no sweep settings (schema metadata {PARQUET_SETTINGS_KEY.decode()!r})")
    return json.loads(meta[PARQUET_SETTINGS_KEY].decode("utf-8"))


# ---- settings ---------------------------------------------------------------------------------------
def _normalise(obj: Any) -> Any:
    """JSON round trip (tuples → lists); floats keep their exact value."""
    return json.loads(json.dumps(obj, allow_nan=True))


def _differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out: list[str] = []
        for k in sorted(set(old) | set(new), key=str):
            out += _differences(old.get(k), new.get(k), f"{prefix}.{k}" if prefix else str(k))
        return out
    same = old == new or (isinstance(old, float) and isinstance(new, float) and math.isnan(old) and math.isnan(new))
    return [] if same else [prefix or "settings"]


def _valid(row: Mapping[str, Any]) -> bool:
    """A parsed row whose string columns hold allowed values (a line with a valid checksum can still have
    been written by other code): a known status, a point id >= 0, a controller name."""
    return row["status"] in STATUSES and row["point_id"] >= 0 and bool(row["controller"])


# ---- rows in memory ---------------------------------------------------------------------------------
_DTYPES = {"int": np.int64, "float": np.float64, "bool": np.bool_, "str": object}


class RowTable:
    """Result rows held as columns: numpy arrays grown by doubling, equal strings stored once (a sweep's
    controller, status and code repeat), and the slot of each point id in an array indexed by the id.
    About 0.2 kB a row, against ~2 kB as a dict of Python objects: the client of a 100,000-point sweep
    keeps tens of MB, not hundreds. Point ids are >= 0 and unique."""

    def __init__(self) -> None:
        self._n = 0
        self._cols: dict[str, np.ndarray] = {name: np.empty(0, _DTYPES[k]) for name, k in COLUMNS}
        self._slot = np.empty(0, np.int64)  # point id -> slot, -1: not here
        self._strings: dict[str, str] = {}

    def __len__(self) -> int:
        return self._n

    def __contains__(self, pid: object) -> bool:
        try:
            i = int(pid)  # type: ignore[call-overload]
        except (TypeError, ValueError):
            return False
        return 0 <= i < len(self._slot) and self._slot[i] >= 0

    def add(self, row: Mapping[str, Any]) -> None:
        """Store one complete row (every column of :data:`COLUMNS`); a point id already here is an error."""
        pid = int(row["point_id"])
        if pid < 0 or pid in self:
            raise InputError(f"point id {pid} is negative or stored twice")
        if self._n == len(self._cols["point_id"]):
            cap = max(64, 2 * self._n)
            for name in self._cols:
                grown = np.empty(cap, self._cols[name].dtype)
                grown[:self._n] = self._cols[name][:self._n]
                self._cols[name] = grown
        if pid >= len(self._slot):
            grown = np.full(max(pid + 1, 2 * len(self._slot), 64), -1, np.int64)
            grown[:len(self._slot)] = self._slot
            self._slot = grown
        for name, kind in COLUMNS:
            value = row[name]
            if kind == "str":
                value = self._strings.setdefault(str(value), str(value))
            self._cols[name][self._n] = value
        self._slot[pid] = self._n
        self._n += 1

    def row(self, pid: int) -> dict[str, Any]:
        """The row of point ``pid`` as a dict (KeyError when it is not here)."""
        if pid not in self:
            raise KeyError(pid)
        return self._row_at(int(self._slot[int(pid)]))

    def _row_at(self, slot: int) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, kind in COLUMNS:
            v = self._cols[name][slot]
            out[name] = int(v) if kind == "int" else float(v) if kind == "float" else bool(v) if kind == "bool" else v
        return out

    def sorted_slots(self) -> np.ndarray:
        """The slots in point-id order."""
        ids = self._slot[self._slot >= 0]
        return ids.astype(np.int64)

    def ids(self) -> np.ndarray:
        """The stored point ids, ascending."""
        return np.flatnonzero(self._slot >= 0)

    def columns_at(self, slots: np.ndarray) -> dict[str, np.ndarray]:
        return {name: self._cols[name][slots].copy() for name in COLUMN_NAMES}


class RowList(Sequence):
    """The rows of a :class:`RowTable` in point-id order, as a sequence of dicts made on access (a snapshot:
    rows stored later are not in it)."""

    def __init__(self, table: RowTable) -> None:
        self._table, self._slots = table, table.sorted_slots()

    def __len__(self) -> int:
        return len(self._slots)

    def __getitem__(self, i: Any) -> Any:
        if isinstance(i, slice):
            return [self._table._row_at(int(k)) for k in self._slots[i]]
        return self._table._row_at(int(self._slots[i]))

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for k in self._slots:
            yield self._table._row_at(int(k))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and len(self) == len(other) and all(a == b for a, b in zip(self, other))

    def columns(self) -> dict[str, np.ndarray]:
        """Column name → array (as :func:`columns`), straight from the table."""
        return self._table.columns_at(self._slots)


class RowMap(Mapping):
    """Point id → row dict, read-only, over a :class:`RowTable` (ids ascending)."""

    def __init__(self, table: RowTable) -> None:
        self._table = table

    def __getitem__(self, pid: int) -> dict[str, Any]:
        return self._table.row(pid)

    def __contains__(self, pid: object) -> bool:
        return pid in self._table

    def __iter__(self) -> Iterator[int]:
        return (int(i) for i in self._table.ids())

    def __len__(self) -> int:
        return len(self._table)


# ---- the store --------------------------------------------------------------------------------------
def _lock(path: Path) -> Any:
    """An exclusive, non-blocking lock on ``path`` (POSIX flock; none elsewhere), held until closed."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return None
    handle = open(path, "a")  # noqa: SIM115 — held open while the lock is needed
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        raise InputError(f"another sweep is running in {path.parent} (it holds {path.name})") from None
    return handle


class Store:
    """The output folder of one sweep: its settings, the journal of finished points and the tables.

    Args:
        out_dir: the folder (created if missing).
        key: the settings that determine the results (JSON-serialisable); compared with an existing
            ``sweep_settings.json``.
        info: informational settings saved beside ``key`` (not compared).
        fresh: start a new sweep: the previous sweep's files in ``out_dir`` are renamed ``<name>.previous``
            (:meth:`drop_previous` deletes them once the new sweep completes; :meth:`restore_previous` puts
            them back when it stops before storing any point).

    The store holds an exclusive lock on ``out_dir/.sweep.lock`` until :meth:`close` (two runs never append
    to one journal at the same time).

    Raises ValueError (one line) when ``out_dir`` holds a sweep with a different key, or a journal that
    does not belong to this program version.
    """

    def __init__(self, out_dir: "str | os.PathLike[str]", key: Mapping[str, Any],
                 info: Mapping[str, Any] | None = None, fresh: bool = False) -> None:
        self.out = Path(out_dir)
        if self.out.exists() and not self.out.is_dir():
            raise InputError(f"--out {self.out} exists and is not a folder")
        self.out.mkdir(parents=True, exist_ok=True)
        self.key = _normalise(dict(key))
        self.dropped = 0
        #: The content of sweep_settings.json (the saved one when resuming).
        self.settings: dict[str, Any] = {}
        self._lock = _lock(self.out / LOCK_FILE)
        try:
            self._open(info, fresh)
        except BaseException:
            self.close()
            raise

    def _open(self, info: Mapping[str, Any] | None, fresh: bool) -> None:
        if fresh:
            self._set_aside()
        self._check_settings(info or {})
        self._table = RowTable()
        self.recomputed = 0
        self._load_journal()

    # ---- --fresh: the previous sweep stays until the new one completes ----
    def previous_files(self) -> list[Path]:
        """The files a ``fresh`` run set aside (``<name>.previous``), those that exist."""
        return [p for p in (self.out / (n + PREVIOUS) for n in SWEEP_FILES) if p.exists()]

    def _set_aside(self) -> None:
        """Rename this folder's sweep files to ``<name>.previous``; when a set-aside sweep is already there
        (an earlier ``fresh`` run that did not complete), that one stays and the unfinished files go."""
        with sigint_deferred():
            keep = bool(self.previous_files())
            for name in SWEEP_FILES:
                path = self.out / name
                if not path.exists():
                    continue
                if keep:
                    path.unlink()
                else:
                    os.replace(path, self.out / (name + PREVIOUS))

    def drop_previous(self) -> None:
        """The new sweep completed: delete the set-aside files."""
        for p in self.previous_files():
            p.unlink(missing_ok=True)

    def restore_previous(self) -> bool:
        """When this folder's sweep holds no point and a set-aside sweep exists: put that one back (the
        new, empty sweep's files go). True if it did."""
        if len(self._table) or not self.previous_files():
            return False
        with sigint_deferred():
            for name in SWEEP_FILES:
                (self.out / name).unlink(missing_ok=True)
            for p in self.previous_files():
                os.replace(p, self.out / p.name[:-len(PREVIOUS)])
        return True

    @property
    def rows(self) -> RowMap:
        """Point id → row of every finished point (read-only view)."""
        return RowMap(self._table)

    def close(self) -> None:
        """Release the folder's lock (another run may then use it)."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self) -> "Store":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def settings_path(self) -> Path:
        return self.out / SETTINGS_FILE

    @property
    def journal_path(self) -> Path:
        return self.out / JOURNAL_FILE

    def _check_settings(self, info: Mapping[str, Any]) -> None:
        path = self.settings_path
        if path.exists():
            try:
                saved = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError) as exc:
                raise InputError(f"{path} is unreadable ({exc}); rerun with --fresh to start over") from None
            if not isinstance(saved, dict) or saved.get("format") != FORMAT or "key" not in saved:
                raise InputError(f"{path} is not a {FORMAT} settings file; rerun with --fresh to start over")
            diffs = _differences(saved["key"], self.key)
            if diffs:
                shown = ", ".join(diffs[:5]) + (f" and {len(diffs) - 5} more" if len(diffs) > 5 else "")
                raise InputError(f"{self.out} holds a sweep with different settings ({shown}); rerun with "
                                 f"--fresh to discard it, or choose another --out")
            self.settings = saved
            return
        if self.journal_path.exists():
            raise InputError(f"{self.journal_path} exists without {SETTINGS_FILE}; rerun with --fresh to start over")
        doc = {"format": FORMAT, "key": self.key, "info": _normalise(dict(info))}
        atomic_write_text(path, json.dumps(doc, indent=1) + "\n")
        self.settings = doc

    def _load_journal(self) -> None:
        path = self.journal_path
        header = _checked(_csv_line(COLUMN_NAMES))
        if not path.exists():
            atomic_write_text(path, header)
            return
        text = path.read_text(encoding="utf-8", errors="replace")
        complete, _, tail = text.rpartition("\n")  # tail: a last line without its newline (a torn write)
        lines = complete.split("\n") if "\n" in text else []
        if not lines or lines[0] + "\n" != header:
            raise InputError(f"{path} does not hold this program's result columns; rerun with --fresh to start over")
        good = [header]
        for line in lines[1:]:
            row = self._parse_line(line)
            if row is None or row["point_id"] in self._table:
                self.dropped += 1
                continue
            if row["status"] == "fmu_error" and _WORKER_FAULT.search(row["message"]):
                self.recomputed += 1  # the worker failed, not the point: not a result
                continue
            self._table.add(row)
            good.append(line + "\n")
        if tail:
            self.dropped += 1
        if self.dropped or self.recomputed:
            atomic_write_text(path, "".join(good))

    @staticmethod
    def _parse_line(line: str) -> dict[str, Any] | None:
        body, sep, crc = line.rpartition(",")
        if not sep or len(crc) != 8:
            return None
        try:
            if zlib.crc32(body.encode("utf-8")) != int(crc, 16):
                return None
            fields = next(csv.reader([body]))
            row = parse_row(fields)
        except (ValueError, StopIteration, csv.Error):
            return None
        return row if _valid(row) else None

    def append(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Append a finished batch to the journal (one write + fsync) and remember its rows. A Ctrl-C
        meanwhile is raised once both are done (the journal and :attr:`rows` always agree)."""
        if not rows:
            return
        data = "".join(_checked(_csv_line(format_row(r))) for r in rows).encode("utf-8")
        with sigint_deferred():
            fd = os.open(self.journal_path, os.O_WRONLY | os.O_APPEND)
            try:
                view = memoryview(data)
                while view:
                    n = os.write(fd, view)
                    view = view[n:]
                os.fsync(fd)
            finally:
                os.close(fd)
            for r in rows:
                self._table.add(r)

    def sorted_rows(self) -> RowList:
        """Every finished point, by point_id (a sequence of dicts made on access)."""
        return RowList(self._table)

    def write_tables(self) -> dict[str, Path]:
        """Write ``sweep_results.csv`` (and ``.parquet`` with the settings in its schema metadata, if pyarrow
        is present) atomically."""
        rows = self.sorted_rows()
        files = {"csv": write_results_csv(self.out / RESULTS_CSV, rows)}
        parquet = write_parquet(self.out / RESULTS_PARQUET, rows, self.settings)
        if parquet is not None:
            files["parquet"] = parquet
        return files
