"""Outputs are checked against inputs and each other by file identity, before any work."""

from __future__ import annotations

import os
import shutil

import pytest

from conftest import DATA
from torsionkit.cli import main
from torsionkit.io import check_outputs, file_identity


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A folder with copies of a structure and a trajectory, as the current directory."""
    shutil.copy(DATA / "dipeptide.pdb", tmp_path / "in.pdb")
    shutil.copy(DATA / "protein.pdb", tmp_path / "top.pdb")
    shutil.copy(DATA / "protein.xtc", tmp_path / "in.xtc")
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path)
    return tmp_path


def snapshot(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


def refused(argv, capsys, folder, *names):
    """Run; expect exit 2, one stderr line naming `names`, no file added or changed."""
    before = snapshot(folder)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for name in names:
        assert name in err, err
    assert snapshot(folder) == before
    return err


SCAN = ["scan", "in.pdb", "--named", "phi:2", "--spacing", "90"]


@pytest.mark.parametrize("option", ["-o", "--csv", "--json", "--plot"])
def test_scan_output_that_is_the_input_is_refused(work, capsys, option):
    err = refused([*SCAN, option, "in.pdb"], capsys, work, "in.pdb")
    assert f"{option} 'in.pdb' is the same file as IN 'in.pdb'" in err


def test_same_file_through_dotdot_and_symlink(work, capsys):
    os.symlink(work / "in.pdb", work / "link.pdb")
    refused([*SCAN, "-o", "sub/../in.pdb"], capsys, work, "sub/../in.pdb", "in.pdb")
    refused([*SCAN, "--csv", "link.pdb"], capsys, work, "link.pdb", "in.pdb")
    refused([*SCAN, "--csv", str(work / "in.pdb")], capsys, work, "in.pdb")


def test_two_outputs_to_one_file_are_refused_though_neither_exists(work, capsys):
    refused([*SCAN, "--csv", "s.csv", "--json", "sub/../s.csv"], capsys, work, "s.csv")


@pytest.mark.parametrize("out", ["in.xtc", "top.pdb", "./sub/../in.xtc"])
def test_prep_output_that_is_an_input_or_the_topology_is_refused(work, capsys, out):
    refused(["prep", "in.xtc", "--top", "top.pdb", "-o", out], capsys, work, out)


def test_prep_reference_is_an_input(work, capsys):
    argv = ["prep", "in.xtc", "--top", "top.pdb", "--superpose", "name CA"]
    shutil.copy(work / "top.pdb", work / "ref.pdb")
    refused([*argv, "--reference", "ref.pdb", "-o", "ref.pdb"], capsys, work, "--reference")


def test_dihedrals_output_or_plot_that_is_an_input_is_refused(work, capsys):
    pytest.importorskip("matplotlib")
    base = ["dihedrals", "in.pdb", "--named", "phi"]
    os.symlink(work / "in.pdb", work / "alias.png")
    refused([*base, "-o", "t.csv", "--plot", "alias.png"], capsys, work, "--plot", "in.pdb")
    os.symlink(work / "in.pdb", work / "alias.csv")
    refused([*base, "-o", "alias.csv"], capsys, work, "alias.csv", "in.pdb")


@pytest.mark.parametrize(
    ("extra", "names"),
    [
        (["-o", "s.dcd", "--log", "in.pdb"], ["--log", "in.pdb"]),
        (["-o", "s.dcd", "--log", "s.dcd"], ["--log", "-o", "s.dcd"]),
        (["-o", "s.dcd", "--log", "c.npz", "--checkpoint", "c"], ["--checkpoint", "c.npz"]),
        (["-o", "in.pdb"], ["-o", "in.pdb"]),
    ],
)
def test_sample_outputs_checked_against_inputs_and_each_other(work, capsys, extra, names):
    refused(["sample", "in.pdb", *extra, "--steps", "10", "--no-progress"], capsys, work, *names)


def test_sample_checkpoint_npz_suffix_is_the_name_written(work, capsys):
    # save_checkpoint adds .npz: "--checkpoint ck" writes ck.npz, so it collides with a log ck.npz.
    argv = ["sample", "in.pdb", "-o", "s.dcd", "--checkpoint", "ck", "--log", "ck.npz"]
    refused([*argv, "--steps", "10", "--no-progress"], capsys, work, "ck.npz")


def test_set_output_that_is_the_topology_is_refused(work, capsys):
    argv = ["set", "in.xtc", "--top", "top.pdb", "--torsion", "4 6 8 14", "--angle", "60"]
    refused([*argv, "-o", "top.pdb"], capsys, work, "top.pdb")


def test_check_outputs_library_function(tmp_path):
    a = tmp_path / "a.pdb"
    a.write_text("x")
    os.link(a, tmp_path / "hard.pdb")
    with pytest.raises(ValueError, match="same file as in"):
        check_outputs(inputs={"in": a}, outputs={"out": tmp_path / "hard.pdb"})
    with pytest.raises(ValueError, match="are the same file"):
        check_outputs(outputs=[("x", tmp_path / "n.csv"), ("y", tmp_path / "." / "n.csv")])
    with pytest.raises(FileNotFoundError, match="does not exist"):
        check_outputs(outputs={"out": tmp_path / "nope" / "x.csv"})
    with pytest.raises(ValueError, match="is a directory"):
        check_outputs(outputs={"out": tmp_path})
    check_outputs(
        inputs={"in": a}, outputs={"out": tmp_path / "b.pdb", "ck": a}, allow=[("ck", "in")]
    )
    (tmp_path / "x").mkdir()
    assert file_identity(tmp_path / "x" / ".." / "a.pdb") == file_identity(a)
    assert file_identity(tmp_path / "hard.pdb") == file_identity(a)


def test_symlink_loop_is_named(tmp_path):
    loop = tmp_path / "loop.pdb"
    os.symlink(loop, loop)
    with pytest.raises(ValueError, match="loop of symbolic links"):
        check_outputs(outputs={"out": loop})
