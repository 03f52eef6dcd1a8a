"""Rig logs: CSV files with a header and the columns t,u,x1,P1,P2 in SI, in any order.

Optional columns: x2 (read and checked, not used: velocities come from x1 through the same
smoothing differentiator as every other derivative), Ps and Pr (measured supply and return
pressures, used instead of the model file's). A cell is a number as `arcgen.hydraulics.numbers` reads one
(ASCII decimal, finite: not `1_0`, `0.0١`, `nan` or `1e999`), as in every file arcgen reads. Every
problem is an `IdentifyError` with one line naming the file, the line and the column.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arcgen.hydraulics.numbers import CellError, CsvFileError, csv_rows, table

REQUIRED = ("t", "u", "x1", "P1", "P2")
OPTIONAL = ("x2", "Ps", "Pr")
MIN_RATE = 200.0  # Hz: the slowest sampling the identification accepts (median spacing)
MIN_SAMPLES = 50


class IdentifyError(ValueError):
    """Logs or a model file that cannot be identified from; the message is one line."""


@dataclass(frozen=True)
class Log:
    """One log's columns as float arrays; absent optional columns are None."""

    name: str
    t: np.ndarray
    u: np.ndarray
    x1: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    x2: np.ndarray | None = None
    Ps: np.ndarray | None = None
    Pr: np.ndarray | None = None

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def digest(self) -> str:
        """A hash of the numbers alone (not the name or the column order): the logs are processed
        in the order of their digests, so the order they are given in changes nothing."""
        h = hashlib.sha256()
        for name in REQUIRED + OPTIONAL:
            column = getattr(self, name)
            h.update(name.encode())
            if column is not None:
                h.update(np.ascontiguousarray(column, dtype="<f8").tobytes())
        return h.hexdigest()


def read_log(path: str | Path) -> Log:
    """Read and check one log: header, numbers, strictly increasing t, sampling of at least 200 Hz."""
    path = Path(path)
    name = path.name
    try:
        every = csv_rows(path, "log")
    except CsvFileError as exc:
        raise IdentifyError(str(exc)) from None
    header = every[0][1] if every else None
    kept = [(line, row) for line, row in every[1:] if row and any(cell.strip() for cell in row)]
    rows: list[list[str]] = [row for _, row in kept]
    lines: list[int] = [line for line, _ in kept]
    if header is None:
        raise IdentifyError(f"{path}: empty file, expected a header row with {','.join(REQUIRED)}")
    header = [h.strip() for h in header]
    for i, column in enumerate(header):
        if column in header[:i]:
            raise IdentifyError(f"{path}:1: column {column!r} appears twice in the header")
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise IdentifyError(f"{path}:1: missing column(s) {', '.join(missing)} "
                            f"(a log needs {','.join(REQUIRED)}, in any order)")
    wanted = [c for c in REQUIRED + OPTIONAL if c in header]
    index = {c: header.index(c) for c in wanted}
    for line, row in zip(lines, rows):
        if len(row) != len(header):
            raise IdentifyError(f"{path}:{line}: {len(row)} fields, the header has {len(header)}")
    try:
        data = table([[row[index[c]] for c in wanted] for row in rows])
    except CellError as exc:
        raise IdentifyError(f"{path}:{lines[exc.row]}: column {wanted[exc.column]}: {exc}") from None
    if len(rows) < MIN_SAMPLES:
        raise IdentifyError(f"{path}: {len(rows)} samples, need at least {MIN_SAMPLES}")
    t = data[:, 0]
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0])
        raise IdentifyError(f"{path}:{lines[k + 1]}: t = {t[k + 1]:.9g} s does not increase "
                            f"(t = {t[k]:.9g} s at line {lines[k]})")
    rate = 1.0 / float(np.median(steps))
    if rate < MIN_RATE:
        raise IdentifyError(f"{path}: sampled at {rate:.4g} Hz (median spacing), "
                            f"need at least {MIN_RATE:g} Hz")
    columns = {c: data[:, j].copy() for j, c in enumerate(wanted)}
    return Log(name=name, **columns)


def read_logs(paths: list[Path]) -> list[Log]:
    """Every log, in a canonical order (by content) so that the order given does not matter."""
    logs = [read_log(p) for p in paths]
    return sorted(logs, key=lambda log: (log.digest(), log.name))
