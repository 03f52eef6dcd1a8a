"""Output paths and input numbers, tried as an attacker would (issue 20, items 2, 3, 4, 6, 11).

- Links planted at the fixed temp names `.NAME.tmp` of `identify --out` and `tune --out` are never
  followed, and `--out` never becomes a link; a FIFO planted there does not hang the command.
- `identify --plan --out DIR` and `--report DIR` write through arcgen.codegen.files: a link, a FIFO or a file
  arcgen did not write at one of their names is refused in one line, and nothing is written.
- Every output path of a command is checked before anything is written: a foreign report.md survives an
  `--out` that names a folder.
- `sweep --scheduler tcp://...` to a server on 127.0.0.1 that is not Dask (it answers garbage, or says
  nothing) is one line within the connect timeout; an address that is not one is refused before any
  connection.
- Log, trajectory and eval cells are read by one number parser (arcgen.hydraulics.numbers): `1_0`, `0.0١`,
  fullwidth digits and Unicode spaces are refused wherever arcgen reads numbers.

The hostile servers listen on 127.0.0.1 only, each for at most SERVER_LIFETIME seconds, and stop by
themselves.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from identify_rig import random_rig, record, short_programs, write_log

from arcgen.codegen import files

from arcgen.hydraulics import numbers
from arcgen.cli import main
from arcgen.hydraulics.model import load_model

ROOT = Path(__file__).resolve().parents[2]
ARM = ROOT / "examples" / "identify" / "arm.yaml"
SWING = ROOT / "examples" / "swing_arm.yaml"
PRECIOUS = "precious, not arcgen's\n"
SERVER_LIFETIME = 90.0  # s: the most a hostile server lives
CONNECT_TIMEOUT = "2s"
COMMAND_TIMEOUT = 120.0  # s: a command run as a process that takes longer has hung
REPORT = ["report.md", "segments.png", "flows.png", "pressure_rates.png", "force.png", "residuals.png",
          "output_error.png"]


# --- helpers ------------------------------------------------------------------------------------------


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("arcgen: "), err
    return lines[0]


def victim(tmp_path: Path) -> Path:
    """A file of someone else's that a planted link points at."""
    path = tmp_path / "elsewhere" / "victim.txt"
    path.parent.mkdir(exist_ok=True)
    path.write_text(PRECIOUS)
    return path


def listing(folder: Path) -> dict[str, object]:
    """Every entry of a folder tree: a link's target, a FIFO's kind, a file's bytes."""
    out: dict[str, object] = {}
    for path in sorted(folder.rglob("*")):
        key = str(path.relative_to(folder))
        if path.is_symlink():
            out[key] = ("link", os.readlink(path))
        elif path.is_fifo():
            out[key] = "fifo"
        elif path.is_file():
            out[key] = path.read_bytes()
        else:
            out[key] = "folder"
    return out


def run_process(args: list[str], timeout: float = COMMAND_TIMEOUT, **env: str) -> tuple[int, str, float]:
    """`arcgen ARGS` as its own process (one that hangs is stopped, and fails the test): exit code,
    stderr, seconds."""
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "arcgen.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **env})
    return done.returncode, done.stderr, time.monotonic() - started


def short_move(path: Path) -> Path:
    """A 0.15 s move of 10 mm (columns t, x)."""
    t = np.arange(151) * 1e-3
    x = 0.005 * (1.0 - np.cos(np.pi * t / t[-1]))
    path.write_text("t,x\n" + "".join(f"{a:.3f},{b:.9f}\n" for a, b in zip(t, x)), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def rig_logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Logs of a simulated rig that `arcgen identify` identifies from (a few seconds)."""
    folder = tmp_path_factory.mktemp("logs")
    geometry = load_model(ARM, allow_identify=True).plant
    programs = short_programs()
    return [write_log(folder / f"{p.name}.csv", columns)
            for p, columns in zip(programs, record(random_rig(9173), geometry, programs))]


def identify_args(logs: list[Path], out: Path, *extra: str) -> list[str]:
    return ["identify", str(ARM), *map(str, logs), "--out", str(out), "--quiet", *extra]


# --- item 2: identify --out and tune --out --------------------------------------------------------------


def test_identify_out_never_follows_links_planted_at_its_temp_names_and_replaces_its_own_report(
        rig_logs: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = victim(tmp_path)
    results = tmp_path / "results"
    results.mkdir()
    planted = [".arm_identified.yaml.tmp", "arm_identified.yaml.tmp", ".arm_identified.yaml"]
    for name in planted:  # the names a fixed-name scheme would use
        (results / name).symlink_to(target)
    out, report = results / "arm_identified.yaml", tmp_path / "report"
    assert main(identify_args(rig_logs, out, "--report", str(report))) == 0, capsys.readouterr().err
    assert target.read_text() == PRECIOUS
    assert not out.is_symlink() and load_model(out).plant.kq1 > 0
    assert all(os.readlink(results / name) == str(target) for name in planted)
    assert sorted(p.name for p in results.iterdir()) == sorted([*planted, out.name])  # no temp file left
    assert sorted(p.name for p in report.iterdir()) == sorted([files.RECORD, *REPORT])
    first = (report / "report.md").stat().st_ino
    # the report is arcgen's own now: a second run replaces it (a new file: written aside, then moved in)
    assert main(identify_args(rig_logs, out, "--report", str(report))) == 0, capsys.readouterr().err
    assert (report / "report.md").stat().st_ino != first
    assert (report / "report.md").read_text().startswith("# Identification of `arm.yaml`")
    assert sorted(p.name for p in report.iterdir()) == sorted([files.RECORD, *REPORT])


def test_identify_refuses_an_out_that_is_a_link_and_writes_nothing(
        rig_logs: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = victim(tmp_path)
    out = tmp_path / "identified.yaml"
    out.symlink_to(target)
    report = tmp_path / "report"
    code = main(identify_args(rig_logs, out, "--report", str(report)))
    line = one_line(capsys.readouterr().err)
    assert code != 0 and f"{out}: not replaced, it is a symbolic link" in line
    assert os.readlink(out) == str(target) and target.read_text() == PRECIOUS
    assert not report.exists()  # refused before the report, not after it


def test_tune_never_follows_a_link_or_blocks_on_a_fifo_planted_at_its_temp_names(tmp_path: Path) -> None:
    target = victim(tmp_path)
    folder = tmp_path / "tuned"
    folder.mkdir()
    (folder / ".tuned.yaml.tmp").symlink_to(target)
    os.mkfifo(folder / ".tuned.tune.json.tmp")  # a writer that opens it waits for a reader forever
    before = listing(folder)
    code, err, _ = run_process(["tune", str(SWING), "--trajectory", str(short_move(tmp_path / "move.csv")),
                                "--draws", "1", "--tune", "kp", "--budget", "2", "--scheduler", "synchronous",
                                "--out", str(folder / "tuned.yaml"), "--quiet"])
    assert code == 0, err
    assert target.read_text() == PRECIOUS
    after = listing(folder)
    assert {k: v for k, v in after.items() if k in before} == before
    assert sorted(after) == sorted([*before, "tuned.yaml", "tuned.tune.json"])
    assert not (folder / "tuned.yaml").is_symlink() and load_model(folder / "tuned.yaml").controller.kp > 0
    assert set(json.loads((folder / "tuned.tune.json").read_text())["gains_after"]) == {"kp"}


def test_tune_refuses_an_out_that_is_a_link_before_it_tunes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = victim(tmp_path)
    out = tmp_path / "tuned.yaml"
    out.symlink_to(target)
    code = main(["tune", str(SWING), "--trajectory", str(short_move(tmp_path / "move.csv")), "--draws", "1",
                 "--tune", "kp", "--budget", "2", "--scheduler", "synchronous", "--out", str(out), "--quiet"])
    line = one_line(capsys.readouterr().err)
    assert code != 0 and "it is a symbolic link" in line
    assert os.readlink(out) == str(target) and target.read_text() == PRECIOUS
    assert sorted(p.name for p in tmp_path.iterdir()) == ["elsewhere", "move.csv", "tuned.yaml"]


# --- item 3: identify --plan --out DIR --------------------------------------------------------------------


@pytest.mark.parametrize("planted", ["moves_slow.csv", "README.md", files.RECORD])
def test_plan_refuses_a_link_planted_in_its_folder_and_writes_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], planted: str) -> None:
    target = victim(tmp_path)
    plan = tmp_path / "plan"
    plan.mkdir()
    (plan / planted).symlink_to(target)
    code = main(["identify", "--plan", str(ARM), "--out", str(plan), "--quiet"])
    line = one_line(capsys.readouterr().err)
    assert code != 0 and f"{plan / planted}: not replaced, it is a symbolic link" in line
    assert target.read_text() == PRECIOUS
    assert listing(plan) == {planted: ("link", str(target))}  # nothing else written either


def test_plan_refuses_a_fifo_in_its_folder_without_blocking(tmp_path: Path) -> None:
    plan = tmp_path / "plan"
    plan.mkdir()
    os.mkfifo(plan / "chirp.csv")
    code, err, _ = run_process(["identify", "--plan", str(ARM), "--out", str(plan), "--quiet"], timeout=60)
    assert code != 0 and "chirp.csv: not replaced, it is not a regular file" in one_line(err)
    assert listing(plan) == {"chirp.csv": "fifo"}


def test_plan_keeps_a_file_arcgen_did_not_write_and_replaces_its_own(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan = tmp_path / "plan"
    assert main(["identify", "--plan", str(ARM), "--out", str(plan), "--quiet"]) == 0
    first = listing(plan)
    assert main(["identify", "--plan", str(ARM), "--out", str(plan), "--quiet"]) == 0  # its own: replaced
    assert listing(plan) == first
    here = tmp_path / "project"
    here.mkdir()
    (here / "README.md").write_text(PRECIOUS)  # `--out .` in a project folder
    code = main(["identify", "--plan", str(ARM), "--out", str(here), "--quiet"])
    line = one_line(capsys.readouterr().err)
    assert code != 0 and f"{here / 'README.md'}: not replaced, arcgen did not write it there" in line
    assert listing(here) == {"README.md": PRECIOUS.encode()}


def test_plan_refuses_a_folder_that_is_a_link(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (tmp_path / "plan").symlink_to(foreign)
    code = main(["identify", "--plan", str(ARM), "--out", str(tmp_path / "plan"), "--quiet"])
    assert code != 0 and "it is a symbolic link" in one_line(capsys.readouterr().err)
    assert list(foreign.iterdir()) == []


# --- item 4: identify --report DIR ------------------------------------------------------------------------


def test_a_foreign_report_survives_an_out_that_names_a_folder(
        rig_logs: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    report = tmp_path / "report"
    report.mkdir()
    (report / "report.md").write_text(PRECIOUS)
    out = tmp_path / "out_is_a_folder"
    out.mkdir()
    before = listing(tmp_path)
    code = main(identify_args(rig_logs, out, "--report", str(report)))
    line = one_line(capsys.readouterr().err)
    assert code != 0 and f"{out}: not replaced, it is a folder" in line
    assert listing(tmp_path) == before


def test_a_report_md_arcgen_did_not_write_is_refused_before_anything_is_written(
        rig_logs: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    report = tmp_path / "docs"
    report.mkdir()
    (report / "report.md").write_text(PRECIOUS)
    out = tmp_path / "identified.yaml"
    code = main(identify_args(rig_logs, out, "--report", str(report)))
    line = one_line(capsys.readouterr().err)
    assert code != 0 and f"{report / 'report.md'}: not replaced, arcgen did not write it there" in line
    assert listing(report) == {"report.md": PRECIOUS.encode()} and not out.exists()


@pytest.mark.parametrize("kind", ["link", "fifo", "link folder"])
def test_a_report_folder_with_a_planted_link_or_fifo_is_refused(
        rig_logs: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str) -> None:
    target = victim(tmp_path)
    report = tmp_path / "report"
    if kind == "link folder":
        report.symlink_to(target.parent)
    else:
        report.mkdir()
        if kind == "link":
            (report / "force.png").symlink_to(target)
        else:
            os.mkfifo(report / "report.md")
    before = listing(tmp_path)
    out = tmp_path / "identified.yaml"
    code = main(identify_args(rig_logs, out, "--report", str(report)))
    assert code != 0 and "not " in one_line(capsys.readouterr().err)
    assert listing(tmp_path) == before and target.read_text() == PRECIOUS


# --- item 6: sweep --scheduler tcp://... -------------------------------------------------------------------


@contextlib.contextmanager
def hostile_server(answer: bytes | None) -> Iterator[str]:
    """A TCP server on 127.0.0.1 that is not Dask: it answers every connection with `answer` and holds
    it open (None: it says nothing at all). It stops when the block ends, or by itself after
    SERVER_LIFETIME seconds; yields its tcp:// address."""
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.bind(("127.0.0.1", 0))
    listener.listen(8)
    listener.settimeout(0.2)
    stop = threading.Event()
    deadline = time.monotonic() + SERVER_LIFETIME

    def serve() -> None:
        held = []
        try:
            while not stop.is_set() and time.monotonic() < deadline:
                try:
                    conn, _ = listener.accept()
                except TimeoutError:
                    continue
                held.append(conn)
                if answer is not None:
                    with contextlib.suppress(OSError):
                        conn.sendall(answer)
        finally:
            for conn in held:
                conn.close()
            listener.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    finally:
        stop.set()
        thread.join(5.0)


def sweep_args(scheduler: str, out: Path, trajectory: Path) -> list[str]:
    return ["sweep", str(SWING), "--trajectory", str(trajectory), "--draws", "1", "--controllers", "ARC",
            "--scheduler", scheduler, "--out", str(out), "--quiet"]


@pytest.mark.parametrize("answer", [b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nok" * 8, b"\xff" * 64, None],
                         ids=["http", "ones", "silent"])
def test_a_scheduler_that_is_not_dask_is_one_line_within_the_connect_timeout(
        tmp_path: Path, answer: bytes | None) -> None:
    out = tmp_path / "out"
    with hostile_server(answer) as address:
        code, err, seconds = run_process(sweep_args(address, out, short_move(tmp_path / "move.csv")),
                                         DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=CONNECT_TIMEOUT)
    assert code != 0 and one_line(err).startswith(f"arcgen: cannot reach the Dask scheduler at {address}: ")
    assert seconds < 60.0  # a 2 s connect timeout, the rest is starting Python
    assert not out.exists()


@pytest.mark.parametrize(("address", "problem"), [
    ("tcp://:::99999", "an IPv6 HOST in brackets"),
    ("tcp://127.0.0.1:99999", "port 99999 is not within 1-65535"),
    ("tcp://127.0.0.1:0", "port 0 is not within 1-65535"),
    ("tcp://[::1:8786", "tcp://HOST:PORT"),
    ("tcp://[1::2::3]:8786", "[1::2::3] is not an IPv6 address"),
    ("tcp://[zz::1]:8786", "tcp://HOST:PORT"),
    ("tcp://a..b:8786", "a..b is not a host name"),
    ("tcp://-host:8786", "tcp://HOST:PORT"),
])
def test_an_address_that_is_not_one_is_refused_before_any_connection(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], address: str, problem: str) -> None:
    out = tmp_path / "out"
    code = main(sweep_args(address, out, short_move(tmp_path / "move.csv")))
    line = one_line(capsys.readouterr().err)
    assert code == 2 and line.startswith(f"arcgen: --scheduler '{address}': ") and problem in line
    assert not out.exists()


# --- sweep --out DIR ---------------------------------------------------------------------------------------


def test_sweep_refuses_a_foreign_or_planted_file_in_its_folder_before_it_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    trajectory = short_move(tmp_path / "move.csv")
    out = tmp_path / "out"
    assert main(sweep_args("synchronous", out, trajectory)) == 0
    assert main(sweep_args("synchronous", out, trajectory)) == 0  # its own files: replaced
    target = victim(tmp_path)
    (out / "summary.json").unlink()
    (out / "summary.json").symlink_to(target)
    before = listing(out)
    assert main(sweep_args("synchronous", out, trajectory)) != 0
    assert "summary.json: not replaced, it is a symbolic link" in one_line(capsys.readouterr().err)
    (out / "summary.json").unlink()
    (out / "runs.csv").write_text(PRECIOUS)  # changed since arcgen wrote it
    assert main(sweep_args("synchronous", out, trajectory)) != 0
    assert "runs.csv: not replaced, it changed since arcgen wrote it" in one_line(capsys.readouterr().err)
    assert (out / "runs.csv").read_text() == PRECIOUS and target.read_text() == PRECIOUS
    assert sorted(listing(out)) == sorted(k for k in before if k != "summary.json")


# --- arcgen.codegen.files ------------------------------------------------------------------------------------------


def test_write_file_refuses_a_link_a_folder_and_a_fifo_and_leaves_no_temp(tmp_path: Path) -> None:
    target = victim(tmp_path)
    folder = tmp_path / "f"
    folder.mkdir()
    (folder / "link").symlink_to(target)
    (folder / "dir").mkdir()
    os.mkfifo(folder / "fifo")
    before = listing(folder)
    for name, reason in (("link", "symbolic link"), ("dir", "folder"), ("fifo", "not a regular file")):
        with pytest.raises(files.OutputError, match=reason):
            files.write_file(folder / name, "x")
    assert listing(folder) == before and target.read_text() == PRECIOUS
    files.write_file(folder / "new.txt", "one")
    files.write_file(folder / "new.txt", "two")  # a regular file the user named: replaced
    assert (folder / "new.txt").read_text() == "two"
    assert sorted(listing(folder)) == sorted([*before, "new.txt"])


def test_a_refused_write_makes_no_folder_and_a_record_that_is_not_arcgens_is_refused(tmp_path: Path) -> None:
    target = victim(tmp_path)
    (tmp_path / "link").symlink_to(target)
    with pytest.raises(files.OutputError):
        files.write({tmp_path / "new" / "deeper" / "a.txt": "a", tmp_path / "link": "b"})
    assert not (tmp_path / "new").exists()
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / files.RECORD).write_text('{"format": 1, "files": {"a.txt": "not a list"}}')
    (folder / "a.txt").write_text(PRECIOUS)
    with pytest.raises(files.OutputError, match="not arcgen's record"):
        files.write_into(folder, {"a.txt": "mine"})
    assert (folder / "a.txt").read_text() == PRECIOUS


def test_cache_entries_are_written_through_the_writer_and_a_planted_one_is_not_read(tmp_path: Path) -> None:
    from arcgen.sim.shipped import lookup, store

    target = tmp_path / "poison.json"
    target.write_text('{"gains": "poisoned"}')
    entry = tmp_path / "cache" / "pid_key.json"
    entry.parent.mkdir()
    entry.symlink_to(target)
    assert lookup("key", "pid_tuned.json", entry) is None  # a link is no cache entry
    with pytest.raises(files.OutputError, match="symbolic link"):
        store({"gains": 1}, entry)
    assert target.read_text() == '{"gains": "poisoned"}'
    entry.unlink()
    store({"gains": 1}, entry)
    assert lookup("key", "pid_tuned.json", entry) == ({"gains": 1}, "cache")


# --- item 11: one number parser ----------------------------------------------------------------------------

HOSTILE_CELLS = ["1_0", "0.0\u0661", "\u0661\u0662", "\uff11", "\u00a01.5", "1.5\u2003", "0x10", "1e999", "nan",
                 "1.5.2", "+-1", "", "1e", "in f"]


def flat_log(path: Path, bad: str, row: int, column: str) -> Path:
    """500 Hz, 3 s, no motion (refused for lack of motion), one cell of `column` replaced by `bad`."""
    rng = np.random.default_rng(0)
    t = np.arange(1500) / 500.0
    columns = {"t": t, "u": np.zeros_like(t), "x1": 0.01 + 1e-4 * rng.standard_normal(t.size),
               "P1": 2e6 + 1e4 * rng.standard_normal(t.size), "P2": 3e6 + 1e4 * rng.standard_normal(t.size)}
    cells = {c: [repr(float(v)) for v in values] for c, values in columns.items()}
    cells[column][row] = bad
    names = list(columns)
    path.write_text(",".join(names) + "\n" + "".join(",".join(cells[c][i] for c in names) + "\n"
                                                     for i in range(t.size)), encoding="utf-8")
    return path


@pytest.mark.parametrize("cell", ["1_0", "0.0\u0661", "\uff11.5", "\u00a01.5", "1.5\u2003"],
                         ids=["underscore", "arabic-indic", "fullwidth", "nbsp", "em-space"])
def test_identify_refuses_log_cells_float_would_read(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], cell: str) -> None:
    log = flat_log(tmp_path / "log.csv", cell, 40, "P1")
    out = tmp_path / "identified.yaml"
    code = main(["identify", str(ARM), str(log), "--out", str(out), "--quiet"])
    line = one_line(capsys.readouterr().err)
    assert code == 2 and line == f"arcgen: {log}:42: column P1: '{numbers.shown(cell)}' is not a number"
    assert not out.exists()


def test_identify_names_a_decimal_beyond_a_double_as_eval_does(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    log = flat_log(tmp_path / "log.csv", "1e999", 7, "t")
    assert main(["identify", str(ARM), str(log), "--out", str(tmp_path / "o.yaml"), "--quiet"]) == 2
    assert one_line(capsys.readouterr().err) == f"arcgen: {log}:9: column t: '1e999' is beyond the range of a double"


@pytest.mark.parametrize("cell", ["1_0", "0.0\u0661", "\uff11", "\u00a00.01"])
def test_a_trajectory_refuses_cells_float_would_read(tmp_path: Path, cell: str) -> None:
    from arcgen.sim.trajectory import from_csv

    path = tmp_path / "move.csv"
    path.write_text(f"t,x\n0,0\n0.001,{cell}\n0.002,0.02\n", encoding="utf-8")
    with pytest.raises(ValueError, match=r"move.csv:3: column x: '.*' is not a number"):
        from_csv(path, 1e-3)


def test_a_trajectory_with_a_byte_order_mark_reads_as_logs_and_eval_inputs_do(tmp_path: Path) -> None:
    from arcgen.sim.trajectory import from_csv

    plain, marked = tmp_path / "plain.csv", tmp_path / "marked.csv"
    short_move(plain)
    marked.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    a, b = from_csv(plain, 1e-3), from_csv(marked, 1e-3)
    np.testing.assert_array_equal(a.values, b.values)


@pytest.mark.parametrize("cell", HOSTILE_CELLS)
def test_the_shared_parser_refuses_what_float_would_read_and_what_is_not_finite(cell: str) -> None:
    with pytest.raises(numbers.NumberError):
        numbers.number(cell)


@pytest.mark.parametrize("cell", HOSTILE_CELLS + ["1.5", " -2e-3\t", "+.5", "5.", "-inf", "NaN", "Infinity"])
def test_eval_and_the_shared_parser_agree_on_every_cell(cell: str) -> None:
    """eval reads its cells a row at a time (arcgen.hydraulics.numbers.table, one match per row): it
    takes exactly the numbers the one-cell reading takes."""
    try:
        expected: float | None = numbers.number(cell, finite=False)
    except numbers.NumberError:
        expected = None
    try:
        got: float | None = float(numbers.table([["0", cell, "1"]], finite=False)[0, 1])
    except numbers.CellError as exc:
        assert exc.column == 1
        got = None
    assert (got is None) == (expected is None)
    assert got is None or got == expected or (np.isnan(got) and np.isnan(expected))


def test_sim_out_never_writes_through_a_planted_link(tmp_path) -> None:
    """`arcgen sim --out DIR`: a link planted at metrics.json is refused before any simulation, one at a
    figure's name when the outputs are written; the files the links point to are untouched, and a
    clean folder gets every output."""
    import subprocess
    import sys

    from short_move import write_move_csv

    move = write_move_csv(tmp_path / "move.csv")
    model = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    command = [sys.executable, "-m", "arcgen.cli", "sim", str(model), "--trajectory", str(move), "--controllers",
               "ARC", "--backend", "python", "--quiet", "--out"]
    for name in ("metrics.json", "trajectories.png"):
        out = tmp_path / f"out_{name}"
        out.mkdir()
        (out / name).symlink_to(victim)
        done = subprocess.run([*command, str(out)], capture_output=True, text=True, timeout=600)
        assert done.returncode != 0 and len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert "symbolic link" in done.stderr and victim.read_text() == "keep"
        assert (out / name).is_symlink() and not (out / "report.md").exists()
    clean = tmp_path / "clean"
    done = subprocess.run([*command, str(clean)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert {"metrics.json", "report.md", "loop_bode.png", "trajectories.png"} <= {p.name for p in clean.iterdir()}
