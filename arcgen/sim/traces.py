"""`arcgen sim --save-traces`: the time series of every run, as CSV and as one MATLAB file.

One CSV per experiment and controller, `traces_<experiment>_<controller>.csv`, one row per sample
of the controller (Ts), the columns named with their SI unit (`x1_m`, `P1_Pa`, ...):

- `t_s` time; `x1d_m`, `dx1d_m_per_s` the reference position and velocity;
- `x1_m`, `x2_m_per_s`, `P1_Pa`, `P2_Pa` the true position, velocity and chamber pressures
  (gauge when Pr = 0, as the model's pressures); `x1_measured_m`, `x2_measured_m_per_s`,
  `P1_measured_Pa`, `P2_measured_Pa` what the controller read (noise, resolution, the
  transducers' offsets, the velocity estimate);
- `xv_V` the valve command the controller sent (held over the sample);
- `status` the controller's status bits of that sample (ARC and DRC; 0 for the PID, which has none);
- `theta1_m_per_s2` … `theta6_per_s` the estimate θ̂ the command of that sample used (ARC and DRC only).

`traces.mat` (scipy.io.savemat, MATLAB 5 format) holds the same columns as one struct,
`traces.<experiment>.<controller>.<column>` (names made MATLAB identifiers: `sine_0_1Hz`), with
`experiments`, `controllers` and `columns` listing the original names. Both are written into the
output folder with `arcgen.codegen.files` (atomically; a file there that arcgen did not write is refused).
"""

from __future__ import annotations

import io
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from arcgen.codegen.files import check as check_files
from arcgen.codegen.files import write_into
from arcgen.hydraulics.interface import THETA
from arcgen.sim.closed_loop import RunLog
from arcgen.sim.controllers import AdaptiveController

MAT_FILE = "traces.mat"


def unit_suffix(unit: str) -> str:
    """A unit as the tail of a column name: m/s^2 → m_per_s2, 1/s → per_s, N*s/m → N_s_per_m."""
    text = unit.replace("^", "").replace("*", "_")
    if text.startswith("1/"):
        text = "per_" + text[2:]
    return text.replace("/", "_per_")


class RecordingController(AdaptiveController):
    """ARC or DRC that also keeps each sample's status bits of its rows (`history`, (samples, rows))."""

    def reset(self, n: int) -> None:
        super().reset(n)
        self._history: list[np.ndarray] = []

    def command(self, ref: np.ndarray, y: np.ndarray) -> np.ndarray:
        u = super().command(ref, y)
        self._history.append(np.asarray(self.last.status, dtype=np.int64).reshape(-1))
        return u

    @property
    def history(self) -> np.ndarray:
        return np.stack(self._history) if self._history else np.zeros((0, 0), dtype=np.int64)


def statuses(logs: Sequence[RunLog], recorders: Mapping[str, RecordingController]) -> list[np.ndarray]:
    """Each log's status bits per sample: its controller's recorded rows (in the order of the runs
    naming it), zeros for a controller without status bits."""
    seen: dict[str, int] = {}
    out = []
    for log in logs:
        name = log.run.controller
        row = seen.get(name, 0)
        seen[name] = row + 1
        n = len(log.t)
        recorder = recorders.get(name)
        out.append(recorder.history[:n, row].copy() if recorder is not None else np.zeros(n, dtype=np.int64))
    return out


def columns(log: RunLog, status: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """The (column name, values) of one run (module docstring)."""
    cols = [
        ("t_s", log.t), ("x1d_m", log.ref[:, 0]), ("dx1d_m_per_s", log.ref[:, 1]),
        ("x1_m", log.state[:, 0]), ("x1_measured_m", log.y[:, 0]),
        ("x2_m_per_s", log.state[:, 1]), ("x2_measured_m_per_s", log.y[:, 1]),
        ("P1_Pa", log.state[:, 2]), ("P1_measured_Pa", log.y[:, 2]),
        ("P2_Pa", log.state[:, 3]), ("P2_measured_Pa", log.y[:, 3]),
        ("xv_V", log.xv), ("status", status),
    ]
    if log.theta is not None:
        cols += [(f"{name}_{unit_suffix(unit)}", log.theta[:, i]) for i, (name, unit) in enumerate(THETA)]
    return cols


def csv_text(cols: Sequence[tuple[str, np.ndarray]]) -> str:
    """The columns as CSV text: a header row of the names, then one row per sample."""
    buffer = io.StringIO()
    buffer.write(",".join(name for name, _ in cols) + "\n")
    table = np.column_stack([np.asarray(v, dtype=float) for _, v in cols])
    formats = ["%d" if name == "status" else "%.10g" for name, _ in cols]
    np.savetxt(buffer, table, fmt=formats, delimiter=",")
    return buffer.getvalue()


def _file_part(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", name) or "_"


def matlab_name(name: str, taken: set[str]) -> str:
    """`name` as a MATLAB identifier (letters, digits, _; a letter first; at most 31 characters),
    unique among `taken`."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not ident or not ident[0].isalpha():
        ident = "x" + ident
    ident = ident[:31]
    base, n = ident, 2
    while ident in taken:
        tail = f"_{n}"
        ident = base[:31 - len(tail)] + tail
        n += 1
    taken.add(ident)
    return ident


def file_names(runs: Sequence[tuple[str, str]]) -> list[str]:
    """The CSV file name of each (experiment, controller) run, unique, and last the .mat file's."""
    names: list[str] = []
    for experiment, controller in runs:
        stem = f"traces_{_file_part(experiment)}_{_file_part(controller)}"
        name, n = f"{stem}.csv", 2
        while name in names:
            name, n = f"{stem}_{n}.csv", n + 1
        names.append(name)
    return names + [MAT_FILE]


def check(out: Path, runs: Sequence[tuple[str, str]]) -> None:
    """Refuse (arcgen.codegen.files.OutputError), before any simulation, what `write` would refuse."""
    check_files(folders={out: file_names(runs)})


def mat_bytes(logs: Sequence[RunLog], status: Sequence[np.ndarray]) -> bytes:
    """All runs as one .mat file (module docstring)."""
    from scipy.io import savemat

    experiments: dict[str, str] = {}
    taken: set[str] = set()
    tree: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    controllers: dict[str, dict[str, str]] = {}
    all_columns: dict[str, None] = {}
    for log, st in zip(logs, status):
        exp = log.run.experiment
        if exp not in experiments:
            experiments[exp] = matlab_name(exp, taken)
            controllers[exp] = {}
        inner = controllers[exp]
        ctrl = log.run.controller
        if ctrl not in inner:
            inner[ctrl] = matlab_name(ctrl, set(inner.values()))
        cols = columns(log, st)
        all_columns.update(dict.fromkeys(name for name, _ in cols))
        tree.setdefault(experiments[exp], {})[inner[ctrl]] = {
            name: np.asarray(v, dtype=np.int32 if name == "status" else float) for name, v in cols}
    data = {
        "traces": tree,
        "experiments": np.array(list(experiments), dtype=object),
        "controllers": np.array(list(dict.fromkeys(log.run.controller for log in logs)), dtype=object),
        "columns": np.array(list(all_columns), dtype=object),
        "info": "arcgen sim --save-traces: traces.<experiment>.<controller>.<column>, SI units in the column names",
    }
    buffer = io.BytesIO()
    savemat(buffer, data, do_compression=True, oned_as="column")
    return buffer.getvalue()


def write(out: Path, logs: Sequence[RunLog], status: Sequence[np.ndarray]) -> list[Path]:
    """Every run's CSV and the .mat file into the output folder `out`; returns the paths."""
    names = file_names([(log.run.experiment, log.run.controller) for log in logs])
    files: dict[str, str | bytes] = {name: csv_text(columns(log, st)) for name, log, st in zip(names, logs, status)}
    files[MAT_FILE] = mat_bytes(logs, status)
    return write_into(out, files)
