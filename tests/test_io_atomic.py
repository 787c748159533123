"""All or nothing: a failed command leaves no output and no temporary file behind."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import DATA
from torsionkit.cli import main
from torsionkit.io import Transaction, atomic_output
from torsionkit.io.atomic import remove_stale_temporaries


@pytest.fixture
def work(tmp_path, monkeypatch):
    shutil.copy(DATA / "dipeptide.pdb", tmp_path / "in.pdb")
    shutil.copy(DATA / "protein.pdb", tmp_path / "top.pdb")
    shutil.copy(DATA / "protein.xtc", tmp_path / "in.xtc")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def names(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


INPUTS = ["in.pdb", "in.xtc", "top.pdb"]


def test_scan_writes_no_output_when_another_fails(work, capsys, monkeypatch):
    from torsionkit.scan.result import ScanResult

    def fail(self, tmp):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ScanResult, "_write_csv", fail)
    argv = ["scan", "in.pdb", "--named", "phi:2", "--spacing", "90", "-o", "s.dcd"]
    assert main([*argv, "--csv", "s.csv", "--json", "s.json"]) == 2
    assert "No space left" in error_line(capsys)
    assert names(work) == INPUTS


def test_dihedrals_writes_no_table_when_the_plot_fails(work, capsys, monkeypatch):
    pytest.importorskip("matplotlib")
    import torsionkit.dihedrals as dihedrals

    def fail(table, path):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(dihedrals, "plot_dihedrals", fail)
    argv = ["dihedrals", "in.xtc", "--top", "top.pdb", "--named", "phi", "--frames", "0:3"]
    assert main([*argv, "-o", "t.csv", "--plot", "t.png"]) == 2
    assert "Read-only" in error_line(capsys)
    assert names(work) == INPUTS


def test_dihedrals_opens_the_input_before_creating_any_output(work, capsys, monkeypatch):
    created = []
    original = Transaction.add

    def spy(self, path, name="output"):
        created.append(path)
        return original(self, path, name)

    monkeypatch.setattr(Transaction, "add", spy)
    shutil.copy(DATA / "malformed.pdb", work / "bad.pdb")
    assert main(["dihedrals", "bad.pdb", "--named", "phi", "-o", "t.csv"]) == 2
    assert "line 179" in error_line(capsys)
    assert created == []
    assert names(work) == sorted([*INPUTS, "bad.pdb"])


def test_sample_to_an_existing_folder_is_refused_before_the_run(work, capsys):
    (work / "adir.dcd").mkdir()
    assert main(["sample", "in.pdb", "-o", "adir.dcd", "--steps", "10", "--no-progress"]) == 2
    assert "is a directory" in error_line(capsys)
    assert names(work) == sorted([*INPUTS, "adir.dcd"])
    assert list((work / "adir.dcd").iterdir()) == []


def test_prep_to_a_restart_file_of_many_frames_leaves_nothing(work, capsys):
    assert main(["prep", "in.xtc", "--top", "top.pdb", "-o", "x.rst7", "--frames", "0:3"]) == 2
    assert "holds one frame" in error_line(capsys)
    assert names(work) == INPUTS


def test_transaction_renames_all_or_removes_all(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.dcd"
    with pytest.raises(RuntimeError), Transaction() as out:
        out.add(a).write_text("a")
        out.add(b).write_text("b")
        raise RuntimeError("work failed")
    assert names(tmp_path) == []
    with Transaction() as out:
        out.add(a).write_text("a")
        tmp = out.add(b)
        tmp.write_text("b")
        (tmp.parent / (tmp.name + ".01")).write_text("extra file a writer added")
        assert not a.exists()
    assert names(tmp_path) == ["a.csv", "b.dcd"]
    with pytest.raises(KeyboardInterrupt), atomic_output(a) as tmp:
        tmp.write_text("new")
        raise KeyboardInterrupt
    assert a.read_text() == "a" and names(tmp_path) == ["a.csv", "b.dcd"]


def test_unwritable_folder_fails_before_the_work(tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    if os.geteuid() == 0:
        # Root writes into read-only folders: the folder refuses as a read-only mount would.
        def refusing_open(path, *args, **kwargs):
            if Path(path).parent == ro:
                raise PermissionError(13, "Permission denied", str(path))
            return open(path, *args, **kwargs)

        monkeypatch.setattr("torsionkit.io.atomic.open", refusing_open, raising=False)
    try:
        with pytest.raises(PermissionError):
            Transaction().add(ro / "s.csv")
    finally:
        ro.chmod(0o700)


def test_stale_temporaries_of_a_killed_run_are_removed(work, capsys):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = work / f".out.dcd.tktmp-{dead.pid}-0badc0de.dcd"
    stale.write_text("left by a run killed with SIGKILL")
    extra = work / (stale.name + ".01")
    extra.write_text("and a file its writer added")
    alive = work / f".out.dcd.tktmp-{os.getppid()}-00000000.dcd"
    alive.write_text("a run still going")
    other = work / ".other.dcd.tktmp-1-00000000.dcd"
    other.write_text("another target's")
    assert main(["prep", "in.xtc", "--top", "top.pdb", "-o", "out.dcd", "--frames", "0:2"]) == 0
    assert not stale.exists() and not extra.exists()
    assert alive.exists() and other.exists()
    assert remove_stale_temporaries(work / "out.dcd") == []


def _failing_rename(monkeypatch, at: int):
    """os.replace in the commit fails at call number `at` (1-based), as on a full disk."""
    import torsionkit.io.atomic as atomic

    real, calls = os.replace, []

    def replace(src, dst):
        calls.append(str(dst))
        if len(calls) == at and ".tktmp-" in str(src) and "-old" not in str(src):
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    return calls


@pytest.mark.parametrize("existing", [False, True])
def test_a_rename_failing_in_the_commit_undoes_the_ones_before(tmp_path, monkeypatch, existing):
    a, b, c = tmp_path / "a.csv", tmp_path / "b.dcd", tmp_path / "c.json"
    if existing:
        for path in (a, b, c):
            path.write_text(f"old {path.name}")
    before = {p.name: p.read_text() for p in tmp_path.iterdir()}
    _failing_rename(monkeypatch, at=3)  # a and b are renamed, c fails
    with pytest.raises(OSError, match="No space left"), Transaction() as out:
        for path in (a, b, c):
            out.add(path).write_text(f"new {path.name}")
    # all as before: old contents back, no new file, no temporary or kept link
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == before


def test_ctrl_c_during_the_commit_waits_until_every_output_is_renamed(tmp_path, monkeypatch):
    import signal

    import torsionkit.io.atomic as atomic

    real = os.replace

    def replace(src, dst):
        os.kill(os.getpid(), signal.SIGINT)  # lands between the renames of the group
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    with pytest.raises(KeyboardInterrupt), Transaction() as out:
        for name in ("a.csv", "b.dcd"):
            out.add(tmp_path / name).write_text(name)
    assert names(tmp_path) == ["a.csv", "b.dcd"]


def test_one_transaction_refuses_two_outputs_to_one_file(tmp_path):
    # the sampler's trajectory and log share one transaction: one file for both would mix them
    (tmp_path / "sub").mkdir()
    same = r"log .* is the same file as output"
    with pytest.raises(ValueError, match=same), Transaction() as out:
        out.add(tmp_path / "s.dcd", "output")
        out.add(tmp_path / "sub" / ".." / "s.dcd", "log")
    assert names(tmp_path) == ["sub"]
