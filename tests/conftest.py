"""Shared fixtures: builds of the test configurations, compiled once per session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from support import CONFIGS, to_yaml

import arcgen
from arcgen.build import build
from arcgen.model import load_model

ROOT = Path(__file__).resolve().parents[1]


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--update-golden", action="store_true",
                     help="rewrite generated/ from examples/ instead of failing on a difference")


@pytest.fixture(scope="session", autouse=True)
def _private_compile_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Compiled libraries go to a fresh cache, so every run compiles what it tests."""
    os.environ["ARCGEN_CACHE_DIR"] = str(tmp_path_factory.mktemp("arcgen-cache"))


@pytest.fixture(scope="session")
def builds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every configuration of support.CONFIGS built from a model file with units, by name."""
    out = tmp_path_factory.mktemp("builds")
    paths = {}
    for name, make in CONFIGS.items():
        model_file = out / f"{name}.yaml"
        model_file.write_text(to_yaml(make(), units=True))
        paths[name] = build(load_model(model_file), out).path
    return paths


@pytest.fixture(scope="session")
def steps(builds: dict[str, Path]):
    """(config name, backend) -> loaded step function."""
    cache = {}

    def get(name: str, backend: str) -> arcgen.StepFunction:
        if (name, backend) not in cache:
            cache[name, backend] = arcgen.load(builds[name], backend=backend)
        return cache[name, backend]

    return get
