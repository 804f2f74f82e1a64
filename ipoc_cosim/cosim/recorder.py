"""Result logging: preallocated row buffers, the CosimResult container, CSV/npz files.

All files are written atomically: to a temporary file in the destination folder,
flushed and fsync'ed, then moved over the destination (:func:`ipoc_cosim.atomic.atomic_write`).
"""

from __future__ import annotations

import csv
import ctypes
import io
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..atomic import atomic_write
from ..errors import InputError

__all__ = ["CosimResult", "LOG_SUFFIXES", "PathLike", "Recorder", "drop_stale_partials", "read_csv", "read_npz",
           "write_csv", "write_npz"]

PathLike = str | os.PathLike

# ----------------------------------------------------------------------------------
# CSV and npz

#: The log formats; a stopped run's ``<stem>.partial<suffix>`` of one format makes the other format's stale.
LOG_SUFFIXES = (".csv", ".npz")


def drop_stale_partials(written: Sequence[Path]) -> list[Path]:
    """Remove, beside each ``<stem>.partial.<fmt>`` just written, the other format's ``<stem>.partial.<other>``
    that an earlier stopped run left (it holds rows of another run, not of this one); returns those removed.
    Only regular files (or links, not what they point to) with exactly that name are touched."""
    removed = []
    keep = {Path(p).resolve() for p in written}
    for p in map(Path, written):
        for suffix in LOG_SUFFIXES:
            other = p.with_suffix(suffix)
            if other.resolve() in keep or not (other.is_symlink() or other.is_file()):
                continue
            other.unlink()
            removed.append(other)
    return removed


def _csv_quote(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def write_csv(path: PathLike, data: np.ndarray) -> Path:
    """Write a structured array as CSV (FMI cross-check style), atomically.

    Header: quoted field names (``"time","plant.x",...``); values ``%.17g``, comma
    separated, one row per line. ``data`` has shape (n_rows,) with float fields.
    """
    names = data.dtype.names or ()
    header = ",".join(_csv_quote(n) for n in names)
    matrix = _as_matrix(data)

    def write(handle: BinaryIO) -> None:
        handle.write((header + "\n").encode("utf-8"))
        if matrix.shape[0]:
            np.savetxt(handle, matrix, fmt="%.17g", delimiter=",")

    return atomic_write(path, write)


def read_csv(path: PathLike) -> np.ndarray:
    """A result CSV → float64 structured array of shape (n_rows,), one field per column.

    The one reader of the format :func:`write_csv` writes; it also reads fmpy's result CSV (booleans
    ``True``/``False`` as 1/0). A header-only file gives 0 rows. Raises InputError (one line naming the
    file, and the line and column where it applies) for a missing, non-text, ragged or non-numeric file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"CSV file not found: {path}")
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            header = next(csv.reader([handle.readline()]), [])
            body = handle.read()
    except UnicodeDecodeError as exc:
        raise InputError(f"{path} is not a readable CSV text file: {exc}") from None
    names = [h.strip() for h in header]
    if not names:
        raise InputError(f"{path} is not a result CSV (the file is empty)")
    if not body.strip():
        return _from_matrix(np.empty((0, len(names))), names)
    try:
        values = np.loadtxt(io.StringIO(body), delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError:  # not plain numbers: booleans, or a damaged file (say where)
        values = _parse_rows(path, names, body)
    if values.shape[1] != len(names):
        raise InputError(f"{path}: {values.shape[1]} field(s) per row, the header has {len(names)}")
    return _from_matrix(values, names)


_BOOLEANS = {"true": 1.0, "false": 0.0}


def _parse_rows(path: Path, names: Sequence[str], body: str) -> np.ndarray:
    """Row-by-row parse of a CSV body (after the header line) with line-precise errors."""
    rows = []
    for offset, row in enumerate(csv.reader(io.StringIO(body, newline=""))):
        if not row:
            continue
        line = offset + 2
        if len(row) != len(names):
            raise InputError(f"{path} line {line}: {len(row)} field(s), the header has {len(names)}")
        parsed = []
        for name, text in zip(names, row):
            cell = text.strip().lower()
            try:
                parsed.append(_BOOLEANS[cell] if cell in _BOOLEANS else float(cell))
            except ValueError:
                raise InputError(f"{path} line {line}, column {name!r}: not a number: {text!r}") from None
        rows.append(parsed)
    return np.array(rows, dtype=np.float64).reshape(len(rows), len(names))


def write_npz(path: PathLike, data: np.ndarray, metadata: dict[str, object]) -> Path:
    """Write ``data`` (structured array) and scalar ``metadata`` to an .npz, atomically.

    Metadata values are stored as 0-d arrays (None is stored as an empty string).
    """
    arrays: dict[str, np.ndarray] = {"data": data}
    for key, value in metadata.items():
        arrays[f"meta_{key}"] = np.asarray("" if value is None else value)
    return atomic_write(path, lambda handle: np.savez(handle, **arrays))


def read_npz(path: PathLike) -> tuple[np.ndarray, dict[str, object]]:
    """Read an .npz written by :func:`write_npz`: (structured array, metadata dict)."""
    with np.load(path, allow_pickle=False) as archive:
        data = archive["data"]
        meta = {key[5:]: archive[key].item() for key in archive.files if key.startswith("meta_")}
    return data, meta


def _as_matrix(data: np.ndarray) -> np.ndarray:
    names = data.dtype.names or ()
    matrix = np.empty((data.shape[0], len(names)), dtype=np.float64)
    for j, name in enumerate(names):
        matrix[:, j] = data[name]
    return matrix


def _from_matrix(matrix: np.ndarray, names: Sequence[str]) -> np.ndarray:
    dtype = np.dtype([(name, np.float64) for name in names])
    data = np.empty(matrix.shape[0], dtype=dtype)
    for j, name in enumerate(names):
        data[name] = matrix[:, j]
    return data


# ----------------------------------------------------------------------------------
# result


@dataclass
class CosimResult:
    """Outcome of one co-simulation run.

    Attributes:
        data: structured array, shape (n_rows,), float64 fields "time" [s] then
            "instance.variable" (outputs of every instance, then the logged inputs).
        status: "completed" or "stopped".
        message: None, or why the run stopped (instance, time, FMU log).
        steps: macro steps completed.
        wall_time: seconds spent in the run (initialization + stepping).
        step: communication step size h [s]; algorithm: "gauss-seidel" or "jacobi".
        start_time, stop_time: requested horizon [s].
        unconnected: inputs ("instance.variable") neither connected nor set: they kept their start values.
    """

    data: np.ndarray
    status: str
    message: str | None
    steps: int
    wall_time: float
    step: float
    algorithm: str
    start_time: float
    stop_time: float
    unconnected: tuple[str, ...] = ()

    def __getitem__(self, name: str) -> np.ndarray:
        """Column ``name`` ("time" or "instance.variable"), shape (n_rows,)."""
        if name not in (self.data.dtype.names or ()):
            available = ", ".join(self.columns)
            raise KeyError(f"no column {name!r}; available: {available}")
        return self.data[name]

    def __len__(self) -> int:
        return int(self.data.shape[0])

    @property
    def columns(self) -> tuple[str, ...]:
        """All column names, "time" first."""
        return tuple(self.data.dtype.names or ())

    @property
    def time(self) -> np.ndarray:
        """Logged communication points [s], shape (n_rows,)."""
        return self.data["time"]

    def metadata(self) -> dict[str, object]:
        """Scalar run information stored next to the data in .npz files."""
        return {
            "status": self.status,
            "message": self.message,
            "steps": self.steps,
            "wall_time": self.wall_time,
            "step": self.step,
            "algorithm": self.algorithm,
            "start_time": self.start_time,
            "stop_time": self.stop_time,
        }

    def to_csv(self, path: PathLike) -> Path:
        """Write the data as CSV (atomic)."""
        return write_csv(path, self.data)

    def to_npz(self, path: PathLike) -> Path:
        """Write data and metadata as .npz (atomic)."""
        return write_npz(path, self.data, self.metadata())

    @classmethod
    def from_npz(cls, path: PathLike) -> CosimResult:
        """Load a result written by :meth:`to_npz`."""
        data, meta = read_npz(path)
        message = meta.get("message") or None
        return cls(
            data=data,
            status=str(meta["status"]),
            message=None if message is None else str(message),
            steps=int(meta["steps"]),
            wall_time=float(meta["wall_time"]),
            step=float(meta["step"]),
            algorithm=str(meta["algorithm"]),
            start_time=float(meta["start_time"]),
            stop_time=float(meta["stop_time"]),
        )


# ----------------------------------------------------------------------------------
# recorder


class Recorder:
    """Preallocated log of raw value buffers, one row per logged communication point.

    The master keeps all current values in two ctypes arrays: ``real_buffer``
    (c_double, holds the time in slot 0) and ``int_buffer`` (c_int, Integer/Boolean
    values). :meth:`append` copies both whole buffers into the next row with memmove
    (no allocation); :meth:`finish` picks and orders the logged columns once.

    Args:
        capacity: maximum number of rows.
        real_buffer, int_buffer: the master's value buffers (int_buffer may be empty).
        columns: (name, kind, slot) per logged column, in output order; kind "R" for
            real_buffer slots, "I" for int_buffer slots (cast to float64).
    """

    def __init__(
        self,
        capacity: int,
        real_buffer: ctypes.Array,
        int_buffer: ctypes.Array,
        columns: Sequence[tuple[str, str, int]],
    ) -> None:
        self.capacity = int(capacity)
        self.columns = list(columns)
        self.rows = 0
        n_real, n_int = len(real_buffer), len(int_buffer)
        self._real = np.empty((self.capacity, n_real), dtype=np.float64)
        self._int = np.empty((self.capacity, max(n_int, 1)), dtype=np.int32)
        self._real_src = ctypes.addressof(real_buffer)
        self._int_src = ctypes.addressof(int_buffer)
        self._real_bytes = n_real * ctypes.sizeof(ctypes.c_double)
        self._int_bytes = n_int * ctypes.sizeof(ctypes.c_int)
        self._real_dst = self._real.ctypes.data
        self._int_dst = self._int.ctypes.data
        self._int_stride = self._int.strides[0]
        self._last_time = float("nan")

    def append(self) -> None:
        """Copy the current buffers into the next row (raises if full)."""
        row = self.rows
        if row >= self.capacity:
            raise IndexError("recorder is full")
        ctypes.memmove(self._real_dst + row * self._real_bytes, self._real_src, self._real_bytes)
        if self._int_bytes:
            ctypes.memmove(self._int_dst + row * self._int_stride, self._int_src, self._int_bytes)
        self.rows = row + 1

    def last_time(self) -> float:
        """Time [s] of the last row, or nan if empty."""
        return float(self._real[self.rows - 1, 0]) if self.rows else float("nan")

    def finish(self) -> np.ndarray:
        """The logged rows as a structured float64 array: "time" then ``columns``."""
        names = ["time"] + [name for name, _, _ in self.columns]
        dtype = np.dtype([(name, np.float64) for name in names])
        n = self.rows
        data = np.empty(n, dtype=dtype)
        data["time"] = self._real[:n, 0]
        for name, kind, slot in self.columns:
            source = self._real if kind == "R" else self._int
            data[name] = source[:n, slot]
        return data
