"""The loader trusts nothing: a private compile cache, libraries verified before dlopen, builds
verified against their manifest.

Each test loads a copy of the committed swing-arm build with its own cache folder. The cache
folder is created 0700 whatever the umask; a cache folder or entry that is a symbolic link, another
user's or writable by others is refused; a library planted over a cache entry never runs (its bytes
do not match the stored sha256, so it is compiled again); an empty or corrupt entry is compiled
again. At load, every file a backend uses must match the manifest's sha256, the manifest's
precision must be the C header's real type, its name a C identifier, and a missing key is one line.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
from pathlib import Path

import numpy as np
import pytest

import arcgen
from arcgen.cli import main
from arcgen.runtime import RuntimeBackendError

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "generated" / "swing_arm"
REF, Y = (0.05, 0.0, 0.0, 0.0), (0.0, 0.0, 3.0e6, 4.0e6)

PLANTED = r"""
#include <stdio.h>
__attribute__((constructor)) static void planted(void)
{
    FILE *f = fopen("%(marker)s", "w");
    if (f) { fputs("ran\n", f); fclose(f); }
}
int swing_arm_step(double *s, const double *r, const double *y, double *xv, double *d)
{ (void)s; (void)r; (void)y; (void)d; *xv = 1e6; return 0; }
int swing_arm_batch(int n, const double *r, const double *y, double *t, double *o, int *st)
{ int i; (void)r; (void)y; (void)t; for (i = 0; i < n; ++i) { o[7 * i] = 1e6; st[i] = 0; } return n; }
"""


@pytest.fixture()
def build_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the committed build, and a fresh cache folder for this test only."""
    monkeypatch.setenv("ARCGEN_CACHE_DIR", str(tmp_path / "cache" / "arcgen"))
    return Path(shutil.copytree(BUILD, tmp_path / "swing_arm"))


def cache(tmp_path: Path) -> Path:
    return tmp_path / "cache" / "arcgen"


def refused(build: Path, backend: str, match: str) -> str:
    with pytest.raises(RuntimeBackendError, match=match) as info:
        arcgen.load(build, backend=backend)
    message = str(info.value)
    assert "\n" not in message
    return message


def expected_xv(build: Path) -> float:
    return arcgen.load(build, backend="python").step(REF, Y, np.array([2.0, 0.0, 0.6, 0, 0, 0])).xv


def test_the_cache_folder_and_its_entries_are_private_under_any_umask(build_copy: Path, tmp_path: Path) -> None:
    old = os.umask(0)
    try:
        step = arcgen.load(build_copy, backend="c")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.lstat(cache(tmp_path)).st_mode) == 0o700
    entries = sorted(cache(tmp_path).iterdir())
    assert [p.suffix for p in entries] == [".sha256", ".so"]
    assert step.library_path in entries
    for entry in entries:
        assert stat.S_IMODE(entry.stat().st_mode) & 0o077 == 0, entry


def test_a_cache_folder_writable_by_others_or_owned_by_another_user_is_refused(
        build_copy: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cache(tmp_path).mkdir(parents=True)
    os.chmod(cache(tmp_path), 0o777)
    refused(build_copy, "c", "group- or world-writable")
    os.chmod(cache(tmp_path), 0o700)
    uid = os.geteuid()
    monkeypatch.setattr(os, "geteuid", lambda: uid + 1)
    refused(build_copy, "c", "owned by another user")


def test_a_symlink_at_the_cache_folder_or_an_entry_is_refused(build_copy: Path, tmp_path: Path) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir(mode=0o700)
    cache(tmp_path).parent.mkdir()
    cache(tmp_path).symlink_to(elsewhere, target_is_directory=True)
    refused(build_copy, "c", "symbolic link")
    assert list(elsewhere.iterdir()) == []
    cache(tmp_path).unlink()
    library = arcgen.load(build_copy, backend="c").library_path
    os.replace(library, elsewhere / "lib.so")
    library.symlink_to(elsewhere / "lib.so")
    refused(build_copy, "c", "symbolic link")


def test_a_library_planted_over_the_cache_entry_never_runs(build_copy: Path, tmp_path: Path) -> None:
    library = arcgen.load(build_copy, backend="c").library_path
    marker = tmp_path / "constructor-ran"
    source = tmp_path / "planted.c"
    source.write_text(PLANTED % {"marker": marker})
    subprocess.run(["cc", "-shared", "-fPIC", "-o", str(tmp_path / "planted.so"), str(source)], check=True)
    os.replace(tmp_path / "planted.so", library)  # the key is predictable: same name, same place
    theta = np.array([2.0, 0.0, 0.6, 0, 0, 0])
    step = arcgen.load(build_copy, backend="c")
    assert not marker.exists()
    assert step.step(REF, Y, theta).xv == expected_xv(build_copy)
    assert step.step_batch([REF], [Y], [theta]).xv[0] == expected_xv(build_copy)


@pytest.mark.parametrize("damage", ["empty library", "truncated library", "corrupt digest", "no digest"])
def test_an_empty_or_corrupt_cache_entry_is_compiled_again(build_copy: Path, damage: str) -> None:
    library = arcgen.load(build_copy, backend="c").library_path
    digest = library.with_suffix(".sha256")
    damaged = library.with_name("damaged")  # a new file: the loaded library's pages stay intact
    if damage == "empty library":
        damaged.write_bytes(b"")
        os.replace(damaged, library)
    elif damage == "truncated library":
        damaged.write_bytes(library.read_bytes()[:1000])
        os.replace(damaged, library)
    elif damage == "corrupt digest":
        digest.write_text("0" * 64 + "\n")
    else:
        digest.unlink()
    step = arcgen.load(build_copy, backend="c")
    theta = np.array([2.0, 0.0, 0.6, 0, 0, 0])
    assert step.step(REF, Y, theta).xv == expected_xv(build_copy)
    assert library.stat().st_size > 1000 and digest.exists()


@pytest.mark.parametrize(("file", "backend"), [("swing_arm.py", "python"), ("swing_arm.c", "c"),
                                               ("swing_arm.h", "c")])
def test_a_build_file_edited_after_the_build_is_refused(build_copy: Path, file: str, backend: str) -> None:
    path = build_copy / file
    path.write_text(path.read_text().replace("10.0", "1e9", 1))
    message = refused(build_copy, backend, "does not match the sha256")
    assert file in message


def edit_manifest(build: Path, **changes: object) -> None:
    path = build / "manifest.json"
    data = json.loads(path.read_text())
    for key, value in changes.items():
        if value is None:
            del data[key]
        else:
            data[key] = value
    path.write_text(json.dumps(data))


def test_a_manifest_claiming_float_over_a_double_build_is_refused(build_copy: Path) -> None:
    edit_manifest(build_copy, precision="float")
    refused(build_copy, "c", "precision: 'float' but swing_arm.h declares double")


@pytest.mark.parametrize("name", ["../../x", "swing_arm/../swing_arm", "", "Swing", "a b", 7])
def test_a_manifest_name_that_is_not_a_c_identifier_is_refused(build_copy: Path, name: object) -> None:
    edit_manifest(build_copy, name=name)
    for backend in ("python", "c"):
        refused(build_copy, backend, "name: ")


@pytest.mark.parametrize("key", ["state", "name", "files", "backends", "precision", "inputs", "outputs", "constants",
                                 "status_bits"])
def test_a_manifest_missing_a_key_is_one_line_naming_it(build_copy: Path, key: str, capsys, tmp_path: Path) -> None:
    edit_manifest(build_copy, **{key: None})
    for backend in ("python", "c"):
        assert f"manifest.json: {key}: missing" in refused(build_copy, backend, "missing")
    table = tmp_path / "in.csv"
    table.write_text("x1d,dx1d,ddx1d,dddx1d,x1,x2,P1,P2\n0,0,0,0,0,0,3e6,4e6\n")
    code = main(["eval", str(build_copy), "--carry-theta", "--input", str(table), "--output", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert code != 0 and err.count("\n") == 1 and f"{key}: missing" in err
    assert not (tmp_path / "o.csv").exists()
