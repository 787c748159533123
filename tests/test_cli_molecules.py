"""Every job reads molecules (.sdf, .mol, .mol2) through RDKit and writes .sdf, with MMFF94."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

import torsionkit as tk
from torsionkit.cli import main
from torsionkit.io.molfiles import iter_records

from conftest import DATA, load_quietly, one_error_line, run_cli  # isort: skip

Chem = pytest.importorskip("rdkit.Chem")

IBUPROFEN = str(DATA / "ligands" / "ibuprofen.sdf")


def _records(path):
    return [m for m in Chem.SDMolSupplier(str(path), removeHs=False)]


def test_torsions_of_an_sdf_use_its_bonds(capsys):
    assert main(["torsions", IBUPROFEN]) == 0
    out = capsys.readouterr().out
    _, mol = tk.from_rdkit(Chem.MolFromMolFile(IBUPROFEN, removeHs=False))
    assert f"{len(mol.rotatable_torsions())} torsions" in out


def test_sample_writes_an_sdf_with_mmff94_energies_by_default(tmp_path, capsys):
    out = tmp_path / "samples.sdf"
    argv = ["sample", IBUPROFEN, "-o", str(out), "--steps", "2000", "--stride", "200"]
    assert main([*argv, "--seed", "4", "--no-progress"]) == 0
    records = _records(out)
    assert len(records) == 10 and all(m is not None for m in records)
    source = Chem.MolFromMolFile(IBUPROFEN, removeHs=False)
    assert Chem.MolToSmiles(records[0]) == Chem.MolToSmiles(source)
    ff = tk.ForceField.mmff94(source)
    xyz = np.array([m.GetConformer().GetPositions() for m in records]) / 10.0
    stored = np.array([float(m.GetProp("torsionkit_energy_kj_mol")) for m in records])
    # the SD file keeps 1e-4 Angstrom: energies of its coordinates agree to ~0.01 kJ/mol
    np.testing.assert_allclose(stored, ff.energy(xyz), atol=0.05)
    _, mol = tk.from_rdkit(source)
    assert np.abs(stored - tk.ForceField.steric(mol).energy(xyz)).min() > 1.0


def test_set_writes_the_turned_molecule_as_sdf(tmp_path):
    out = tmp_path / "set.sdf"
    source = Chem.MolFromMolFile(IBUPROFEN, removeHs=False)
    _, mol = tk.from_rdkit(source)
    quartet = mol.rotatable_torsions(exclude_hydrogen_rotors=True).quartets[0]
    text = " ".join(str(int(a)) for a in quartet)
    assert main(["set", IBUPROFEN, "--torsion", text, "--angle", "60", "-o", str(out)]) == 0
    (turned,) = _records(out)
    xyz = turned.GetConformer().GetPositions()[None] / 10.0
    assert tk.compute_dihedrals(xyz, [quartet])[0, 0] == pytest.approx(60.0, abs=1e-3)


STERIC = ["--forcefield", "steric", "--no-progress"]


@pytest.fixture
def library(tmp_path):
    """Three CDK2 ligands in one SDF, the second truncated (RDKit cannot read it)."""
    blocks = (DATA / "cdk2.sdf").read_text().split("$$$$\n")[:3]
    blocks[1] = "\n".join(blocks[1].splitlines()[:9]) + "\n"
    path = tmp_path / "library.sdf"
    path.write_text("$$$$\n".join(blocks) + "$$$$\n")
    return path


def _bad_record_line(err: str) -> str:
    (line,) = [x for x in err.splitlines() if "record 2" in x]
    assert "failed" in line and "ZINC03814459" in line and "Traceback" not in err
    return line


def _smiles(mol):
    return Chem.MolToSmiles(Chem.RemoveHs(mol, sanitize=False))


def test_sample_runs_each_record_of_an_sdf_and_reports_the_bad_one(tmp_path, library, capsys):
    out = tmp_path / "out_{index}.sdf"
    argv = ["sample", str(library), "-o", str(out), "--steps", "400", "--stride", "100"]
    assert main([*argv, "--seed", "2", *STERIC]) == 1
    _bad_record_line(capsys.readouterr().err)
    source = [r.mol for r in iter_records(library)]  # None for the bad record
    assert sorted(p.name for p in tmp_path.glob("out_*")) == ["out_0.sdf", "out_2.sdf"]
    for index in (0, 2):
        records = _records(tmp_path / f"out_{index}.sdf")
        assert len(records) == 4
        assert {_smiles(m) for m in records} == {_smiles(source[index])}
        _, mol = tk.from_rdkit(source[index])
        xyz = np.array([m.GetConformer().GetPositions() for m in records]) / 10.0
        stored = np.array([float(m.GetProp("torsionkit_energy_kj_mol")) for m in records])
        np.testing.assert_allclose(stored, tk.ForceField.steric(mol).energy(xyz), atol=0.05)
    # the failed record only is run again; the finished ones are kept
    work = list(tmp_path.glob(".*torsionkit-work"))
    assert len(work) == 1


def test_a_pattern_is_needed_for_the_records_of_one_sdf(tmp_path, library, capsys):
    code = main(["sample", str(library), "-o", str(tmp_path / "x.sdf"), *STERIC])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "each of the 3 inputs" in err and "{index}" in err
    assert sorted(tmp_path.iterdir()) == [library]


def test_scan_writes_one_sd_record_per_grid_point(tmp_path, capsys):
    out, table = tmp_path / "scan.sdf", tmp_path / "scan.csv"
    argv = ["scan", IBUPROFEN, "--torsion", "0 1 3 4", "--spacing", "60"]
    assert main([*argv, "-o", str(out), "--csv", str(table)]) == 0
    records = _records(out)
    assert len(records) == 6
    rows = np.loadtxt(table, delimiter=",", skiprows=1)
    xyz = np.array([m.GetConformer().GetPositions() for m in records]) / 10.0
    measured = tk.compute_dihedrals(xyz, [[0, 1, 3, 4]])[:, 0]
    angles = np.array([float(m.GetProp("C2-C4:LIG1 (deg)")) for m in records])
    np.testing.assert_allclose(angles, rows[:, 0])
    np.testing.assert_allclose(np.cos(np.radians(measured - angles)), 1.0, atol=1e-6)
    energies = np.array([float(m.GetProp("torsionkit_energy_kj_mol")) for m in records])
    np.testing.assert_allclose(energies, rows[:, 1], atol=1e-6)
    assert [int(m.GetProp("grid_point")) for m in records] == list(range(6))


def test_scan_of_many_records_writes_their_tables_and_sd_files(tmp_path, capsys):
    ibuprofen = (DATA / "ligands" / "ibuprofen.sdf").read_text()
    ibuprofen = ibuprofen if ibuprofen.rstrip().endswith("$$$$") else ibuprofen + "$$$$\n"
    bad = "ZINC03814459\n  truncated\n\n  5  4  0  0  0  0  0  0  0  0999 V2000\n$$$$\n"
    library = tmp_path / "library.sdf"
    library.write_text(ibuprofen + bad + ibuprofen.replace("ibuprofen", "again", 1))
    argv = ["scan", str(library), "--torsion", "0 1 3 4", "--spacing", "90", *STERIC]
    sdf, table = str(tmp_path / "s{record}.sdf"), str(tmp_path / "s{record}.csv")
    assert main([*argv, "-o", sdf, "--csv", table]) == 1
    _bad_record_line(capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.glob("s*.*")) == ["s1.csv", "s1.sdf", "s3.csv", "s3.sdf"]
    for n in (1, 3):
        rows = np.loadtxt(tmp_path / f"s{n}.csv", delimiter=",", skiprows=1)
        records = _records(tmp_path / f"s{n}.sdf")
        stored = [float(m.GetProp("torsionkit_energy_kj_mol")) for m in records]
        np.testing.assert_allclose(stored, rows[:, 1], atol=1e-6)


def test_dihedrals_of_a_molecule_use_its_own_torsions(tmp_path, capsys):
    out = tmp_path / "d.csv"
    assert main(["dihedrals", IBUPROFEN, "--rotatable", "-o", str(out)]) == 0
    header = out.read_text().splitlines()[0].split(",")
    source = Chem.MolFromMolFile(IBUPROFEN, removeHs=False)
    traj, mol = tk.from_rdkit(source)
    ts = mol.rotatable_torsions()
    assert header == ["frame", *ts.labels]
    row = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    np.testing.assert_allclose(row[0, 1:], tk.compute_dihedrals(traj, ts.quartets)[0], atol=1e-3)


def test_dihedrals_of_many_molecules_one_table_or_one_each(tmp_path, library, capsys):
    table = tmp_path / "all.csv"
    argv = ["dihedrals", str(library), "--torsion", "0 1 2 3", *STERIC[2:]]
    assert main([*argv, "-o", str(table)]) == 1
    _bad_record_line(capsys.readouterr().err)
    lines = table.read_text().splitlines()
    assert lines[0] == "file,frame,torsion:0-1-2-3"
    assert [line.split(",")[0] for line in lines[1:]] == [
        f"{library} record 1 (ZINC03814457)",
        f"{library} record 3 (ZINC03814460)",
    ]
    # molecules with different rotatable torsions: one table each
    each = tmp_path / "t_{record}.csv"
    argv = ["dihedrals", str(library), "--rotatable", "-o", str(each), "--no-progress"]
    assert main(argv) == 1
    assert sorted(p.name for p in tmp_path.glob("t_*")) == ["t_1.csv", "t_3.csv"]


def test_prep_of_an_sdf_strips_hydrogens_and_keeps_bond_orders(tmp_path, capsys):
    out = tmp_path / "heavy.sdf"
    assert main(["prep", IBUPROFEN, "--strip-hydrogens", "-o", str(out)]) == 0
    (heavy,) = _records(out)
    source = Chem.MolFromMolFile(IBUPROFEN, removeHs=False)
    assert heavy.GetNumAtoms() == source.GetNumHeavyAtoms()
    assert Chem.MolToSmiles(heavy) == Chem.MolToSmiles(Chem.RemoveHs(source))
    # the heavy atoms did not move
    heavy_xyz = source.GetConformer().GetPositions()[[a.GetIdx() for a in source.GetAtoms()
                                                     if a.GetAtomicNum() > 1]]  # fmt: skip
    np.testing.assert_allclose(heavy.GetConformer().GetPositions(), heavy_xyz, atol=1e-4)


def test_a_pattern_names_each_record_by_its_title(tmp_path, library, capsys):
    out = tmp_path / "p_{title}.pdb"
    argv = ["prep", str(library), "--select", "not element H", "-o", str(out), "--no-progress"]
    assert main(argv) == 1  # record 2 cannot be read
    # the titles of records 1 and 3 (data/cdk2.sdf)
    assert sorted(p.name for p in tmp_path.glob("p_*")) == ["p_ZINC03814457.pdb",
                                                            "p_ZINC03814460.pdb"]  # fmt: skip


def test_a_one_record_file_is_named_by_its_title_and_a_pdb_by_its_stem(tmp_path):
    for name, source in (("a.sdf", "caffeine.sdf"), ("b.sdf", "aspirin.sdf")):
        (tmp_path / name).write_bytes((DATA / "ligands" / source).read_bytes())
    pdb = str(DATA / "ligands" / "ibuprofen.pdb")
    out = str(tmp_path / "o_{title}.pdb")
    argv = ["prep", str(tmp_path / "a.sdf"), str(tmp_path / "b.sdf"), pdb, "--each"]
    assert main([*argv, "--select", "all", "-o", out, "--no-progress"]) == 0
    assert sorted(p.name for p in tmp_path.glob("o_*")) == [
        "o_aspirin.pdb", "o_caffeine.pdb", "o_ibuprofen.pdb"]  # fmt: skip


def test_titles_are_made_safe_for_file_names():
    from torsionkit.batch.patterns import output_names

    titles = ["imatinib mesylate", "../x/y", None, "咖啡因", "CON", "x" * 300]
    names = output_names("o/{title}.sdf", ["a.sdf"] * 6, records=[1, 2, 3, 4, 5, 6],
                         titles=titles)  # fmt: skip
    assert names == ["o/imatinib_mesylate.sdf", "o/_x_y.sdf", "o/a.sdf", "o/咖啡因.sdf",
                     "o/CON_.sdf", f"o/{'x' * 100}.sdf"]  # fmt: skip
    with pytest.raises(ValueError, match=r"names o/a\.sdf for both"):
        output_names("o/{title}.sdf", ["a.sdf"] * 2, records=[1, 2], titles=["", None])


def test_prep_of_many_records_writes_one_file_each(tmp_path, library, capsys):
    out = tmp_path / "p_{record}.pdb"
    assert (
        main(["prep", str(library), "--select", "not element H", "-o", str(out), "--no-progress"])
        == 1
    )
    _bad_record_line(capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.glob("p_*")) == ["p_1.pdb", "p_3.pdb"]


def test_torsions_lists_each_record_and_reports_the_bad_one(library, capsys):
    assert main(["torsions", str(library)]) == 1
    captured = capsys.readouterr()
    titles = [line for line in captured.out.splitlines() if line.startswith("#")]
    assert len(titles) == 2
    assert "record 1 (ZINC03814457)" in titles[0] and "record 3 (ZINC03814460)" in titles[1]
    _bad_record_line(captured.err)


def test_set_turns_each_record(tmp_path, library, capsys):
    out = tmp_path / "set_{index}.sdf"
    argv = ["set", str(library), "--torsion", "0 1 3 4", "--angle", "60", "-o", str(out)]
    assert main([*argv, "--no-progress"]) == 1
    err = capsys.readouterr().err
    _bad_record_line(err)
    assert "record 3" in err  # its atoms 0 1 3 4 are not a torsion: that task fails alone
    (turned,) = _records(tmp_path / "set_0.sdf")
    xyz = turned.GetConformer().GetPositions()[None] / 10.0
    # the SD file keeps 1e-4 Angstrom: a few thousandths of a degree
    assert tk.compute_dihedrals(xyz, [[0, 1, 3, 4]])[0, 0] == pytest.approx(60.0, abs=0.01)


def test_sample_chains_are_the_runs_of_the_spawned_seeds(tmp_path, data_dir, capsys):
    from torsionkit.sampling import MonteCarlo, SingleTorsion

    pdb = str(data_dir / "dipeptide.pdb")
    out, log = tmp_path / "c{chain}.xtc", tmp_path / "c{chain}.csv"
    argv = ["sample", pdb, "-o", str(out), "--log", str(log), "--chains", "2"]
    assert main([*argv, "--steps", "1000", "--stride", "100", "--seed", "5", *STERIC]) == 0
    frame = load_quietly(pdb)
    mol = tk.Molecule.from_trajectory(frame)
    for i, child in enumerate(np.random.SeedSequence(5).spawn(2)):
        alone = MonteCarlo(
            mol, forcefield=tk.ForceField.steric(mol), seed=child, moves=[SingleTorsion()]
        ).run(frame, n_steps=1000, stride=100, progress=False)
        written = load_quietly(str(tmp_path / f"c{i}.xtc"), top=pdb)
        np.testing.assert_allclose(written.xyz, alone.trajectory.xyz, atol=1e-3)
        logged = np.loadtxt(tmp_path / f"c{i}.csv", delimiter=",", skiprows=1, ndmin=2)
        np.testing.assert_allclose(logged[:, 1], alone.energies, rtol=1e-6)


@pytest.mark.parametrize("suffix", [".npz", ""])  # "": numpy names the files ck0.npz, ...
def test_sample_chains_with_checkpoints_run_alone_and_restart(tmp_path, data_dir, capsys, suffix):
    pdb = str(data_dir / "dipeptide.pdb")
    run = ["sample", pdb, "--chains", "2", "--stride", "100", "--seed", "4", *STERIC]

    def frames(name):
        return [load_quietly(str(tmp_path / name.format(i)), top=pdb).xyz for i in (0, 1)]

    assert main([*run, "-o", str(tmp_path / "par{chain}.xtc"), "--steps", "1000"]) == 0
    ckpt = str(tmp_path / f"ck{{chain}}{suffix}")
    assert main([*run, "-o", str(tmp_path / "half{chain}.xtc"), "--steps", "500",
                 "--checkpoint", ckpt]) == 0  # fmt: skip
    # as if stopped before chain 1 began: it starts from its seed on restart
    (tmp_path / "ck1.npz").unlink()
    rest = str(tmp_path / "rest{chain}.xtc")
    argv = [*run, "-o", rest, "--steps", "1000", "--checkpoint", ckpt, "--restart", ckpt]
    assert main(argv) == 0
    whole, half, rest = frames("par{}.xtc"), frames("half{}.xtc"), frames("rest{}.xtc")
    np.testing.assert_array_equal(half[0], whole[0][:5])  # alone = the parallel chain
    np.testing.assert_array_equal(rest[0], whole[0][5:])  # continued from its checkpoint
    np.testing.assert_array_equal(rest[1], whole[1])  # begun on restart
    capsys.readouterr()
    # both checkpoints at the end now: nothing left to do is an error, as for one chain
    argv = [*run, "-o", str(tmp_path / "x{chain}.xtc"), "--steps", "1000", "--restart", ckpt]
    assert main(argv) == 2
    assert "nothing is left to do" in capsys.readouterr().err
    assert not list(tmp_path.glob("x*"))


def test_sample_chains_of_each_record_in_a_batch(tmp_path, library, capsys):
    out = tmp_path / "r{record}_c{chain}.sdf"
    argv = ["sample", str(library), "-o", str(out), "--chains", "2", "--steps", "200"]
    assert main([*argv, "--stride", "100", *STERIC]) == 1
    names = sorted(p.name for p in tmp_path.glob("r*_c*.sdf"))
    assert names == ["r1_c0.sdf", "r1_c1.sdf", "r3_c0.sdf", "r3_c1.sdf"]
    assert all(len(_records(tmp_path / n)) == 2 for n in names)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["sample", "DIP", "-o", "c.xtc", "--chains", "2"], "each of the 2 chains"),
        (["sample", "DIP", "-o", "c{chain}.xtc"], "it is for --chains K > 1"),
        (["sample", "DIP", "-o", "c{chain}.xtc", "--chains", "0"], "at least 1"),
        (["sample", "DIP", "-o", "c{chain}.xtc", "--chains", "2", "--checkpoint", "k{chain}.npz"],
         "needs --seed"),
        (["sample", "DIP", "-o", "c{chain}.xtc", "--chains", "2", "--checkpoint", "k.npz",
          "--seed", "1"], "--checkpoint 'k.npz' would be written by each of the 2 chains"),
        (["sample", "DIP", "-o", "c{chain}.xtc", "--chains", "2", "--restart", "k{chain}.npz",
          "--seed", "1"], "does not exist"),
        (["sample", "DIP", "-o", "c{chain}.xtc", "--chains", "2", "--temperatures", "300", "400"],
         "replica exchange"),
        (["dihedrals", IBUPROFEN, IBUPROFEN, "--rotatable", "-o", "d.csv"], "not concatenated"),
        (["prep", IBUPROFEN, "--make-whole", "-o", "p.sdf"], "periodic box"),
        (["prep", IBUPROFEN, "--select", "name XX", "-o", "p.sdf"], "matches no atom"),
        (["dihedrals", IBUPROFEN, "--torsion", "0 1 2 99", "-o", "d.csv"], "has 33 atoms"),
        (["conformers", IBUPROFEN, IBUPROFEN, "-o", "c_{stem}.sdf"], "writes one file"),
        (["conformers", IBUPROFEN, "-o", "c_{index}.sdf"], "writes one file"),
        (["scan", IBUPROFEN, IBUPROFEN, "--torsion", "0 1 3 4", "--csv", "t_{index}.txt"],
         "writes CSV: end it in .csv"),
        (["sample", IBUPROFEN, IBUPROFEN, "-o", "s_{index}.xtc", "--log", "s_{index}.xtc"],
         "-o and --log name one file, s_0.xtc, for input"),
        (["prep", "DIP", "DIP", "--each", "-o", "p_{index}.sdf"],
         "mdtraj cannot write format '.sdf'"),
        (["sample", "DIP", "DIP", "--forcefield", "mmff94", "-o", "s_{index}.xtc"],
         "dipeptide.pdb': --forcefield mmff94 needs the bond orders and charges"),
    ],
)  # fmt: skip
def test_molecule_and_chain_errors_are_one_line(tmp_path, data_dir, argv, message):
    argv = [str(data_dir / "dipeptide.pdb") if a == "DIP" else a for a in argv]
    code, _, err = run_cli(*argv, cwd=tmp_path)
    assert code == 2 and message in one_error_line(err)
    assert not list(tmp_path.iterdir())


def _single_record_inputs(folder):
    """A drawing whose header says 3D, boronic acid (no MMFF94 types), a gzipped SDF."""
    from rdkit.Chem import AllChem

    folder.mkdir()
    drawing = Chem.AddHs(Chem.MolFromSmiles("CCCCO"))
    AllChem.Compute2DCoords(drawing)
    drawing.GetConformer().Set3D(True)
    Chem.MolToMolFile(drawing, str(folder / "drawing.sdf"))
    boronic = Chem.AddHs(Chem.MolFromSmiles("CCB(O)O"))
    AllChem.EmbedMolecule(boronic, randomSeed=1)
    Chem.MolToMolFile(boronic, str(folder / "boronic.sdf"))
    (folder / "packed.sdf.gz").write_bytes(gzip.compress(Path(IBUPROFEN).read_bytes()))
    (folder / "PACKED.SDF.GZ").write_bytes((folder / "packed.sdf.gz").read_bytes())
    return folder


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["conformers", "IN/drawing.sdf", "-o", "c.sdf"], "IN/drawing.sdf: conformer 0 is 2D"),
        (["sample", "IN/drawing.sdf", "-o", "s.sdf", "--steps", "100"],
         "IN/drawing.sdf: conformer 0 is 2D"),
        (["conformers", "IN/boronic.sdf", "-o", "c.sdf"], "--forcefield steric on the command"),
        (["sample", "DIP", "-o", "s.xtc", "--forcefield", "mmff94", "--steps", "100"],
         "--forcefield mmff94 needs the bond orders and charges of a molecule file"),
        (["conformers", IBUPROFEN, "-o", "c.mol"], "mdtraj cannot write format '.mol'; it writes"),
        (["scan", IBUPROFEN, "--torsion", "0 1 3 4", "-o", "c.mol"],
         "; and .sdf (molecules, through RDKit)"),
        (["sample", IBUPROFEN, "-o", "c.mol", "--steps", "100"],
         "; and .sdf (molecules, through RDKit)"),
        (["conformers", "IN/packed.sdf.gz", "-o", "c.sdf"],
         "molecule files are read uncompressed (through RDKit); decompress it first"),
        (["conformers", "IN/PACKED.SDF.GZ", "-o", "c.sdf"], "decompress it first"),
        (["conformers", "IN/packed.sdf.gz", IBUPROFEN, "-o", "c.sdf"], "decompress it first"),
    ],
)  # fmt: skip
def test_single_molecule_errors_name_the_file_and_the_option(tmp_path, data_dir, argv, message):
    inputs = _single_record_inputs(tmp_path.parent / f"{tmp_path.name}_inputs")
    argv = [str(data_dir / "dipeptide.pdb") if a == "DIP" else a.replace("IN", str(inputs))
            for a in argv]  # fmt: skip
    code, _, err = run_cli(*argv, cwd=tmp_path)
    assert code == 2 and message.replace("IN", str(inputs)) in one_error_line(err)
    assert not list(tmp_path.iterdir())


def test_one_conformer_is_one(tmp_path, capsys):
    out = tmp_path / "c.sdf"
    caffeine = str(DATA / "ligands" / "caffeine.sdf")
    assert main(["conformers", caffeine, "-o", str(out), "-n", "3", "--no-progress"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(_records(out)) == 1  # its rotors are methyls: one conformer
    assert lines[0].startswith("1 conformer from ") and ", energy " in lines[0]
    assert lines[-1] == f"wrote 1 conformer to {out}"
