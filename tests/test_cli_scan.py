"""``torsionkit scan`` from the command line: outputs, options and one-line errors."""

from __future__ import annotations

import csv
import json

import mdtraj as md
import numpy as np
import pytest

import torsionkit as tk
from torsionkit.cli import main

from conftest import DATA  # isort: skip

DIPEPTIDE = str(DATA / "dipeptide.pdb")


def read_csv(path):
    with open(path) as handle:
        rows = list(csv.reader(handle))
    return rows[0], np.array(rows[1:], dtype=float)


def run_error(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


def test_named_scan_writes_every_output(tmp_path, capsys):
    out = tmp_path / "scan.dcd"
    table = tmp_path / "scan.csv"
    picture = tmp_path / "scan.png"
    argv = [
        "scan", DIPEPTIDE, "--named", "phi:2", "--named", "psi:ALA2", "--spacing", "30",
        "-o", str(out), "--csv", str(table), "--json", str(tmp_path / "scan.json"),
        "--plot", str(picture),
    ]  # fmt: skip
    assert main(argv) == 0
    assert "rigid scan, 144 points" in capsys.readouterr().out
    header, rows = read_csv(table)
    assert header[:2] == ["phi:ALA2 (deg)", "psi:ALA2 (deg)"]
    assert rows.shape == (144, 4)
    traj = md.load(str(out), top=DIPEPTIDE)
    measured = tk.compute_dihedrals(traj, [[4, 6, 8, 14], [6, 8, 14, 16]])
    diff = (measured - rows[:, :2] + 180.0) % 360.0 - 180.0
    assert np.abs(diff).max() < 1e-2  # DCD stores float32 coordinates
    assert json.loads((tmp_path / "scan.json").read_text())["shape"] == [12, 12]
    assert picture.read_bytes()[:4] == b"\x89PNG"


def test_quartet_order_range_and_relax(tmp_path, capsys):
    table = tmp_path / "scan.csv"
    argv = [
        "scan", DIPEPTIDE, "--torsion", "6 8 14 16", "--named", "phi:2", "--spacing", "90",
        "--range", "-90", "90", "--range", "150", "270", "--relax", "--csv", str(table),
    ]  # fmt: skip
    assert main(argv) == 0
    assert capsys.readouterr().out.startswith("relaxed scan, 6 points")
    header, rows = read_csv(table)
    assert header[:2] == ["CA-C:ALA2 (deg)", "phi:ALA2 (deg)"]
    np.testing.assert_array_equal(np.unique(rows[:, 0]), [-90.0, 0.0, 90.0])
    # The second window runs through 180: 180, then 270 reported as -90.
    np.testing.assert_array_equal(rows[:2, 1], [180.0, -90.0])


def test_amber14_forcefield(tmp_path, capsys):
    pytest.importorskip("openmm")
    table = tmp_path / "scan.csv"
    argv = ["scan", DIPEPTIDE, "--named", "phi:2", "--spacing", "60", "--forcefield", "amber14"]
    assert main([*argv, "--csv", str(table)]) == 0
    _, rows = read_csv(table)
    traj = md.load(DIPEPTIDE)
    ff = tk.ForceField.from_openmm_xml(traj.topology, "amber14-all.xml")
    expected = tk.scan(traj, [[4, 6, 8, 14]], spacing=60, forcefield=ff).energies
    np.testing.assert_allclose(rows[:, 1], expected, rtol=1e-7)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--torsion", "4 6 8 14", "--spacing", "25"], "spacing must divide 360"),
        (["--torsion", "4 6 8 14", "--range", "10", "14"], "holds no grid point"),
        (["--torsion", "4 6 8 14", "--range", "10", "-10"], "is empty"),
        (["--torsion", "4 6 8"], "four atom indices"),
        (["--named", "phi:9"], "no phi torsion in residue 9"),
        (["--named", "phi"], "NAME:RESIDUE"),
        (["--named", "foo:2"], "--named foo:2: name must be one of phi, psi"),
        ([], "give the torsions"),
        (["--torsion", "4 6 8 14", "--energy-upper-limit", "5"], "relaxed scans only"),
    ],
)
def test_bad_options_are_one_line_errors(tmp_path, capsys, extra, message):
    err = run_error(["scan", DIPEPTIDE, *extra, "--csv", str(tmp_path / "x.csv")], capsys)
    assert message in err
    assert not (tmp_path / "x.csv").exists()


def test_named_torsions_of_two_chains_and_of_a_ring(tmp_path, capsys):
    # Two copies of the peptide, chains A and B with the same residue numbers.
    pep = md.load(str(DATA / "peptide.pdb"))
    two = pep.stack(pep)
    two.xyz[:, pep.n_atoms :] += 3.0
    two.save(str(tmp_path / "two.pdb"))
    table = str(tmp_path / "b.csv")
    argv = ["scan", str(tmp_path / "two.pdb"), "--spacing", "60", "--csv", table]
    err = run_error([*argv, "--named", "phi:ALA2"], capsys)
    assert "is ambiguous (phi:A:ALA2, phi:B:ALA2); name the chain too" in err
    assert main([*argv, "--named", "phi:b:2"]) == 0
    header, rows = read_csv(table)
    assert header[0] == "phi:B:ALA2 (deg)"
    two = md.load(str(tmp_path / "two.pdb"))  # as the command reads it
    mol = tk.Molecule.from_trajectory(two)
    phis = mol.named_torsions("phi")
    # the labels repeat no residue: each names its chain, in the form --named takes
    assert (
        len(set(phis.labels))
        == len(phis)
        == 2 * len(tk.Molecule.from_trajectory(pep).named_torsions("phi"))
    )
    assert "phi:A:ALA2" in phis.labels and "phi:ALA2" not in phis.labels
    (quartet,) = [q for q, label in zip(phis.quartets, phis.labels, strict=True)
                  if label == "phi:B:ALA2"]  # fmt: skip
    assert quartet[0] >= pep.n_atoms
    ff = tk.ForceField.steric(mol)
    expected = tk.scan(two, [quartet], spacing=60, forcefield=ff, molecule=mol).energies
    np.testing.assert_allclose(rows[:, 1], expected, rtol=1e-7)
    # Proline's phi is on its ring: named with the reason, not reported missing.
    err = run_error(["scan", str(DATA / "protein.pdb"), "--named", "phi:PRO9", "--csv", table],
                    capsys)  # fmt: skip
    assert "--named phi:PRO9:" in err and "5-membered ring" in err and "cannot be rotated" in err


def test_ring_torsion_is_refused(tmp_path, capsys):
    ligand = str(DATA / "ligands" / "caffeine.pdb")
    err = run_error(["scan", ligand, "--torsion", "0 1 2 3", "--csv", str(tmp_path / "x")], capsys)
    assert "ring" in err


def test_inputs_and_outputs_are_checked_first(tmp_path, capsys):
    assert "does not exist" in run_error(
        ["scan", str(tmp_path / "missing.pdb"), "--named", "phi:2", "--csv", "x.csv"], capsys
    )
    assert "nothing to write" in run_error(["scan", DIPEPTIDE, "--named", "phi:2"], capsys)
    assert "does not exist" in run_error(
        ["scan", DIPEPTIDE, "--named", "phi:2", "--csv", str(tmp_path / "no" / "x.csv")], capsys
    )
    assert "malformed.pdb, line 179" in run_error(
        ["scan", str(DATA / "malformed.pdb"), "--torsion", "0 1 2 3", "--csv", "x.csv"], capsys
    )


def test_failed_run_keeps_existing_output(tmp_path, capsys):
    table = tmp_path / "scan.csv"
    table.write_text("precious\n")
    run_error(["scan", DIPEPTIDE, "--torsion", "4 6 8 14", "--spacing", "7", "--csv", str(table)],
              capsys)  # fmt: skip
    assert table.read_text() == "precious\n"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--named", "psi:2", "--torsion", "14 8 10 11", "--plot", "{d}/s.png"], "3 torsions"),
        (["-o", "{d}/s.foo"], "mdtraj cannot write format '.foo'"),
        (["--plot", "{d}/s.foo"], "matplotlib has no writer for 'foo'"),
        (["--json", "{d}"], "is a directory"),
        (["--json", "{d}/./s.csv"], "are the same file"),
        (["--json", "{d}/s.txt"], "--json '{d}/s.txt' writes JSON: end it in .json"),
        (["--csv", "{d}/t.xlsx"], "--csv '{d}/t.xlsx' writes CSV: end it in .csv"),
    ],
)
def test_unwritable_outputs_are_refused_before_scanning(tmp_path, capsys, extra, message):
    pytest.importorskip("matplotlib")
    table = tmp_path / "s.csv"
    extra = [e.replace("{d}", str(tmp_path)) for e in extra]
    message = message.replace("{d}", str(tmp_path))
    argv = ["scan", DIPEPTIDE, "--named", "phi:2", "--spacing", "90", "--csv", str(table)]
    assert message in run_error([*argv, *extra], capsys)
    assert list(tmp_path.iterdir()) == []  # not even the table of a scan that ran


def test_ligand_torsion_from_the_command_line(tmp_path, capsys):
    ligand = DATA / "ligands" / "ibuprofen.pdb"
    traj = md.load(ligand)
    mol = tk.Molecule.from_trajectory(traj)
    quartet = mol.rotatable_torsions(exclude_hydrogen_rotors=True).quartets[0]
    table = tmp_path / "scan.csv"
    out = tmp_path / "scan.pdb"
    argv = ["scan", str(ligand), "--torsion", " ".join(map(str, quartet)), "--spacing", "30"]
    assert main([*argv, "--relax", "--csv", str(table), "-o", str(out)]) == 0
    assert capsys.readouterr().out.startswith("relaxed scan, 12 points")
    _, rows = read_csv(table)
    back = md.load(out)
    assert back.n_frames == 12
    measured = tk.compute_dihedrals(back, [quartet])[:, 0]
    # PDB keeps 3 decimals of angstrom: the angles hold to a few hundredths of a degree.
    assert np.abs((measured - rows[:, 0] + 180.0) % 360.0 - 180.0).max() < 0.1
    rigid = tk.scan(traj, [quartet.tolist()], spacing=30, molecule=mol)
    assert np.all(rows[:, 1] <= rigid.energies + 1e-8 * np.abs(rigid.energies))


def test_the_summary_gives_a_huge_clash_in_four_digits(tmp_path, capsys):
    # AdK's backbone turned through its core: clashes of ~1e30 kJ/mol.
    argv = ["scan", str(DATA / "protein.pdb"), "--named", "phi:VAL106", "--spacing", "30"]
    assert main([*argv, "--csv", str(tmp_path / "c.csv")]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    highest = line.split("highest ")[1].split(" kJ/mol")[0]
    assert float(highest) > 1e7 and "e+" in highest and len(highest) < 12
