"""``torsionkit torsions`` and ``torsionkit set`` from the command line."""

from __future__ import annotations

import subprocess
import sys
import warnings

import mdtraj as md
import numpy as np
import pytest

import torsionkit as tk
from conftest import DATA
from torsionkit.cli import main


def load(path, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return md.load(str(path), **kwargs)


def rows(text):
    return [line.split() for line in text.splitlines() if line and line.lstrip()[0].isdigit()]


def test_torsions_lists_ligand_rotors(capsys):
    path = DATA / "ligands" / "aspirin.pdb"
    assert main(["torsions", str(path)]) == 0
    out = capsys.readouterr().out
    table = rows(out)
    traj = load(path)
    expected = tk.Molecule.from_trajectory(traj).rotatable_torsions()
    assert len(table) == len(expected) == 5
    for t, row in enumerate(table):
        quartet = [int(v) for v in row[1:5]]
        assert quartet == expected.quartets[t].tolist()
        value = float(row[-2])
        assert abs(value - tk.compute_dihedrals(traj, quartet)[0, 0]) < 0.006
        assert int(row[-1]) == expected.moving_atoms(t).size


def test_torsions_named_and_options(capsys):
    path = str(DATA / "dipeptide.pdb")
    assert main(["torsions", path, "--named", "psi"]) == 0
    table = rows(capsys.readouterr().out)
    assert len(table) == 1 and "psi:ALA2" in table[0]
    assert main(["torsions", path, "--exclude-hydrogen-rotors", "--exclude-amides"]) == 0
    assert len(rows(capsys.readouterr().out)) == 2


def test_set_writes_every_frame(tmp_path, capsys):
    top = DATA / "protein.pdb"
    mol = tk.Molecule.from_trajectory(load(top))
    quartet = mol.named_torsions("phi").quartets[100].tolist()
    out = tmp_path / "set.xtc"
    argv = ["set", str(DATA / "protein.xtc"), "--top", str(top)]
    argv += ["--torsion", " ".join(map(str, quartet)), "--angle", "-75", "-o", str(out)]
    assert main(argv) == 0
    assert "set 1 torsion in 100 frames" in capsys.readouterr().out
    result = load(out, top=str(top))
    assert result.n_frames == 100
    # XTC stores 1e-3 nm, so the angle is only as exact as that precision
    assert np.abs(tk.compute_dihedrals(result, quartet) + 75.0).max() < 0.5


def test_set_several_and_rotate(tmp_path):
    src = DATA / "dipeptide.pdb"
    out = tmp_path / "out.pdb"
    argv = ["set", str(src), "--torsion", "4 6 8 14", "--angle", "-60"]
    argv += ["--torsion", "6,8,14,16", "--angle", "135", "-o", str(out)]
    assert main(argv) == 0
    got = tk.compute_dihedrals(load(out), [[4, 6, 8, 14], [6, 8, 14, 16]])[0]
    assert np.allclose(got, [-60.0, 135.0], atol=0.05)  # PDB keeps 1e-4 nm
    turned = tmp_path / "turned.pdb"
    assert (
        main(
            [
                "set",
                str(out),
                "--torsion",
                "4 6 8 14",
                "--angle",
                "30",
                "--rotate",
                "-o",
                str(turned),
            ]
        )
        == 0
    )
    assert abs(tk.compute_dihedrals(load(turned), [4, 6, 8, 14])[0, 0] + 30.0) < 0.1


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--torsion", "0 1 2 3", "--angle", "10"], "ring"),
        (["--torsion", "0 1 2", "--angle", "10"], "four atom indices"),
        (["--torsion", "0 1 2 x", "--angle", "10"], "integer"),
        (["--torsion", "0 1 2 99", "--angle", "10"], "out of range"),
        (["--torsion", "13 0 1 2", "--angle", "10", "--angle", "20"], "one --angle per"),
        (["--torsion", "13 0 1 2", "--angle", "nan"], "finite"),
    ],
)
def test_set_errors(tmp_path, capsys, argv, message):
    out = tmp_path / "out.pdb"
    code = main(["set", str(DATA / "ligands" / "caffeine.pdb"), *argv, "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary file left behind


def test_bad_input_files(tmp_path, capsys):
    out = tmp_path / "out.pdb"
    assert (
        main(
            [
                "set",
                str(DATA / "malformed.pdb"),
                "--torsion",
                "0 1 2 3",
                "--angle",
                "1",
                "-o",
                str(out),
            ]
        )
        == 2
    )
    assert "line 179" in capsys.readouterr().err
    assert main(["torsions", str(tmp_path / "missing.pdb")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert (
        main(
            [
                "set",
                str(DATA / "dipeptide.pdb"),
                "--torsion",
                "4 6 8 14",
                "--angle",
                "1",
                "-o",
                str(tmp_path / "out.unknown"),
            ]
        )
        == 2
    )
    assert "cannot write" in capsys.readouterr().err
    assert not out.exists()


def test_subprocess_exit_code_and_no_traceback(tmp_path):
    out = tmp_path / "out.pdb"
    src = DATA / "ligands" / "caffeine.pdb"
    before = src.read_bytes()
    argv = ["set", str(src), "--torsion", "0 1 2 3", "--angle", "10", "-o", str(out)]
    proc = subprocess.run(
        [sys.executable, "-m", "torsionkit.cli", *argv],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("torsionkit set: error:") and "ring" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()
    assert src.read_bytes() == before


def test_listing_into_a_closed_pipe_is_quiet():
    # `torsionkit torsions protein.pdb | head -1`: the reader leaves early.
    proc = subprocess.Popen(
        [sys.executable, "-m", "torsionkit.cli", "torsions", str(DATA / "protein.pdb")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    first = proc.stdout.readline()
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    assert first.startswith(b"# 1246 torsions")
    assert proc.returncode == 0
    assert err == b""


def test_named_torsions_that_cannot_turn_are_counted_on_stderr(capsys):
    # A cyclic peptide: most backbone bonds are on its disulfide-closed ring.
    path = str(DATA / "nmr_ensemble.pdb")
    assert main(["torsions", path, "--named", "phi"]) == 0
    out, err = capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # mdtraj: the file's dummy CRYST1 record
        traj = md.load(path)
    listed = tk.Molecule.from_trajectory(traj).named_torsions("phi")
    defined = md.compute_phi(traj[:1])[0]
    left = len(defined) - len(listed)
    assert left > 0 and f"# {len(listed)} torsions of" in out
    assert f"note: not listed, {left} phi torsions that cannot turn" in err
    assert main(["torsions", str(DATA / "dipeptide.pdb"), "--named", "phi"]) == 0
    assert capsys.readouterr().err == ""
