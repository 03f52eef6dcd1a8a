"""A build replaces only an earlier arcgen build, and the swap is atomic for readers and writers.

`arcgen build` and `arcgen plant` write `OUT/<name>/` through `write_folder`: whatever is at that
path and is not an arcgen build folder (a manifest with the build marker, holding only files its
manifest lists) is refused with one line, a non-zero exit and nothing changed. Two writers of the
same build never fail nor leave a `.name.*` folder, and a reader polling the build during rebuilds
always finds a complete manifest (Linux: renameat2(RENAME_EXCHANGE)).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import threading
from pathlib import Path

import pytest

from arcgen.codegen.files import BUILD_FORMAT, BUILD_MARKER, MANIFEST, BuildFolderError, write_folder
from arcgen.cli import main

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "swing_arm.yaml"


def build_files(name: str, text: str) -> dict[str, str]:
    """A small build as write_folder receives it: one file and its manifest."""
    files = {f"{name}.c": text}
    files[MANIFEST] = json.dumps({BUILD_MARKER: BUILD_FORMAT, "name": name,
                                  "files": {f: hashlib.sha256(t.encode()).hexdigest() for f, t in files.items()}})
    return files


def snapshot(folder: Path) -> dict[str, bytes | str]:
    """Every path under `folder` with its bytes (files) or link target (links)."""
    out: dict[str, bytes | str] = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        if path.is_symlink():
            out[rel] = "-> " + os.readlink(path)
        elif path.is_file():
            out[rel] = path.read_bytes()
        else:
            out[rel] = "dir"
    return out


def refused(capsys: pytest.CaptureFixture[str], argv: list[str], out: Path) -> str:
    """Run the command line, require a non-zero exit, one line on stderr and `out` unchanged."""
    before = snapshot(out)
    code = main(argv)
    err = capsys.readouterr().err
    assert code != 0
    assert err.count("\n") == 1 and err.startswith("arcgen: "), err
    assert snapshot(out) == before
    return err


def test_a_build_never_deletes_a_folder_that_is_not_an_earlier_build(tmp_path: Path, capsys) -> None:
    thesis = tmp_path / "swing_arm" / "src" / "thesis.tex"
    thesis.parent.mkdir(parents=True)
    thesis.write_text("x\n")
    err = refused(capsys, ["build", str(MODEL), "--out", str(tmp_path)], tmp_path)
    assert "not an earlier arcgen build" in err and "no manifest.json" in err
    assert thesis.read_text() == "x\n"


@pytest.mark.parametrize("what", ["file", "symlink", "stray file", "foreign manifest", "edited legacy build"])
def test_a_build_refuses_anything_else_at_its_path(tmp_path: Path, capsys, what: str) -> None:
    out = tmp_path / "out"
    out.mkdir()
    target = out / "swing_arm"
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep.txt").write_text("mine\n")
    if what == "file":
        target.write_text("a regular file\n")
    elif what == "symlink":
        target.symlink_to(victim, target_is_directory=True)
    else:
        write_folder(target, build_files("swing_arm", "int x;\n"))
        if what == "stray file":
            (target / "notes.txt").write_text("mine\n")
        else:
            manifest = json.loads((target / MANIFEST).read_text())
            del manifest[BUILD_MARKER]
            if what == "foreign manifest":
                manifest["name"] = "something_else"
            else:
                (target / "swing_arm.c").write_text("edited\n")
            (target / MANIFEST).write_text(json.dumps(manifest))
    refused(capsys, ["build", str(MODEL), "--out", str(out)], out)
    assert snapshot(victim) == {"keep.txt": b"mine\n"}


def test_the_plant_command_shares_the_refusal(tmp_path: Path, capsys) -> None:
    keep = tmp_path / "swing_arm_plant" / "keep.txt"
    keep.parent.mkdir()
    keep.write_text("mine\n")
    refused(capsys, ["plant", str(MODEL), "--out", str(tmp_path)], tmp_path)


def test_an_earlier_build_is_replaced_also_one_written_before_the_marker(tmp_path: Path) -> None:
    target = tmp_path / "m"
    write_folder(target, build_files("m", "int a;\n"))
    write_folder(target, build_files("m", "int b;\n"))
    assert (target / "m.c").read_text() == "int b;\n"
    legacy = build_files("m", "int c;\n")
    manifest = json.loads(legacy[MANIFEST])
    del manifest[BUILD_MARKER]
    legacy[MANIFEST] = json.dumps(manifest)  # unmodified files of an older arcgen: still a build
    write_folder(target, legacy)
    write_folder(target, build_files("m", "int d;\n"))
    assert (target / "m.c").read_text() == "int d;\n"
    assert sorted(os.listdir(tmp_path)) == ["m"]


def test_a_refused_write_raises_before_writing_anything(tmp_path: Path) -> None:
    (tmp_path / "m").write_text("data\n")
    with pytest.raises(BuildFolderError, match="not an earlier arcgen build"):
        write_folder(tmp_path / "m", build_files("m", "int a;\n"))
    assert sorted(os.listdir(tmp_path)) == ["m"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the atomic exchange is renameat2, Linux only")
def test_a_reader_always_sees_a_build_while_two_writers_replace_it(tmp_path: Path) -> None:
    target = tmp_path / "m"
    write_folder(target, build_files("m", "int v0;\n"))
    rounds = 150
    errors: list[BaseException] = []
    misses: list[str] = []
    done = threading.Event()

    def writer(tag: str) -> None:
        try:
            for i in range(rounds):
                write_folder(target, build_files("m", f"int {tag}{i};\n"))
        except BaseException as exc:  # noqa: BLE001 - reported by the assert below
            errors.append(exc)

    def reader() -> None:
        while not done.is_set():
            try:
                data = json.loads((target / MANIFEST).read_bytes())
                assert data["name"] == "m"
            except (OSError, ValueError, AssertionError) as exc:
                misses.append(repr(exc))

    threads = [threading.Thread(target=writer, args=(t,)) for t in ("a", "b")]
    poll = threading.Thread(target=reader)
    poll.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    done.set()
    poll.join()
    assert errors == []
    assert misses == []
    assert sorted(os.listdir(tmp_path)) == ["m"]  # no .m.* staging or .m.old.* folder left
    assert (target / "m.c").read_text() in ("int a149;\n", "int b149;\n")
