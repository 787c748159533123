"""The ``torsionkit prep`` and ``torsionkit dihedrals`` subcommands."""

from __future__ import annotations

import re
import subprocess
import sys
import warnings

import mdtraj as md
import numpy as np
import pytest

from conftest import DATA
from torsionkit.cli import main

NMR = DATA / "nmr_ensemble.pdb"
PROTEIN = DATA / "protein.pdb"
PROTEIN_XTC = DATA / "protein.xtc"
SOLVATED = DATA / "solvated.pdb"
TRUNCATED = DATA / "truncated.pdb"
MALFORMED = DATA / "malformed.pdb"


def load(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return md.load(*args, **kwargs)


def error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


def test_prep_writes_and_summarises(tmp_path, capsys):
    out = tmp_path / "ca.xtc"
    code = main(
        [
            "prep",
            str(PROTEIN_XTC),
            "--top",
            str(PROTEIN),
            "-o",
            str(out),
            "--select",
            "name CA",
            "--superpose",
            "name CA",
            "--stride",
            "2",
            "--frames",
            "0:50",
            "--chunk",
            "10",
        ]
    )
    assert code == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(
        "torsionkit prep: read 50 frames x 3341 atoms -> wrote 25 frames x 214 atoms"
    )
    got = load(out, top=load(PROTEIN).atom_slice(load(PROTEIN).topology.select("name CA")))
    assert got.n_frames == 25 and got.n_atoms == 214


def test_prep_strip_solvent_and_hydrogens(tmp_path, capsys):
    out = tmp_path / "dry.pdb"
    assert (
        main(["prep", str(SOLVATED), "-o", str(out), "--strip-solvent", "--strip-hydrogens"]) == 0
    )
    ref = load(SOLVATED).remove_solvent()
    heavy = ref.atom_slice(ref.topology.select("not element H"))
    got = load(out)
    assert [a.name for a in got.topology.atoms] == [a.name for a in heavy.topology.atoms]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["prep", str(TRUNCATED)], r"truncated\.pdb, line \d+: ATOM record is truncated"),
        (["prep", str(MALFORMED)], r"malformed\.pdb, line 179: "),
        (["prep", str(PROTEIN_XTC), "--top", str(SOLVATED)], "3341 atoms per frame"),
        (["prep", str(PROTEIN), "--select", "resname NOPE"], "matches no atom"),
        (["prep", str(PROTEIN), str(NMR)], "topologies disagree"),
        (["prep", str(DATA / "missing.pdb")], "does not exist"),
        (["prep", str(PROTEIN), "--frames", "9"], "START:STOP"),
        (["dihedrals", str(NMR), "--named", "zeta"], "unknown named torsion"),
        (["dihedrals", str(TRUNCATED), "--named", "phi"], r"truncated\.pdb, line \d+"),
    ],
)
def test_bad_input_is_one_line_exit_2_no_output(tmp_path, capsys, argv, message):
    out = tmp_path / ("out.csv" if argv[0] == "dihedrals" else "out.xtc")
    assert main([*argv, "-o", str(out)]) == 2
    err = error_line(capsys)
    assert err.startswith(f"torsionkit {argv[0]}: error: ")
    assert re.search(message, err), err
    assert list(tmp_path.iterdir()) == []


def test_subprocess_error_has_no_traceback(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "torsionkit.cli", "prep", str(MALFORMED), "-o", "out.dcd"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert lines == [lines[0]] and "line 179" in lines[0], done.stderr
    assert "Traceback" not in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_dihedrals_csv_and_ramachandran(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out, png = tmp_path / "bb.csv", tmp_path / "rama.png"
    assert (
        main(
            [
                "dihedrals",
                str(NMR),
                "--named",
                "phi,psi",
                "-o",
                str(out),
                "--plot",
                str(png),
                "--chunk",
                "5",
            ]
        )
        == 0
    )
    assert "torsions x 24 frames" in capsys.readouterr().out
    header = out.read_text().splitlines()[0].split(",")
    nmr = load(NMR)
    quartets, radians = md.compute_phi(nmr)
    first = f"phi:{nmr.topology.atom(int(quartets[0, 2])).residue}"
    assert header[:2] == ["frame", first]
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    diff = (rows[:, 1] - np.rad2deg(radians[:, 0]) + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(diff)) < 1e-3
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_dihedrals_torsion_option(tmp_path, capsys):
    out = tmp_path / "t.npz"
    assert (
        main(
            [
                "dihedrals",
                str(PROTEIN_XTC),
                "--top",
                str(PROTEIN),
                "--torsion",
                "4 0 6 8",
                "--torsion",
                "0 6 8 10",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    with np.load(out) as data:
        assert list(data["labels"]) == ["torsion:4-0-6-8", "torsion:0-6-8-10"]
        assert data["angles"].shape == (100, 2)


def test_plot_without_matplotlib_fails_first(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    out = tmp_path / "bb.csv"
    code = main(
        ["dihedrals", str(NMR), "--named", "phi", "-o", str(out), "--plot", str(tmp_path / "p.png")]
    )
    assert code == 2
    assert "pip install 'torsionkit[plot]'" in error_line(capsys)
    assert list(tmp_path.iterdir()) == []


def test_dihedrals_needs_a_torsion_source(capsys):
    assert main(["dihedrals", str(NMR), "-o", "x.csv"]) == 2


def test_cut_xtc_is_one_line_even_from_c(tmp_path, capfd):
    # capfd, not capsys: the xdrfile C library writes to file descriptor 2.
    cut = tmp_path / "cut.xtc"
    cut.write_bytes(PROTEIN_XTC.read_bytes()[:100_000])
    out = tmp_path / "out.xtc"
    assert main(["prep", str(cut), "--top", str(PROTEIN), "-o", str(out)]) == 2
    err = error_line(capfd)
    assert err.startswith("torsionkit prep: error: ") and "cut.xtc" in err
    assert "truncated or corrupt" in err
    assert not out.exists()
