"""`arcgen eval` against the hand-written reference, through the real console script.

Models that are not in the repository (support.CONFIGS and a cylinder of other geometry, all written
in units other than SI) are built with `arcgen build` into a temporary folder, evaluated row by row
with `arcgen eval --backend python` and `--backend c`, and every output column is compared with
`reference_step`: by support's tolerance rule (1e-12 relative, with its floor under cancellation)
and by a plain 1e-9 relative check.
"""

from __future__ import annotations

import copy
import csv
import math
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from reference.arc_reference import nominal_theta, reference_step
from support import CONFIGS, OUT_KEYS, THETA_KEYS, mismatches, random_points, theta_bounds, to_yaml

from arcgen.cli import main

ARCGEN = shutil.which("arcgen", path=str(Path(sys.executable).parent)) or "arcgen"
REF_COLUMNS = ("x1d", "dx1d", "ddx1d", "dddx1d")
Y_COLUMNS = ("x1", "x2", "P1", "P2")
INPUT_COLUMNS = (*REF_COLUMNS, *Y_COLUMNS, *THETA_KEYS)
OUTPUT_COLUMNS = (*OUT_KEYS, *(f"{k}_next" for k in THETA_KEYS), "status")
RTOL_PLAIN = 1e-9
BACKENDS = ("python", "c")


def small_cylinder_model() -> dict[str, Any]:
    """A 50/30 mm cylinder at 210 bar: other geometry, scaling and stroke than the paper's, with
    friction and leakage, epsilon in step 2 only, all six parameters adapted, and v_c, dp_min,
    xv_max and every theta init left to their defaults."""
    m = copy.deepcopy(CONFIGS["friction_leak_model"]())
    m["name"] = "small_cylinder"
    bore, rod = 0.050, 0.030
    a1 = math.pi * bore**2 / 4
    m["plant"].update(
        A1=a1, A2=a1 - math.pi * rod**2 / 4, Vh1=2.5e-4, Vh2=4.0e-4, kq1=2.0e-8, kq2=1.9e-8,
        beta_e=1.2e9, Ps=2.1e7, Pr=3.0e5, m=150.0, b=800.0, Fc=120.0,
        Ctm=1.0e-13, Cem1=5.0e-14, Cem2=8.0e-14, stroke=[-0.1, 0.25],
    )
    m["scaling"].update(Sc3=1.0e7, Sc4=0.1)
    c = m["controller"]
    c.update(gain_form="constant", eps2=None, eps3=2.0e5, delta_d=0.0, kp=30.0, k2=25.0, k3=40.0)
    for key in ("v_c", "dp_min", "xv_max"):
        del c[key]
    nominal = nominal_theta(m)
    scale = ((0.5, 2.0), None, (0.4, 1.6), (0.0, 3.0), (0.0, 3.0), (0.0, 3.0))
    gammas = (0.5, 2.0, 0.01, 0.02, 0.02, 0.02)
    for key, nom, factors, gamma in zip(THETA_KEYS, nominal, scale, gammas):
        lo, hi = (-50.0, 50.0) if factors is None else (factors[0] * nom, factors[1] * nom)
        c["theta"][key] = {"min": lo, "max": hi, "gamma": gamma}
    return m


MODELS = {**{name: make for name, make in CONFIGS.items()}, "small_cylinder_model": small_cylinder_model}


@dataclass(frozen=True)
class Built:
    model: dict[str, Any]
    build_dir: Path


@dataclass(frozen=True)
class Workspace:
    root: Path
    env: dict[str, str]
    builds: dict[str, Built]


def run_arcgen(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([ARCGEN, *map(str, args)], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=120)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    """Every model of MODELS written with units and built by `arcgen build` (in parallel)."""
    root = tmp_path_factory.mktemp("eval")
    env = {**os.environ, "ARCGEN_CACHE_DIR": str(root / "cache")}
    out = root / "builds"
    jobs = {}
    for name, make in MODELS.items():
        model = make()
        path = root / f"{name}.yaml"
        path.write_text(to_yaml(model, units=True))
        jobs[name] = (model, subprocess.Popen([ARCGEN, "build", str(path), "--out", str(out)], env=env, cwd=root,
                                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    builds = {}
    for name, (model, job) in jobs.items():
        stdout, stderr = job.communicate(timeout=300)
        assert job.returncode == 0, f"arcgen build {name}: {stderr}"
        builds[name] = Built(model, out / model["name"])
    return Workspace(root, env, builds)


# --- input rows -------------------------------------------------------------------------------


def _text(value: float) -> str:
    return repr(float(value))


def operating_rows(model: dict[str, Any], n: int, seed: int) -> list[list[float]]:
    """Random operating points plus the safety paths: stroke clamp, theta clamp, saturation,
    non-finite inputs and a non-finite estimate."""
    rows = [[*ref, *y, *th] for ref, y, th in random_points(model, n, seed)]
    lo, hi = theta_bounds(model)
    smin, smax = model["plant"]["stroke"]
    base = list(rows[0])
    edge = [
        base[:4] + [smax + 0.01, *base[5:]],  # beyond the stroke end
        base[:4] + [smin - 0.02, *base[5:]],
        base[:8] + [2 * hi[0], lo[1] - 1.0, *base[10:]],  # estimates outside their bounds
        [base[0] + 0.05, *base[1:]],  # a large error: the valve saturates
        base[:6] + [math.nan, *base[7:]],  # a pressure sensor gives NaN
        [*base[:3], math.inf, *base[4:]],
        base[:9] + [math.nan, *base[10:]],  # the estimate itself is not finite
        base[:5] + [0.0, *base[6:]],  # standstill
    ]
    return [[float(v) for v in row] for row in rows + edge]


def write_csv(path: Path, columns: tuple[str, ...], rows: list[list[float]]) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        writer.writerows([_text(v) for v in row] for row in rows)


def read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open(newline="") as handle:
        header, *rows = list(csv.reader(handle))
    return header, rows


def result_of(header: list[str], row: list[str]) -> dict[str, Any]:
    cell = dict(zip(header, row))
    return {
        **{k: float(cell[k]) for k in OUT_KEYS},
        "theta_next": [float(cell[f"{k}_next"]) for k in THETA_KEYS],
        "status": int(cell["status"]),
    }


def plain_relative_errors(got: dict[str, Any], ref: dict[str, Any]) -> list[str]:
    """Columns where got and ref differ by more than RTOL_PLAIN relative (or are not finite)."""
    pairs = [(k, got[k], float(ref[k])) for k in OUT_KEYS]
    pairs += [(f"theta{i + 1}_next", a, float(b)) for i, (a, b) in enumerate(zip(got["theta_next"], ref["theta_next"]))]
    bad = [f"{k} got={a!r} ref={b!r}" for k, a, b in pairs
           if not (math.isfinite(a) and abs(a - b) <= RTOL_PLAIN * max(abs(a), abs(b)))]
    if got["status"] != ref["status"]:
        bad.append(f"status got={got['status']} ref={ref['status']}")
    return bad


def compare_rows(model: dict[str, Any], inputs: list[list[float]], theta_in: Iterator[list[float]],
                 header: list[str], rows: list[list[str]]) -> list[str]:
    """Every disagreement between the output rows and the reference, by both rules."""
    problems = []
    for n, (values, theta, row) in enumerate(zip(inputs, theta_in, rows, strict=True)):
        ref, y = values[:4], values[4:8]
        expected = reference_step(model, ref, y, theta)
        got = result_of(header, row)
        for text in mismatches(model, got, expected, ref, y, theta) + plain_relative_errors(got, expected):
            problems.append(f"row {n + 2}: {text}")
    return problems


# --- eval against the reference ---------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", MODELS)
def test_eval_gives_the_reference_results_on_every_output_column(workspace: Workspace, name: str,
                                                                 backend: str) -> None:
    built = workspace.builds[name]
    inputs = operating_rows(built.model, 60, seed=sum(map(ord, name)))
    source, target = workspace.root / f"{name}-{backend}-in.csv", workspace.root / f"{name}-{backend}-out.csv"
    write_csv(source, INPUT_COLUMNS, inputs)
    done = run_arcgen(["eval", built.build_dir, "--backend", backend, "--input", source, "--output", target],
                      workspace.env, workspace.root)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    header, rows = read_csv(target)
    assert header == [*INPUT_COLUMNS, *OUTPUT_COLUMNS]
    assert len(rows) == len(inputs)
    statuses = {int(row[-1]) for row in rows}
    assert {0, 1, 2, 4, 8} <= {s & bit for s in statuses for bit in (1, 2, 4, 8)}, "safety paths not reached"
    assert compare_rows(built.model, inputs, (row[8:] for row in inputs), header, rows) == []


def test_eval_copies_the_input_columns_verbatim_and_in_order(workspace: Workspace, tmp_path: Path) -> None:
    built = workspace.builds["paper_model"]
    inputs = operating_rows(built.model, 5, seed=3)
    columns = ("note", *reversed(INPUT_COLUMNS))  # extra columns and any order are kept as they are
    source, target = tmp_path / "in.csv", tmp_path / "out.csv"
    with source.open("w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        for n, row in enumerate(inputs):
            writer.writerow([f"sample {n}", *(f"{v:.17e}" for v in reversed(row))])
    assert main(["eval", str(built.build_dir), "--input", str(source), "--output", str(target)]) == 0
    in_header, in_rows = read_csv(source)
    header, rows = read_csv(target)
    assert header == [*in_header, *OUTPUT_COLUMNS]
    assert [row[: len(in_header)] for row in rows] == in_rows
    expected = [reference_step(built.model, row[:4], row[4:8], row[8:]) for row in inputs]
    assert [result_of(header, row)["status"] for row in rows] == [r["status"] for r in expected]


# --- --carry-theta ----------------------------------------------------------------------------


def logged_run(model: dict[str, Any], n: int) -> list[list[float]]:
    """A smooth move near the reference, as a logged run would have it: reference and measurement
    columns only."""
    p = model["plant"]
    smin, smax = p["stroke"]
    amp, w = 0.4 * (smax - smin), 3.0
    mid = 0.5 * (smin + smax)
    rows = []
    for k in range(n):
        t = k * model["controller"]["Ts"] * 20
        ref = [mid + amp * math.sin(w * t), amp * w * math.cos(w * t), -amp * w**2 * math.sin(w * t),
               -amp * w**3 * math.cos(w * t)]
        y = [ref[0] + 0.002 * math.sin(7 * t), ref[1] - 0.01 * math.cos(5 * t),
             p["Pr"] + 0.55 * (p["Ps"] - p["Pr"]) + 1e5 * math.sin(t), p["Pr"] + 0.4 * (p["Ps"] - p["Pr"])]
        rows.append(ref + y)
    return rows


def carried_thetas(model: dict[str, Any], header: list[str], rows: list[list[str]]) -> Iterator[list[float]]:
    """theta0, then each output row's theta_next: what the next row must have started from."""
    yield [model["controller"]["theta"][k].get("init", nom) for k, nom in zip(THETA_KEYS, nominal_theta(model))]
    for row in rows[:-1]:
        yield result_of(header, row)["theta_next"]


@pytest.mark.parametrize("backend", BACKENDS)
def test_carry_theta_starts_at_theta0_and_carries_the_estimate_from_row_to_row(workspace: Workspace,
                                                                               backend: str) -> None:
    built = workspace.builds["theorem_model"]
    inputs = logged_run(built.model, 80)
    source, target = workspace.root / f"log-{backend}.csv", workspace.root / f"replay-{backend}.csv"
    write_csv(source, (*REF_COLUMNS, *Y_COLUMNS), inputs)  # no theta columns at all
    done = run_arcgen(["eval", built.build_dir, "--backend", backend, "--input", source, "--output", target,
                       "--carry-theta"], workspace.env, workspace.root)
    assert done.returncode == 0, done.stderr
    header, rows = read_csv(target)
    assert header == [*REF_COLUMNS, *Y_COLUMNS, *OUTPUT_COLUMNS]
    assert compare_rows(built.model, inputs, carried_thetas(built.model, header, rows), header, rows) == []

    # The whole replay against the reference's own replay: the estimate really moves, and the same way.
    theta = next(carried_thetas(built.model, header, rows))
    start = np.array(theta)
    for values, row in zip(inputs, rows):
        expected = reference_step(built.model, values[:4], values[4:8], theta)
        assert plain_relative_errors(result_of(header, row), expected) == []
        theta = expected["theta_next"]
    assert np.all(np.abs(np.array(theta) - start) > 0), "every parameter of this model is adapted"


def test_carry_theta_ignores_theta_columns_that_are_present(workspace: Workspace, tmp_path: Path) -> None:
    built = workspace.builds["friction_leak_model"]
    inputs = logged_run(built.model, 20)
    write_csv(tmp_path / "bare.csv", (*REF_COLUMNS, *Y_COLUMNS), inputs)
    write_csv(tmp_path / "with-theta.csv", INPUT_COLUMNS, [row + [1e3] * 6 for row in inputs])
    for name in ("bare", "with-theta"):
        assert main(["eval", str(built.build_dir), "--input", str(tmp_path / f"{name}.csv"),
                     "--output", str(tmp_path / f"{name}-out.csv"), "--carry-theta"]) == 0
    bare_header, bare = read_csv(tmp_path / "bare-out.csv")
    header, rows = read_csv(tmp_path / "with-theta-out.csv")
    assert [result_of(header, row) for row in rows] == [result_of(bare_header, row) for row in bare]
    assert all(result_of(header, row)["status"] & 8 == 0 for row in rows), "the 1e3 columns were used"


def test_eval_reads_a_csv_file_that_starts_with_a_byte_order_mark(workspace: Workspace, tmp_path: Path) -> None:
    built = workspace.builds["paper_model"]
    inputs = operating_rows(built.model, 3, seed=5)
    write_csv(tmp_path / "plain.csv", INPUT_COLUMNS, inputs)
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "plain.csv").read_bytes())
    for name in ("plain", "bom"):
        assert main(["eval", str(built.build_dir), "--input", str(tmp_path / f"{name}.csv"),
                     "--output", str(tmp_path / f"{name}-out.csv")]) == 0
    assert (tmp_path / "bom-out.csv").read_bytes() == (tmp_path / "plain-out.csv").read_bytes()


# --- CSV problems -----------------------------------------------------------------------------


def _good_lines(model: dict[str, Any]) -> list[str]:
    return [",".join(_text(v) for v in row) for row in operating_rows(model, 3, seed=11)[:3]]


def csv_missing_column(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    header = ",".join(c for c in INPUT_COLUMNS if c != "theta3")
    lines = [",".join(line.split(",")[:10] + line.split(",")[11:]) for line in _good_lines(model)]
    return "\n".join([header, *lines, ""]).encode(), [], "in.csv:1: missing column(s) theta3"


def csv_missing_measurement_with_carry(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    header = ",".join(c for c in (*REF_COLUMNS, *Y_COLUMNS) if c != "P2")
    lines = [",".join(line.split(",")[:7]) for line in _good_lines(model)]
    return "\n".join([header, *lines, ""]).encode(), ["--carry-theta"], "in.csv:1: missing column(s) P2"


def csv_not_a_number(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    lines = _good_lines(model)
    fields = lines[2].split(",")
    fields[5] = "0.1m/s"
    # a blank line before the bad row: the line number counts it
    text = "\n".join([",".join(INPUT_COLUMNS), lines[0], "", lines[1], ",".join(fields), ""])
    return text.encode(), [], "in.csv:5: column x2: '0.1m/s' is not a number"


def csv_empty_cell(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    lines = _good_lines(model)
    fields = lines[1].split(",")
    fields[13] = ""
    return "\n".join([",".join(INPUT_COLUMNS), lines[0], ",".join(fields), ""]).encode(), [], \
        "in.csv:3: column theta6: '' is not a number"


def csv_empty_file(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    return b"", [], "in.csv: empty file"


def csv_short_row(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    lines = _good_lines(model)
    return "\n".join([",".join(INPUT_COLUMNS), lines[0], lines[1].rsplit(",", 1)[0], ""]).encode(), [], \
        "in.csv:3: 13 fields, the header has 14"


def csv_not_utf8(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    return ",".join(INPUT_COLUMNS).encode() + b"\n\xff\xfe1,2\n", [], "in.csv: the input is not UTF-8 text"


def csv_nul_byte(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    lines = _good_lines(model)
    return "\n".join([",".join(INPUT_COLUMNS), lines[0], "1\0,2", ""]).encode(), [], "in.csv:3:"


def csv_unterminated_quote(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    lines = _good_lines(model)
    return "\n".join([",".join(("note", *INPUT_COLUMNS)), "a," + lines[0], '"b,' + lines[1], "c," + lines[2],
                      ""]).encode(), [], "in.csv:3: a quoted field is not closed"


def csv_text_after_a_closing_quote(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    lines = _good_lines(model)
    return "\n".join([",".join(("note", *INPUT_COLUMNS)), '"a"b,' + lines[0], ""]).encode(), [], "in.csv:2:"


def csv_duplicate_column(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    lines = _good_lines(model)
    header = ",".join((*INPUT_COLUMNS, "x2"))
    return "\n".join([header, *(line + ",0.5" for line in lines), ""]).encode(), [], \
        "in.csv:1: column 'x2' appears twice (columns 6 and 15)"


def csv_an_output_column_as_input(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    lines = _good_lines(model)
    return "\n".join([",".join((*INPUT_COLUMNS, "status")), *(line + ",0" for line in lines), ""]).encode(), [], \
        "in.csv:1: column 'status' is an output column"


def _one_cell(model: dict[str, Any], index: int, text: str) -> bytes:
    lines = _good_lines(model)
    fields = lines[1].split(",")
    fields[index] = text
    return "\n".join([",".join(INPUT_COLUMNS), lines[0], ",".join(fields), lines[2], ""]).encode()


def csv_underscore_digits(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    return _one_cell(model, 6, "3_000_000"), [], "in.csv:3: column P1: '3_000_000' is not a number"


def csv_arabic_indic_digits(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    return _one_cell(model, 6, "\u0663\u0660\u0660\u0660\u0660\u0660\u0660"), [], "in.csv:3: column P1:"


def csv_fullwidth_digits(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    return _one_cell(model, 0, "\uff10.\uff11"), [], "in.csv:3: column x1d:"


def csv_overflow_to_infinity(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    return _one_cell(model, 7, "1e999"), [], "in.csv:3: column P2: '1e999' is beyond the range of a double"


def csv_overflow_in_a_theta_column(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    return _one_cell(model, 12, "-2e308"), [], "in.csv:3: column theta5: '-2e308' is beyond the range"


def csv_hexadecimal(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    return _one_cell(model, 3, "0x10"), [], "in.csv:3: column dddx1d: '0x10' is not a number"


def csv_header_only(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    return (",".join(INPUT_COLUMNS) + "\n\n").encode(), [], "in.csv: no data rows, only a header"


def csv_newline_in_a_header_name(model: dict[str, Any]) -> tuple[bytes, list[str], str]:
    lines = _good_lines(model)
    return "\n".join(['"no\nte",' + ",".join(INPUT_COLUMNS) + ',"no\nte"', *(f"a,{line},b" for line in lines),
                      ""]).encode(), [], "in.csv:1: column 'no\\nte' appears twice (columns 1 and 16)"


CSV_CASES = {f.__name__.removeprefix("csv_"): f for f in (
    csv_missing_column, csv_missing_measurement_with_carry, csv_not_a_number, csv_empty_cell, csv_empty_file,
    csv_short_row, csv_not_utf8, csv_nul_byte, csv_unterminated_quote, csv_text_after_a_closing_quote,
    csv_duplicate_column, csv_an_output_column_as_input, csv_underscore_digits, csv_arabic_indic_digits,
    csv_fullwidth_digits, csv_overflow_to_infinity, csv_overflow_in_a_theta_column, csv_hexadecimal,
    csv_header_only, csv_newline_in_a_header_name)}
CSV_CASES_BY_SUBPROCESS = ("missing_column", "not_a_number", "empty_file", "header_only", "unterminated_quote")


def _one_line_error(stderr: str) -> str:
    assert "Traceback" not in stderr
    assert stderr.count("\n") == 1 and stderr.endswith("\n"), stderr
    assert stderr.startswith("arcgen: ")
    return stderr


@pytest.mark.parametrize("case", CSV_CASES)
def test_a_bad_input_csv_gets_one_line_naming_the_problem_and_no_output(
        workspace: Workspace, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    built = workspace.builds["paper_model"]
    content, flags, expected = CSV_CASES[case](built.model)
    (tmp_path / "in.csv").write_bytes(content)
    out_dir = tmp_path / "results"
    args = ["eval", str(built.build_dir), "--input", str(tmp_path / "in.csv"),
            "--output", str(out_dir / "out.csv"), *flags]
    rc = main(args)
    captured = capsys.readouterr()
    assert rc != 0
    assert captured.out == ""
    assert expected in _one_line_error(captured.err)
    assert not out_dir.exists() or list(out_dir.iterdir()) == []
    if case in CSV_CASES_BY_SUBPROCESS:
        done = run_arcgen(args, workspace.env, tmp_path)
        assert done.returncode != 0
        assert expected in _one_line_error(done.stderr)
        assert not out_dir.exists() or list(out_dir.iterdir()) == []


def test_eval_of_a_folder_that_is_not_a_build_is_one_line_and_no_output(workspace: Workspace,
                                                                        tmp_path: Path) -> None:
    write_csv(tmp_path / "in.csv", INPUT_COLUMNS, operating_rows(workspace.builds["paper_model"].model, 2, 1))
    done = run_arcgen(["eval", tmp_path, "--backend", "c", "--input", tmp_path / "in.csv",
                       "--output", tmp_path / "out.csv"], workspace.env, tmp_path)
    assert done.returncode != 0
    assert "not an arcgen build" in _one_line_error(done.stderr)
    assert not (tmp_path / "out.csv").exists()


def test_eval_of_a_missing_input_file_is_one_line_and_no_output(workspace: Workspace, tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["eval", str(workspace.builds["paper_model"].build_dir), "--input", str(tmp_path / "nope.csv"),
               "--output", str(tmp_path / "out.csv")])
    assert rc != 0
    assert "nope.csv: cannot read" in _one_line_error(capsys.readouterr().err)
    assert not (tmp_path / "out.csv").exists()


# --- streaming and atomic output ----------------------------------------------------------------


class Recorder:
    """Wraps arcgen.runtime.load: records the rows of every step_batch call, and can run a callback
    (with the call's number) before a call."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, before: Any = None) -> None:
        import arcgen.runtime

        self.sizes: list[int] = []
        real_load = arcgen.runtime.load

        def load(*args: Any, **kwargs: Any) -> Any:
            step = real_load(*args, **kwargs)
            real_batch = step.step_batch

            def step_batch(*arrays: Any, **named: Any) -> Any:
                self.sizes.append(len(arrays[0] if arrays else named["ref"]))
                if before is not None:
                    before(len(self.sizes))
                return real_batch(*arrays, **named)

            step.step_batch = step_batch
            return step

        monkeypatch.setattr(arcgen.runtime, "load", load)


def test_eval_streams_the_rows_in_chunks_and_writes_each_chunk_before_reading_the_next(
        workspace: Workspace, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    built = workspace.builds["paper_model"]
    inputs = operating_rows(built.model, 40, seed=21)  # 48 rows
    write_csv(tmp_path / "in.csv", INPUT_COLUMNS, inputs)
    args = ["eval", str(built.build_dir), "--input", str(tmp_path / "in.csv")]
    assert main([*args, "--output", str(tmp_path / "whole.csv")]) == 0

    import arcgen.cli.eval

    monkeypatch.setattr(arcgen.cli.eval, "CHUNK_ROWS", 10)
    out = tmp_path / "chunked" / "out.csv"
    written: list[int] = []

    def before(call: int) -> None:  # the temp file beside the output already holds the earlier chunks
        temps = [p for p in out.parent.iterdir() if p.name != out.name]
        assert len(temps) == 1 and not out.exists()
        written.append(temps[0].read_text().count("\n"))

    recorder = Recorder(monkeypatch, before)
    assert main([*args, "--output", str(out)]) == 0
    assert recorder.sizes == [10, 10, 10, 10, 8]  # memory bounded by the chunk, not by the file
    assert written == [1, 11, 21, 31, 41]  # header, then 10 rows more per chunk
    assert out.read_bytes() == (tmp_path / "whole.csv").read_bytes()
    assert sorted(p.name for p in out.parent.iterdir()) == ["out.csv"]


def test_carry_theta_carries_the_estimate_across_chunks(workspace: Workspace, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    built = workspace.builds["theorem_model"]
    write_csv(tmp_path / "log.csv", (*REF_COLUMNS, *Y_COLUMNS), logged_run(built.model, 25))
    args = ["eval", str(built.build_dir), "--input", str(tmp_path / "log.csv"), "--carry-theta"]
    assert main([*args, "--output", str(tmp_path / "whole.csv")]) == 0
    import arcgen.cli.eval

    monkeypatch.setattr(arcgen.cli.eval, "CHUNK_ROWS", 4)
    assert main([*args, "--output", str(tmp_path / "chunked.csv")]) == 0
    assert (tmp_path / "chunked.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()


def test_eval_never_writes_through_a_link_planted_at_a_temp_or_output_name(workspace: Workspace,
                                                                          tmp_path: Path) -> None:
    built = workspace.builds["paper_model"]
    write_csv(tmp_path / "in.csv", INPUT_COLUMNS, operating_rows(built.model, 3, seed=2))
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    results = tmp_path / "results"
    results.mkdir()
    for name in (".out.csv.tmp", "out.csv.tmp", ".out.csv"):  # names a fixed-name scheme would use
        (results / name).symlink_to(victim)
    (results / "out.csv").symlink_to(victim)
    assert main(["eval", str(built.build_dir), "--input", str(tmp_path / "in.csv"),
                 "--output", str(results / "out.csv")]) == 0
    assert victim.read_text() == "precious\n"
    out = results / "out.csv"
    assert not out.is_symlink() and out.read_text().startswith(",".join(INPUT_COLUMNS))
    assert sorted(p.name for p in results.iterdir()) == [".out.csv", ".out.csv.tmp", "out.csv", "out.csv.tmp"]
    assert oct((results / "out.csv").stat().st_mode & 0o777) == oct(0o666 & ~current_umask())


def current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_two_evals_to_one_output_never_mix_rows(workspace: Workspace, tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """A second eval to the same output runs to completion while the first is between two chunks:
    each writes its own temp file, so the output is the whole of one run, never a mix."""
    built = workspace.builds["paper_model"]
    write_csv(tmp_path / "a.csv", INPUT_COLUMNS, operating_rows(built.model, 22, seed=4))
    write_csv(tmp_path / "b.csv", INPUT_COLUMNS, operating_rows(built.model, 22, seed=5))
    out = tmp_path / "shared" / "out.csv"
    for name in ("a", "b"):
        assert main(["eval", str(built.build_dir), "--input", str(tmp_path / f"{name}.csv"),
                     "--output", str(tmp_path / f"{name}-alone.csv")]) == 0
    import arcgen.cli.eval

    monkeypatch.setattr(arcgen.cli.eval, "CHUNK_ROWS", 10)
    second: list[int] = []

    def before(call: int) -> None:
        if call == 2:  # the first eval has written one chunk of a; b runs whole now
            monkeypatch.setattr(arcgen.cli.eval, "CHUNK_ROWS", 1000)
            second.append(main(["eval", str(built.build_dir), "--input", str(tmp_path / "b.csv"),
                                "--output", str(out)]))
            assert out.read_bytes() == (tmp_path / "b-alone.csv").read_bytes()

    Recorder(monkeypatch, before)
    assert main(["eval", str(built.build_dir), "--input", str(tmp_path / "a.csv"), "--output", str(out)]) == 0
    assert second == [0]
    assert out.read_bytes() == (tmp_path / "a-alone.csv").read_bytes()
    assert sorted(p.name for p in out.parent.iterdir()) == ["out.csv"]


def test_a_bad_row_after_the_first_chunk_leaves_the_old_output_and_no_temp_file(
        workspace: Workspace, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    built = workspace.builds["paper_model"]
    rows = [[_text(v) for v in row] for row in operating_rows(built.model, 30, seed=8)]
    rows[25][4] = "1e999"
    with (tmp_path / "in.csv").open("w", newline="") as handle:
        csv.writer(handle, lineterminator="\n").writerows([list(INPUT_COLUMNS), *rows])
    out = tmp_path / "out.csv"
    out.write_text("an earlier result\n")
    import arcgen.cli.eval

    monkeypatch.setattr(arcgen.cli.eval, "CHUNK_ROWS", 10)
    recorder = Recorder(monkeypatch)
    assert main(["eval", str(built.build_dir), "--input", str(tmp_path / "in.csv"), "--output", str(out)]) != 0
    assert recorder.sizes == [10, 10]  # two chunks computed and written to the temp file before the bad row
    assert "in.csv:27: column x1: '1e999' is beyond the range of a double" in _one_line_error(capsys.readouterr().err)
    assert out.read_text() == "an earlier result\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv", "out.csv"]


def test_a_cell_holding_the_row_separator_is_one_line_not_a_traceback(tmp_path, capsys) -> None:
    """The row check joins the cells with a character no valid cell holds; a cell that holds it
    must not pass that check as two numbers."""
    from pathlib import Path

    from arcgen.cli import main

    build = Path(__file__).resolve().parents[2] / "generated" / "swing_arm"
    source = tmp_path / "in.csv"
    source.write_text("x1d,dx1d,ddx1d,dddx1d,x1,x2,P1,P2,theta1,theta2,theta3,theta4,theta5,theta6\n"
                      "0,0,0,0,0\x1f1,0,1e6,1e6,2.5,0,0.6,0,0,0\n")
    assert main(["eval", str(build), "--input", str(source), "--output", str(tmp_path / "out.csv")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "column x1" in err and "is not a number" in err
    assert not (tmp_path / "out.csv").exists()
