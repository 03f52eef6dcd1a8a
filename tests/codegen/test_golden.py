"""generated/ is exactly what arcgen writes for examples/, under any PYTHONHASHSEED: for each model
the double build (generated/<name>/), the float build (generated/float/<name>/) and the simulated
plant (generated/<name>_plant/).

Run `pytest tests/codegen/test_golden.py --update-golden` to rewrite generated/ on purpose.
"""

from __future__ import annotations

import difflib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MODELS = sorted((ROOT / "examples").glob("*.yaml"))
HASH_SEEDS = ("0", "4242")


def commands(model: Path, out: Path) -> list[list[str]]:
    """The arcgen commands whose output generated/ holds for one model (as `make build` runs them)."""
    return [["build", str(model), "--out", str(out)],
            ["build", str(model), "--out", str(out / "float"), "--precision", "float"],
            ["plant", str(model), "--out", str(out)]]


def fresh_build(out: Path, seed: str) -> None:
    """Every command of every model in one interpreter started with the hash seed `seed`."""
    env = {**os.environ, "PYTHONHASHSEED": seed}
    script = ("import json, sys\nfrom arcgen.cli import main\n"
              "sys.exit(max(main(command) for command in json.loads(sys.argv[1])))")
    every = [command for model in MODELS for command in commands(model, out)]
    subprocess.run([sys.executable, "-c", script, json.dumps(every)], check=True, env=env,
                   capture_output=True, text=True)


def tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def describe_difference(expected: dict[str, bytes], actual: dict[str, bytes]) -> str:
    lines = []
    for name in sorted(set(expected) | set(actual)):
        if name not in actual:
            lines.append(f"{name}: in generated/ but no longer built")
        elif name not in expected:
            lines.append(f"{name}: built but not in generated/")
        elif expected[name] != actual[name]:
            diff = difflib.unified_diff(expected[name].decode().splitlines(), actual[name].decode().splitlines(),
                                        f"generated/{name}", f"fresh/{name}", lineterm="", n=1)
            lines.extend(list(diff)[:40])
    return "\n".join(lines)


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, bytes]]:
    builds = {}
    for seed in HASH_SEEDS:
        out = tmp_path_factory.mktemp(f"seed{seed}")
        fresh_build(out, seed)
        builds[seed] = tree(out)
    return builds


def test_examples_exist() -> None:
    assert MODELS, "examples/ holds no model file"


def test_build_is_identical_under_different_hash_seeds(fresh) -> None:
    first, second = (fresh[s] for s in HASH_SEEDS)
    assert first == second, describe_difference(first, second)


def test_generated_folder_is_what_arcgen_build_writes(fresh, request: pytest.FixtureRequest) -> None:
    built = fresh[HASH_SEEDS[0]]
    committed = tree(ROOT / "generated")
    if request.config.getoption("--update-golden") and built != committed:
        shutil.rmtree(ROOT / "generated")
        for name, data in built.items():
            (ROOT / "generated" / name).parent.mkdir(parents=True, exist_ok=True)
            (ROOT / "generated" / name).write_bytes(data)
        pytest.skip("generated/ rewritten (--update-golden)")
    assert built == committed, "generated/ is stale; run pytest --update-golden:\n" + describe_difference(committed, built)
