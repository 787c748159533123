"""prep and dihedral_table on the bundled trajectories, against plain mdtraj."""

from __future__ import annotations

import warnings

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import torsionkit as tk
from conftest import DATA
from torsionkit.io.stream import iter_chunks, load_topology
from torsionkit.prep import parse_frames, select_atoms

NMR = DATA / "nmr_ensemble.pdb"
SOLVATED = DATA / "solvated.pdb"
SOLVATED_XTC = DATA / "solvated.xtc"
PROTEIN = DATA / "protein.pdb"
PROTEIN_XTC = DATA / "protein.xtc"
TRUNCATED = DATA / "truncated.pdb"
MALFORMED = DATA / "malformed.pdb"
DIPEPTIDE = DATA / "dipeptide.pdb"


def load(*args, **kwargs) -> md.Trajectory:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return md.load(*args, **kwargs)


@pytest.fixture(scope="module")
def nmr():
    return load(NMR)


@pytest.fixture(scope="module")
def protein():
    return load(PROTEIN_XTC, top=PROTEIN)


def line_number(path, predicate) -> int:
    """1-based number of the first line of `path` for which `predicate` holds."""
    with open(path) as handle:
        for number, line in enumerate(handle, start=1):
            if predicate(line):
                return number
    raise AssertionError("no such line")


# ------------------------------------------------------------------ reading


@pytest.mark.parametrize("chunk", [1, 5, 24, 1000])
def test_streamed_pdb_models_are_mdtrajs_bit_for_bit(nmr, chunk):
    topology = load_topology(NMR)
    chunks = list(iter_chunks(NMR, topology, chunk))
    assert [c.n_frames for c in chunks[:-1]] == [chunk] * (len(chunks) - 1)
    xyz = np.concatenate([c.xyz for c in chunks])
    np.testing.assert_array_equal(xyz, nmr.xyz)
    assert topology == nmr.topology


def test_streamed_pdb_keeps_box_and_bonds():
    ref = load(SOLVATED)
    (chunk,) = iter_chunks(SOLVATED, load_topology(SOLVATED), 10)
    np.testing.assert_array_equal(chunk.xyz, ref.xyz)
    np.testing.assert_allclose(chunk.unitcell_lengths, ref.unitcell_lengths)
    np.testing.assert_allclose(chunk.unitcell_angles, ref.unitcell_angles)
    assert chunk.topology.n_bonds == ref.topology.n_bonds


def test_truncated_pdb_names_the_cut_line(tmp_path):
    cut = line_number(TRUNCATED, lambda s: s.startswith("ATOM") and len(s.rstrip("\n")) < 54)
    out = tmp_path / "out.xtc"
    with pytest.raises(ValueError, match=rf"truncated\.pdb, line {cut}: ATOM record is truncated"):
        tk.prep(TRUNCATED, out)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_malformed_pdb_names_the_line(tmp_path):
    bad = line_number(MALFORMED, lambda s: s.startswith("ATOM") and "x.xxx" in s)
    with pytest.raises(ValueError, match=rf"malformed\.pdb, line {bad}: .*x coordinate"):
        tk.prep(MALFORMED, tmp_path / "out.dcd")
    assert list(tmp_path.iterdir()) == []


def corrupt_model(tmp_path, model: int, how: str):
    """A copy of the NMR ensemble with model `model` broken; returns (path, line)."""
    lines = NMR.read_text().splitlines(keepends=True)
    starts = [i for i, s in enumerate(lines) if s.startswith("MODEL")]
    first_atom = next(i for i in range(starts[model - 1], len(lines)) if lines[i][:4] == "ATOM")
    if how == "coordinates":
        s = lines[first_atom]
        lines[first_atom] = s[:38] + "  abc.de" + s[46:]
    else:  # drop the atom line
        del lines[first_atom]
    path = tmp_path / "broken.pdb"
    path.write_text("".join(lines))
    return path, first_atom + 1


def test_error_in_a_late_model_leaves_the_old_output_untouched(tmp_path):
    broken, line = corrupt_model(tmp_path, 3, "coordinates")
    out = tmp_path / "out.pdb"
    out.write_text("previous result\n")
    with pytest.raises(ValueError, match=rf"broken\.pdb, line {line}: .*y coordinate"):
        tk.prep(broken, out, chunk=1)  # models 1 and 2 are written before model 3 fails
    assert out.read_text() == "previous result\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.pdb", "out.pdb"]


def test_model_with_missing_atom_is_named(tmp_path):
    broken, _ = corrupt_model(tmp_path, 4, "drop")
    with pytest.raises(ValueError, match=r"model 4 has 391 atoms, model 1 has 392"):
        tk.prep(broken, tmp_path / "out.xtc")
    assert not (tmp_path / "out.xtc").exists()


# ------------------------------------------------------------------ pipeline


def test_nmr_ensemble_round_trip_in_chunks(tmp_path, nmr):
    out = tmp_path / "nmr.dcd"
    summary = tk.prep(NMR, out, chunk=5)
    assert (summary.n_frames_in, summary.n_frames_out, summary.n_chunks) == (24, 24, 5)
    assert summary.n_atoms_in == summary.n_atoms_out == 392
    assert "read 24 frames x 392 atoms" in str(summary)
    got = load(out, top=NMR)
    np.testing.assert_allclose(got.xyz, nmr.xyz, atol=2e-6)


def test_nmr_ensemble_to_multimodel_pdb(tmp_path, nmr):
    out = tmp_path / "ca.pdb"
    tk.prep(NMR, out, select="name CA", chunk=7)
    got = load(out)
    ref = nmr.atom_slice(nmr.topology.select("name CA"))
    assert got.n_frames == 24 and got.n_atoms == ref.n_atoms
    np.testing.assert_allclose(got.xyz, ref.xyz, atol=6e-5)  # PDB keeps 0.001 A


def test_single_frame_pdb_has_no_model_record(tmp_path):
    out = tmp_path / "one.pdb"
    tk.prep(NMR, out, frames="3:4")
    assert not any(s.startswith("MODEL") for s in out.read_text().splitlines())
    np.testing.assert_allclose(load(out).xyz, load(NMR).xyz[3:4], atol=6e-5)


def test_strip_solvent_gives_remove_solvent_atoms(tmp_path):
    full = load(SOLVATED_XTC, top=SOLVATED)
    ref = full.remove_solvent()
    out = tmp_path / "dry.pdb"
    summary = tk.prep(SOLVATED_XTC, out, top=SOLVATED, strip_solvent=True, chunk=3)
    got = load(out)
    assert summary.n_atoms_in == 5827 and summary.n_atoms_out == ref.n_atoms
    assert [(a.name, str(a.residue)) for a in got.topology.atoms] == [
        (a.name, str(a.residue)) for a in ref.topology.atoms
    ]
    np.testing.assert_allclose(got.xyz, ref.xyz, atol=6e-5)


def test_strip_solvent_on_the_pdb_itself():
    topology = load_topology(SOLVATED)
    kept = select_atoms(topology, strip_solvent=True)
    ref = load(SOLVATED).remove_solvent()
    assert kept.size == ref.n_atoms
    assert [topology.atom(i).name for i in kept] == [a.name for a in ref.topology.atoms]


def test_make_whole_and_superpose_match_mdtraj(tmp_path):
    full = load(SOLVATED_XTC, top=SOLVATED)
    ref = full.make_molecules_whole()
    ca = ref.topology.select("name CA")
    ref.superpose(ref, 0, atom_indices=ca)
    solute = ref.topology.select("not water")
    out = tmp_path / "whole.dcd"
    tk.prep(
        SOLVATED_XTC,
        out,
        top=SOLVATED,
        make_whole=True,
        superpose="name CA",
        select="not water",
        chunk=4,
    )
    got = load(out, top=ref.atom_slice(solute))
    np.testing.assert_allclose(got.xyz, ref.xyz[:, solute], atol=2e-5)


@pytest.mark.parametrize("select", [None, "not element H", "name N"])
def test_superpose_onto_a_reference_file(tmp_path, protein, select):
    ca = protein.topology.select("name CA")
    ref = load(PROTEIN)
    expected = protein[:].superpose(ref, 0, atom_indices=ca)  # superpose is in place
    if select is not None:  # fitted atoms kept (sliced first) or not kept
        expected = expected.atom_slice(protein.topology.select(select))
    out = tmp_path / "fit.dcd"
    tk.prep(
        PROTEIN_XTC,
        out,
        top=PROTEIN,
        select=select,
        superpose="name CA",
        reference=PROTEIN,
        chunk=30,
    )
    got = load(out, top=expected)
    np.testing.assert_allclose(got.xyz, expected.xyz, atol=2e-5)


def test_superpose_onto_a_reference_of_the_solute_alone(tmp_path):
    # As gmx trjconv or MDAnalysis align: the reference holds the solute only;
    # the superposed selection picks the same atoms in both.
    solvated = md.load(str(SOLVATED_XTC), top=str(SOLVATED))
    reference = md.load(str(SOLVATED)).remove_solvent()
    reference.save(str(tmp_path / "solute.pdb"))
    reference = load(tmp_path / "solute.pdb")
    ca = solvated.topology.select("name CA")
    expected = solvated[:].superpose(
        reference, 0, atom_indices=ca, ref_atom_indices=reference.topology.select("name CA")
    )
    expected = expected.remove_solvent()  # fmt: skip
    out = tmp_path / "fit.xtc"
    tk.prep(SOLVATED_XTC, out, top=SOLVATED, strip_solvent=True, superpose="name CA",
            reference=tmp_path / "solute.pdb")  # fmt: skip
    got = load(out, top=expected)
    assert reference.n_atoms < solvated.n_atoms and got.n_atoms == expected.n_atoms
    np.testing.assert_allclose(got.xyz, expected.xyz, atol=2e-3)  # XTC keeps 1e-3 nm


def test_concatenation_frames_stride_select_hydrogens(tmp_path, protein):
    both = md.join([protein, protein])
    keep = both.topology.select("protein and not element H")
    expected = both[10:150:3].atom_slice(keep)
    out = tmp_path / "sub.dcd"
    summary = tk.prep(
        [PROTEIN_XTC, PROTEIN_XTC],
        out,
        top=PROTEIN,
        select="protein",
        strip_hydrogens=True,
        frames="10:150",
        stride=3,
        chunk=25,
    )
    assert summary.n_frames_out == expected.n_frames
    assert summary.n_atoms_out == expected.n_atoms
    # Reading stops at the end of the range: frame 150 is in the 7th chunk of 25.
    assert summary.n_frames_in == 150
    got = load(out, top=expected)
    np.testing.assert_allclose(got.xyz, expected.xyz, atol=2e-5)


@settings(max_examples=15, deadline=None)
@given(
    chunk=st.integers(1, 30),
    stride=st.integers(1, 7),
    start=st.integers(0, 30),
    length=st.one_of(st.none(), st.integers(1, 30)),
)
def test_output_does_not_depend_on_chunking(tmp_path_factory, chunk, stride, start, length):
    nmr = load(NMR)
    stop = None if length is None else start + length
    expected = md.join([nmr, nmr])[start:stop:stride]
    out = tmp_path_factory.mktemp("chunks") / "out.dcd"
    if expected.n_frames == 0:
        with pytest.raises(ValueError, match="no frame selected"):
            tk.prep([NMR, NMR], out, chunk=chunk, stride=stride, frames=(start, stop))
        assert not out.exists()
        return
    summary = tk.prep([NMR, NMR], out, chunk=chunk, stride=stride, frames=(start, stop))
    assert summary.n_frames_out == expected.n_frames
    np.testing.assert_allclose(load(out, top=NMR).xyz, expected.xyz, atol=2e-6)


# ------------------------------------------------------------------ bad input


def test_atom_count_mismatch_is_named(tmp_path):
    out = tmp_path / "out.xtc"
    with pytest.raises(
        ValueError, match=r"protein\.xtc has 3341 atoms per frame, the topology has 5827"
    ):
        tk.prep(PROTEIN_XTC, out, top=SOLVATED)
    assert not out.exists()


def test_empty_and_invalid_selections(tmp_path):
    with pytest.raises(ValueError, match=r"select 'resname XYZ' matches no atom of .*protein\.pdb"):
        tk.prep(PROTEIN, tmp_path / "a.xtc", select="resname XYZ")
    with pytest.raises(ValueError, match=r"not a valid mdtraj selection"):
        tk.prep(PROTEIN, tmp_path / "a.xtc", select="name CA and")
    with pytest.raises(ValueError, match=r"no atom .* is left after select='water'"):
        tk.prep(SOLVATED, tmp_path / "a.xtc", select="water", strip_solvent=True)
    # A superposition's selection is named as such, not as `select`.
    with pytest.raises(ValueError, match=r"^superpose 'resname XYZ' matches no atom"):
        tk.prep(PROTEIN, tmp_path / "a.xtc", superpose="resname XYZ")
    assert list(tmp_path.iterdir()) == []


def test_disagreeing_topologies(tmp_path):
    with pytest.raises(ValueError, match=r"topologies disagree: .*nmr_ensemble\.pdb has 392 atoms"):
        tk.prep([PROTEIN, NMR], tmp_path / "a.xtc")
    # Same atom count, one atom renamed: the message names that atom.
    lines = DIPEPTIDE.read_text().splitlines(keepends=True)
    atom_lines = [i for i, line in enumerate(lines) if line[:6] in ("ATOM  ", "HETATM")]
    lines[atom_lines[5]] = lines[atom_lines[5]][:12] + " XX " + lines[atom_lines[5]][16:]
    other = tmp_path / "renamed.pdb"
    other.write_text("".join(lines))
    with pytest.raises(ValueError, match=r"disagree at atom 5: 5 \(.*\) in .*, 5 \(XX, "):
        tk.prep([DIPEPTIDE, other], tmp_path / "a.xtc")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["renamed.pdb"]


def test_missing_and_unknown_files(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"input '.*nope\.pdb' does not exist"):
        tk.prep(tmp_path / "nope.pdb", tmp_path / "a.xtc")
    junk = tmp_path / "x.foo"
    junk.write_text("1 2 3\n")
    with pytest.raises(ValueError, match=r"unknown format '\.foo'"):
        tk.prep(junk, tmp_path / "a.xtc")
    with pytest.raises(ValueError, match=r"mdtraj cannot write format '\.bar'"):
        tk.prep(PROTEIN, tmp_path / "a.bar")
    with pytest.raises(ValueError, match=r"holds no topology"):
        tk.prep(PROTEIN_XTC, tmp_path / "a.xtc")
    with pytest.raises(FileNotFoundError, match="output directory"):
        tk.prep(PROTEIN, tmp_path / "missing" / "a.xtc")
    with pytest.raises(ValueError, match="needs a periodic box"):
        tk.prep(PROTEIN, tmp_path / "a.xtc", make_whole=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.foo"]


def test_cut_binary_and_gro_files_are_named(tmp_path):
    # mdtraj raises RuntimeError (XTC, TRR) or a bare Exception (GRO) here.
    cut_xtc = tmp_path / "cut.xtc"
    cut_xtc.write_bytes(PROTEIN_XTC.read_bytes()[:100_000])
    with pytest.raises(
        ValueError, match=r"cut\.xtc: cannot read the frames, .*truncated or corrupt"
    ):
        tk.prep(cut_xtc, tmp_path / "a.dcd", top=PROTEIN)
    gro = tmp_path / "one.gro"
    tk.prep(PROTEIN, gro)
    cut_gro = tmp_path / "cut.gro"
    cut_gro.write_text("".join(gro.read_text().splitlines(keepends=True)[:100]))
    with pytest.raises(ValueError, match=r"input '.*cut\.gro': cannot read its topology"):
        tk.prep(cut_gro, tmp_path / "a.dcd")
    with pytest.raises(ValueError, match=r"top '.*cut\.gro': cannot read its topology"):
        tk.prep(PROTEIN_XTC, tmp_path / "a.dcd", top=cut_gro)
    assert not (tmp_path / "a.dcd").exists()


def test_bad_options():
    for frames, message in [
        ("1:2:3", "START:STOP"),
        ("a:b", "integers"),
        ("5:2", "before"),
        ("-3:", ">= 0"),
    ]:
        with pytest.raises(ValueError, match=message):
            parse_frames(frames)
    assert parse_frames(":7") == (0, 7) and parse_frames("4:") == (4, None)
    assert parse_frames(slice(2, 9)) == (2, 9)
    with pytest.raises(ValueError, match="stride must be at least 1, got 0"):
        tk.prep(PROTEIN, "x.xtc", stride=0)
    with pytest.raises(TypeError, match="chunk must be an integer, got float"):
        tk.prep(PROTEIN, "x.xtc", chunk=1.5)
    with pytest.raises(ValueError, match="reference is only used with superpose"):
        tk.prep(PROTEIN, "x.xtc", reference=PROTEIN)


# ------------------------------------------------------------------ dihedral tables


def residue_label(topology, name, quartets):
    return [f"{name}:{topology.atom(int(q[2])).residue}" for q in quartets]


def test_dihedral_table_matches_mdtraj(tmp_path, protein):
    out = tmp_path / "bb.csv"
    table = tk.dihedral_table(PROTEIN_XTC, out, top=PROTEIN, named="phi,psi,chi1", chunk=30)
    columns, labels = [], []
    for name, function in [
        ("phi", md.compute_phi),
        ("psi", md.compute_psi),
        ("chi1", md.compute_chi1),
    ]:
        quartets, radians = function(protein)
        columns.append(np.rad2deg(radians))
        labels += residue_label(protein.topology, name, quartets)
    expected = np.concatenate(columns, axis=1)
    assert table.labels == labels
    assert table.angles.shape == (100, len(labels))
    # mdtraj works in float32; the wrap at +-180 is compared as an angle difference.
    diff = (table.angles - expected + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(diff)) < 1e-3
    np.testing.assert_array_equal(table.frames, np.arange(100))
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    header = out.read_text().splitlines()[0].split(",")
    assert header == ["frame", *labels]
    np.testing.assert_array_equal(rows[:, 0], np.arange(100))
    np.testing.assert_allclose(rows[:, 1:], table.angles, atol=5e-5)
    np.testing.assert_array_equal(table["phi:ILE3"], table.angles[:, labels.index("phi:ILE3")])


def test_dihedral_table_of_two_chains_numbered_alike(tmp_path):
    # A dimer whose chains repeat the residue numbers: each label names its chain.
    pep = md.load(str(DATA / "peptide.pdb"))
    two = pep.stack(pep)
    two.xyz[:, pep.n_atoms :] += 3.0
    two.save(str(tmp_path / "two.pdb"))
    table = tk.dihedral_table(tmp_path / "two.pdb", named="phi")
    quartets, radians = md.compute_phi(md.load(str(tmp_path / "two.pdb")))
    half = residue_label(pep.topology, "phi", quartets[: len(quartets) // 2])
    assert table.labels == [f"phi:A:{r[4:]}" for r in half] + [f"phi:B:{r[4:]}" for r in half]
    np.testing.assert_array_equal(table.quartets, quartets)
    diff = (table.angles - np.rad2deg(radians) + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(diff)) < 1e-3


def test_dihedral_table_npz_on_nmr_ensemble(tmp_path, nmr):
    out = tmp_path / "omega.npz"
    table = tk.dihedral_table(NMR, out, named=["omega"], frames="2:20", stride=2, chunk=4)
    quartets, radians = md.compute_omega(nmr[2:20:2])
    with np.load(out) as data:
        np.testing.assert_array_equal(data["quartets"], quartets)
        np.testing.assert_array_equal(data["frames"], np.arange(2, 20, 2))
        assert list(data["labels"]) == residue_label(nmr.topology, "omega", quartets)
        diff = (data["angles"] - np.rad2deg(radians) + 180.0) % 360.0 - 180.0
        assert np.max(np.abs(diff)) < 1e-3
    assert len(table) == 9


def test_dihedral_table_of_given_and_rotatable_torsions(nmr):
    table = tk.dihedral_table(NMR, torsions=["0 1 2 3", "4 5 6 7, 1 2 3 4"])
    assert table.labels == ["torsion:0-1-2-3", "torsion:4-5-6-7", "torsion:1-2-3-4"]
    expected = np.rad2deg(md.compute_dihedrals(nmr, table.quartets))
    diff = (table.angles - expected + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(diff)) < 1e-3
    rot = tk.dihedral_table(DIPEPTIDE, rotatable=True)
    ts = tk.Molecule.from_trajectory(load(DIPEPTIDE)).rotatable_torsions()
    np.testing.assert_array_equal(rot.quartets, ts.quartets)
    assert rot.labels == list(ts.labels)


def test_dihedral_table_errors(tmp_path):
    with pytest.raises(ValueError, match="exactly one of named, rotatable or torsions"):
        tk.dihedral_table(NMR, named="phi", rotatable=True)
    with pytest.raises(ValueError, match="unknown named torsion 'chi9'"):
        tk.dihedral_table(NMR, named="phi,chi9")
    with pytest.raises(ValueError, match=r"must end in \.csv or \.npz"):
        tk.dihedral_table(NMR, tmp_path / "t.txt", named="phi")
    with pytest.raises(ValueError, match=r"four atom indices 'i j k l', got '1 2 3'"):
        tk.dihedral_table(NMR, torsions="1 2 3")
    with pytest.raises(ValueError, match="out of range for 392 atoms"):
        tk.dihedral_table(NMR, torsions=[[0, 1, 2, 400]], output=tmp_path / "t.csv")
    with pytest.raises(ValueError, match=r"truncated\.pdb, line \d+"):
        tk.dihedral_table(TRUNCATED, tmp_path / "t.csv", named="phi")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("named", ["phi,psi", "chi1", "phi,psi,chi1,chi2"])
def test_plots_are_written(tmp_path, named):
    pytest.importorskip("matplotlib")
    table = tk.dihedral_table(NMR, named=named)
    out = tmp_path / "plot.png"
    table.plot(out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["plot.png"]
