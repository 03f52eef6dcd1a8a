"""The runtime against an attacker: edited manifests, planted FIFOs, huge integers, odd CSV cells.

- The manifest is the one build file without a hash: every size and every value the runtime takes
  from a build comes from what was verified (the hashed IR, and the hashed code, which must have
  been written for the IR's sizes), and a manifest that disagrees with them is refused in one line.
  Its informational keys are left alone.
- The two backends of a float build agree on the status bits, on non-finite inputs and on overflow.
- A FIFO planted at a path the runtime opens (a cache entry, a build file) is refused, not waited on.
- An integer beyond the range of a double is the one-line ValueError naming the argument.
- `arcgen eval --carry-theta` checks the theta columns it does not use as it checks the others.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import arcgen
from arcgen.cli import main
from arcgen.runtime import RuntimeBackendError

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "generated" / "swing_arm"
FLOAT_BUILD = ROOT / "generated" / "float" / "swing_arm"
REF, Y = (0.05, 0.0, 0.0, 0.0), (0.0, 0.0, 3.0e6, 4.0e6)
THETA = (2.0, 0.0, 0.6, 0.0, 0.0, 0.0)
BACKENDS = ("python", "c")


@pytest.fixture()
def build_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the committed build, and a fresh cache folder for this test only."""
    monkeypatch.setenv("ARCGEN_CACHE_DIR", str(tmp_path / "cache" / "arcgen"))
    return Path(shutil.copytree(BUILD, tmp_path / "swing_arm"))


def refused(build: Path, backend: str, match: str) -> str:
    with pytest.raises(RuntimeBackendError, match=match) as info:
        arcgen.load(build, backend=backend)
    message = str(info.value)
    assert "\n" not in message
    return message


def edit_manifest(build: Path, edit) -> None:
    path = build / "manifest.json"
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data, indent=1))


def rehash(build: Path, file: str) -> None:
    """Record the sha256 of an edited build file in the manifest, as an attacker would."""
    digest = hashlib.sha256((build / file).read_bytes()).hexdigest()

    def edit(data: dict) -> None:
        data["files"][file] = digest
        if file.endswith(".ir.json"):
            data["ir_sha256"] = digest

    edit_manifest(build, edit)


def run_cli(*args: object) -> subprocess.CompletedProcess:
    """`arcgen ...` in a child process: a crash there is a return code, not a lost test run."""
    return subprocess.run([sys.executable, "-m", "arcgen.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})


# --- 1. an edited manifest ------------------------------------------------------------------------

SHORTENED = {"y": ["x1"], "theta_hat": ["theta1"]}


def shorten_inputs(data: dict) -> None:
    data["inputs"].update(SHORTENED)
    for key in ("init", "min", "max", "next"):  # consistent with the shortened theta_hat, as an attacker makes it
        data["state"][key] = data["state"][key][:1]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("rows", [4, 200_000])
def test_a_manifest_with_shortened_inputs_is_refused_before_any_step_runs(build_copy: Path, tmp_path: Path,
                                                                          backend: str, rows: int) -> None:
    edit_manifest(build_copy, shorten_inputs)
    table = tmp_path / "in.csv"
    # the columns the edited manifest asks for: ref, x1 and theta1
    line = "0.05,0,0,0,0,2.0\n"
    table.write_text("x1d,dx1d,ddx1d,dddx1d,x1,theta1\n" + line * rows)
    done = run_cli("eval", build_copy, "--backend", backend, "--input", table, "--output", tmp_path / "out.csv")
    assert done.returncode == 1, (done.returncode, done.stderr[-300:])
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("arcgen: "), done.stderr[-300:]
    assert "manifest.json: inputs: does not match swing_arm.ir.json" in done.stderr
    assert not (tmp_path / "out.csv").exists()


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("group", "names"), [("y", ["x1"]), ("theta_hat", ["theta1"]),
                                              ("ref", ["x1d", "dx1d", "ddx1d", "dddx1d", "extra"]),
                                              ("y", ["x1", "x2", "P2", "P1"])])
def test_a_manifest_whose_inputs_are_not_the_irs_is_refused(build_copy: Path, backend: str, group: str,
                                                            names: list[str]) -> None:
    edit_manifest(build_copy, lambda data: data["inputs"].update({group: names}))
    refused(build_copy, backend, "manifest.json: inputs: does not match swing_arm.ir.json")


def swap_outputs(data: dict) -> None:
    outputs = data["outputs"]
    i, j = outputs.index("e1"), outputs.index("z2")
    outputs[i], outputs[j] = outputs[j], outputs[i]


def set_state(key: str, index: int, value: float):
    def edit(data: dict) -> None:
        data["state"][key][index] = value
    return edit


MANIFEST_EDITS = {
    "outputs relabelled": ("outputs", swap_outputs),
    "theta0 moved": ("state", set_state("init", 0, 3.0)),
    "theta bound widened": ("state", set_state("max", 1, 50.0)),
    "next-state names": ("state", lambda d: d["state"]["next"].reverse()),
    "a second state": ("state", lambda d: d.update(states=[d["state"], d["state"]])),
    "sample period": ("constants", lambda d: d["constants"].update(Ts=0.01)),
    "stroke": ("constants", lambda d: d["constants"].update(stroke_max=2.0)),
    "status bits": ("status_bits", lambda d: d["status_bits"].update(XV_SATURATED=64)),
}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", MANIFEST_EDITS)
def test_a_manifest_that_disagrees_with_the_hashed_ir_is_refused(build_copy: Path, backend: str, case: str) -> None:
    key, edit = MANIFEST_EDITS[case]
    edit_manifest(build_copy, edit)
    refused(build_copy, backend, f"manifest.json: {key}: does not match swing_arm.ir.json")


def test_an_ir_edited_to_other_sizes_is_refused_even_with_its_hash_updated(build_copy: Path) -> None:
    """The sizes are the IR's, and the hashed code must have been written for them: an IR (and a
    manifest) edited to a shorter y, consistently and rehashed, meets code of the old sizes."""
    ir_file = build_copy / "swing_arm.ir.json"
    ir = json.loads(ir_file.read_text())
    ir["inputs"][1]["entries"], ir["inputs"][1]["units"] = ["x1"], ["m"]
    ir_file.write_text(json.dumps(ir))
    rehash(build_copy, "swing_arm.ir.json")
    for backend in BACKENDS:
        refused(build_copy, backend, "inputs: does not match swing_arm.ir.json")
    edit_manifest(build_copy, lambda data: data["inputs"].update(y=["x1"]))
    refused(build_copy, "python", "swing_arm.py: its OUTPUTS, state and arguments are not those of swing_arm.ir.json")
    refused(build_copy, "c", "swing_arm.h: does not declare the step on ref.4., y.1., theta_hat.6.")


def test_an_ir_that_is_not_consistent_in_itself_is_refused(build_copy: Path) -> None:
    ir_file = build_copy / "swing_arm.ir.json"
    ir = json.loads(ir_file.read_text())
    ir["inputs"][1]["entries"] = ["x1"]  # four units for one entry
    ir_file.write_text(json.dumps(ir))
    rehash(build_copy, "swing_arm.ir.json")
    edit_manifest(build_copy, lambda data: data["inputs"].update(y=["x1"]))
    for backend in BACKENDS:
        refused(build_copy, backend, "swing_arm.ir.json: not the IR of an arcgen build")


@pytest.mark.parametrize(("file", "old", "new", "says"), [
    ("swing_arm.h", "#define SWING_ARM_N_THETA 6", "#define SWING_ARM_N_THETA 1", "does not declare the step"),
    ("swing_arm.h", "const swing_arm_real y[4],", "const swing_arm_real y[1],", "does not declare the step"),
    ("swing_arm_batch.c", "&y[4 * i]", "&y[1 * i]", "its rows are not"),
])
def test_c_code_rehashed_for_other_sizes_is_refused(build_copy: Path, file: str, old: str, new: str,
                                                    says: str) -> None:
    path = build_copy / file
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    rehash(build_copy, file)
    assert file in refused(build_copy, "c", says)


def test_a_manifest_without_its_ir_is_refused(build_copy: Path) -> None:
    edit_manifest(build_copy, lambda data: data["files"].pop("swing_arm.ir.json"))
    for backend in BACKENDS:
        refused(build_copy, backend, "files: swing_arm.ir.json is not listed")
    shutil.copytree(BUILD, build_copy, dirs_exist_ok=True)
    edit_manifest(build_copy, lambda data: data.update(ir_sha256="0" * 64))
    for backend in BACKENDS:
        refused(build_copy, backend, "ir_sha256: not the sha256 of swing_arm.ir.json")


def test_informational_manifest_keys_are_tolerated_and_never_used(build_copy: Path) -> None:
    expected = {b: arcgen.load(build_copy, backend=b).step_batch([REF], [Y], [THETA]) for b in BACKENDS}

    def add(data: dict) -> None:
        data["loop_check"] = {"margins": {"phase_deg": -1e9}, "inputs": {"y": ["x1"]}, "sizes": [1, 1, 1]}
        data["note"] = "edited by hand"

    edit_manifest(build_copy, add)
    for backend in BACKENDS:
        step = arcgen.load(build_copy, backend=backend)
        assert step.sizes == {"ref": 4, "y": 4, "theta_hat": 6}
        got = step.step_batch([REF], [Y], [THETA])
        assert all(np.array_equal(a, b) for a, b in zip(got, expected[backend]))


# --- 7. a FIFO planted where the runtime opens a file ---------------------------------------------

LOAD_IN_CHILD = """
import sys, arcgen
try:
    arcgen.load(sys.argv[1], backend=sys.argv[2])
except RuntimeError as exc:
    print(exc, file=sys.stderr)
    sys.exit(1)
"""


def load_in_child(build: Path, backend: str) -> subprocess.CompletedProcess:
    """arcgen.load in a child process, so that an open blocking on a FIFO fails this test, not the run."""
    try:
        return subprocess.run([sys.executable, "-c", LOAD_IN_CHILD, str(build), backend], capture_output=True,
                              text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT)})
    except subprocess.TimeoutExpired:
        pytest.fail(f"arcgen.load({backend}) still waits after 60 s")


@pytest.mark.parametrize("entry", ["library", "digest"])
def test_a_fifo_planted_at_a_cache_entry_is_refused_not_waited_on(build_copy: Path, entry: str) -> None:
    library = arcgen.load(build_copy, backend="c").library_path
    path = library if entry == "library" else library.with_suffix(".sha256")
    path.unlink()
    os.mkfifo(path, 0o600)
    done = load_in_child(build_copy, "c")
    assert done.returncode == 1, done.stderr[-300:]
    assert done.stderr.strip() == f"{path}: a cache entry is not a regular file; refusing to use it"


@pytest.mark.parametrize(("file", "backend"), [("manifest.json", "python"), ("manifest.json", "c"),
                                               ("swing_arm.ir.json", "python"), ("swing_arm.py", "python"),
                                               ("swing_arm.h", "c"), ("swing_arm_batch.c", "c")])
def test_a_fifo_planted_at_a_build_file_is_refused_not_waited_on(build_copy: Path, file: str, backend: str) -> None:
    (build_copy / file).unlink()
    os.mkfifo(build_copy / file, 0o600)
    done = load_in_child(build_copy, backend)
    assert done.returncode == 1 and done.stderr.count("\n") == 1, done.stderr[-300:]
    if file == "manifest.json":
        assert "not an arcgen build (no readable manifest.json)" in done.stderr
    else:
        assert done.stderr.strip() == f"{build_copy / file}: cannot read (not a regular file)"


# --- 12. integers no double holds -----------------------------------------------------------------

HUGE = 10**400


@pytest.fixture(scope="module")
def committed() -> dict[str, arcgen.StepFunction]:
    return {b: arcgen.load(BUILD, backend=b) for b in BACKENDS}


@pytest.mark.parametrize(("args", "name", "entry"), [
    (((HUGE, 0, 0, 0), Y, THETA), "ref", 0),
    ((REF, [0.0, -HUGE, 3e6, 4e6], THETA), "y", 1),
    ((REF, Y, (2, 0, 1, 0, 0, 2**1024)), "theta_hat", 5),
])
def test_an_integer_beyond_a_double_in_step_is_one_value_error_naming_the_argument(committed, args, name: str,
                                                                                   entry: int) -> None:
    messages = {}
    for backend, step in committed.items():
        with pytest.raises(ValueError) as info:
            step.step(*args)
        assert type(info.value) is ValueError
        messages[backend] = str(info.value)
    assert messages["python"] == messages["c"]
    message = messages["c"]
    assert "\n" not in message and len(message) < 200
    assert message.startswith(f"step: {name} must be ") and f"entry {entry} (an integer of about" in message
    assert "beyond the range of a double" in message


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_integer_beyond_a_double_in_step_batch_is_one_value_error(committed, backend: str) -> None:
    with pytest.raises(ValueError) as info:
        committed[backend].step_batch([REF, REF], [Y, (0, HUGE, 3e6, 4e6)], [THETA, THETA])
    assert type(info.value) is ValueError
    assert str(info.value) == ("step_batch: y must be real numbers of shape (N, 4), got a value beyond the range "
                               "of a double")


@pytest.mark.parametrize("backend", BACKENDS)
def test_integers_a_double_holds_still_step_like_floats(committed, backend: str) -> None:
    step = committed[backend]
    as_ints = step.step((0, 0, 0, 0), (0, 0, 3_000_000, 4_000_000), (2, 0, 1, 0, 0, 0))
    as_floats = step.step((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 3e6, 4e6), (2.0, 0.0, 1.0, 0.0, 0.0, 0.0))
    assert as_ints.status == as_floats.status and as_ints.xv == as_floats.xv


@pytest.mark.parametrize("where", [("constants", "Ts"), ("state", "init")])
def test_a_manifest_number_beyond_a_double_is_one_line(build_copy: Path, where: tuple[str, str]) -> None:
    key, field = where
    text = (build_copy / "manifest.json").read_text()
    data = json.loads(text)
    data[key][field] = "HUGE" if key == "constants" else ["HUGE"] * 6
    (build_copy / "manifest.json").write_text(json.dumps(data).replace('"HUGE"', str(HUGE)))
    for backend in BACKENDS:
        refused(build_copy, backend, f"{key}.{field}: missing or not")


# --- 13. eval --carry-theta and the theta columns it does not use ---------------------------------

HEADER = "x1d,dx1d,ddx1d,dddx1d,x1,x2,P1,P2,theta1,theta2,theta3,theta4,theta5,theta6\n"


@pytest.mark.parametrize("carry", [True, False])
@pytest.mark.parametrize(("cell", "says"), [("np.float64(5.5)", "is not a number"), ("5.5; rm -rf", "is not a number"),
                                            ("1e999", "is beyond the range of a double"), ("", "is not a number")])
def test_eval_refuses_a_theta_cell_that_is_not_a_number_with_or_without_carry_theta(
        tmp_path: Path, capsys, carry: bool, cell: str, says: str) -> None:
    table = tmp_path / "in.csv"
    table.write_text(HEADER + "0.05,0,0,0,0,0,3e6,4e6,2,0,0.6,0,0,0\n" + f"0.05,0,0,0,0,0,3e6,4e6,2,0,{cell},0,0,0\n")
    out = tmp_path / "out.csv"
    code = main(["eval", str(BUILD), "--input", str(table), "--output", str(out), *(["--carry-theta"] if carry else [])])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"arcgen: {table}:3: column theta3: ") and says in err
    assert not out.exists()


def test_eval_carry_theta_still_copies_numeric_theta_columns_it_does_not_use(tmp_path: Path) -> None:
    table, out = tmp_path / "in.csv", tmp_path / "out.csv"
    table.write_text(HEADER + "0.05,0,0,0,0,0,3e6,4e6,2,0,5.5,0,0,nan\n")
    assert main(["eval", str(BUILD), "--input", str(table), "--output", str(out), "--carry-theta"]) == 0
    header, row = (line.split(",") for line in out.read_text().splitlines())
    assert row[:14] == "0.05,0,0,0,0,0,3e6,4e6,2,0,5.5,0,0,nan".split(",")
    assert int(row[header.index("status")]) & 8 == 0  # theta0 was used, not the 5.5 of the row


# --- 5. the two backends of a float build agree ---------------------------------------------------


@pytest.fixture(scope="module")
def float_steps(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, arcgen.StepFunction]]:
    """Float builds of the paper's model and of the one with friction (its tanh), both backends each."""
    from support import CONFIGS, to_yaml

    from arcgen.hydraulics.pipeline import build
    from arcgen.hydraulics.model import parse_model

    out = tmp_path_factory.mktemp("float")
    steps = {}
    for name in ("paper_model", "friction_leak_model"):
        path = build(parse_model(to_yaml(CONFIGS[name]()), f"{name}.yaml"), out, precision="float").path
        steps[name] = {b: arcgen.load(path, backend=b) for b in BACKENDS}
    return steps


@pytest.mark.parametrize(("y", "status", "xv"), [
    ((0.0, 1e39, 3e6, 4e6), 1, 0.0),     # no float holds x2: a non-finite input, as in C
    ((0.0, 0.0, 1e300, 4e6), 1, 0.0),    # nor P1
    ((0.0, -3e38, 3e6, 4e6), 16, 0.0),   # a float, but 19*x2 overflows inside the law: a numeric fault
    ((0.0, 1e19, 3e6, 4e6), 16, 0.0),    # the estimate's update overflows
    ((0.0, 0.0, 1e30, 4e6), 48, 0.0),    # PRESSURE_RANGE kept through the fault
])
def test_a_float_build_s_backends_agree_where_double_and_float_differ(float_steps, y, status: int, xv: float) -> None:
    steps = float_steps["paper_model"]
    theta = steps["c"].theta0
    results = [steps[b].step(REF, y, theta) for b in BACKENDS]
    results += [steps[b].step_batch([REF], [y], [theta]) for b in BACKENDS]
    assert [int(np.ravel(r.status)[0]) for r in results] == [status] * 4
    assert [float(np.ravel(r.xv)[0]) for r in results] == [xv] * 4
    for r in results:
        assert np.array_equal(np.reshape(r.theta_next, (6,)), np.float32(theta).astype(float))


def hostile_rows(step: arcgen.StepFunction, n: int, seed: int) -> tuple[np.ndarray, ...]:
    """Operating points near the paper's, with a third of the entries replaced by ±10^(-40..40)."""
    rng = np.random.default_rng(seed)

    def extreme(shape: tuple[int, int]) -> np.ndarray:
        return 10.0 ** rng.uniform(-40, 40, shape) * rng.choice([-1.0, 1.0], shape)

    ref = np.tile([0.05, 0.0, 0.0, 0.0], (n, 1)) + rng.normal(0.0, 0.05, (n, 4))
    y = np.tile([0.0, 0.0, 3e6, 4e6], (n, 1)) * (1 + rng.normal(0.0, 0.3, (n, 4)))
    theta = np.tile(step.theta0, (n, 1)) + rng.normal(0.0, 0.5, (n, 6))
    return tuple(np.where(rng.random(a.shape) < 0.3, extreme(a.shape), a) for a in (ref, y, theta))


@pytest.mark.parametrize("name", ["paper_model", "friction_leak_model"])
def test_a_float_build_s_backends_agree_on_every_status_bit_of_hostile_rows(float_steps, name: str) -> None:
    steps = float_steps[name]
    ref, y, theta = hostile_rows(steps["c"], 50_000, seed=11)
    c, py = (steps[b].step_batch(ref, y, theta) for b in BACKENDS)
    differ = np.nonzero(c.status != py.status)[0]
    assert differ.size == 0, [(ref[i], y[i], theta[i], c.status[i], py.status[i]) for i in differ[:3]]
    assert len(set(c.status.tolist())) >= 10 and {1, 16} <= {s & 17 for s in c.status.tolist()}
    ok = (c.status & 17) == 0
    scale = np.maximum(1.0, np.abs(c.xv_raw))
    assert np.all(np.abs(c.xv_raw - py.xv_raw)[ok] <= 1e-4 * scale[ok])
    assert np.all(np.abs(c.theta_next - py.theta_next) <= 1e-5 * np.maximum(1.0, np.abs(c.theta_next)))
    for i in range(300):  # the scalar calls give the rows of the batch calls
        one = [steps[b].step(ref[i], y[i], theta[i]) for b in BACKENDS]
        assert [r.status for r in one] == [c.status[i], py.status[i]]


def test_a_python_module_of_the_other_precision_is_refused(build_copy: Path, float_steps) -> None:
    edit_manifest(build_copy, lambda data: data.update(precision="float"))  # a double module under "float"
    refused(build_copy, "python", "precision: 'float' but swing_arm.py computes in 'double'")
    float_dir = float_steps["paper_model"]["python"].build_dir
    other = Path(shutil.copytree(float_dir, build_copy.parent / "float_copy"))
    edit_manifest(other, lambda data: data.update(precision="double"))
    refused(other, "python", "precision: 'double' but paper.py computes in 'float'")


@pytest.mark.parametrize("file", ["manifest.json", "swing_arm.ir.json"])
def test_json_nested_too_deep_is_one_line(build_copy: Path, file: str) -> None:
    (build_copy / file).write_text("[" * 100_000 + "]" * 100_000)
    if file != "manifest.json":
        rehash(build_copy, file)
    for backend in BACKENDS:
        refused(build_copy, backend, "not an arcgen build" if file == "manifest.json" else "not the IR of an arcgen")


def test_the_compile_cache_keeps_the_most_recently_used_libraries(tmp_path: Path, monkeypatch) -> None:
    """Each compile prunes the libraries beyond KEEP_LIBRARIES, the least recently used first, with
    their sha256 files; a load counts as a use; other files are left alone."""
    from arcgen.runtime import cache as runtime_cache

    monkeypatch.setenv("ARCGEN_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(runtime_cache, "KEEP_LIBRARIES", 2)
    source = "double f{i}(double x);\ndouble f{i}(double x) {{ return x + {i}; }}\n"
    paths = [runtime_cache.load_library(f"keep{i}", {f"keep{i}.c": source.format(i=i)})[1] for i in range(2)]
    for age, path in enumerate(paths):
        os.utime(path, (1e9 + age, 1e9 + age))
    other = paths[0].parent / "notes.txt"
    other.write_text("mine\n")
    os.utime(other, (1.0, 1.0))
    assert runtime_cache.load_library("keep0", {"keep0.c": source.format(i=0)})[1] == paths[0]  # a use
    third = runtime_cache.load_library("keep2", {"keep2.c": source.format(i=2)})[1]
    left = sorted(p.name for p in paths[0].parent.iterdir() if not p.name.startswith("."))
    assert left == sorted([other.name, paths[0].name, paths[0].with_suffix(".sha256").name,
                           third.name, third.with_suffix(".sha256").name]), left
