"""The io layer: topology formats (PSF, prmtop), one writer for every command, format rules."""

from __future__ import annotations

import shutil

import mdtraj as md
import numpy as np
import pytest

import torsionkit as tk

from conftest import DATA, load_quietly as load, run_cli as cli, one_error_line  # isort: skip
from torsionkit.io import (
    ChunkWriter,
    check_input_format,
    check_output_format,
    check_topology_format,
    load_topology,
)

PSF, DCD = DATA / "adk4.psf", DATA / "adk4.dcd"
PRMTOP, NC = DATA / "ddwei.prmtop", DATA / "ddwei.nc"
PROTEIN, PROTEIN_XTC = DATA / "protein.pdb", DATA / "protein.xtc"
SOLVATED, SOLVATED_XTC = DATA / "solvated.pdb", DATA / "solvated.xtc"
DIPEPTIDE = DATA / "dipeptide.pdb"


# ------------------------------------------------------------------ checks


@pytest.mark.parametrize(
    "name",
    ["adk4.psf", "ddwei.prmtop", "x.parm7", "x.prm7", "x.gro", "x.mol2", "x.pdb", "x.pdb.gz",
     "x.cif", "x.pdbx", "x.h5"],
)  # fmt: skip
def test_every_topology_format_of_mdtraj_is_accepted(tmp_path, name):
    path = DATA / name if (DATA / name).exists() else tmp_path / name
    path.touch()
    assert check_topology_format(path) == md.core.trajectory._get_extension(str(path))


def test_topology_check_refuses_coordinate_only_formats(tmp_path):
    path = tmp_path / "t.xtc"
    path.touch()
    with pytest.raises(ValueError, match=r"mdtraj reads no topology from '\.xtc'.*\.psf"):
        check_topology_format(path)
    with pytest.raises(ValueError, match="topology without coordinates"):
        check_input_format(PSF)


def test_topology_files_load_as_mdtraj_reads_them():
    for top, traj in ((PSF, DCD), (PRMTOP, NC)):
        ref = load(traj, top=top)
        topology = load_topology(traj, top)
        assert topology == ref.topology
        assert topology.n_bonds == ref.topology.n_bonds > 0


def test_a_top_of_other_atoms_beside_a_file_with_its_own_is_refused(tmp_path):
    """mdtraj ignores top= for a PDB; a top of another atom count is named instead."""
    dipeptide, peptide = DATA / "dipeptide.pdb", DATA / "peptide.pdb"
    assert load_topology(dipeptide, dipeptide) == load(dipeptide).topology  # the same atoms
    with pytest.raises(
        ValueError,
        match=r"top '.*peptide\.pdb' has 140 atoms but input "
        r"'.*dipeptide\.pdb' has 22 \(and a topology of its own",
    ):
        load_topology(dipeptide, peptide)
    out = tmp_path / "x.pdb"
    argv = ["set", str(dipeptide), "--top", str(peptide), "--torsion", "4 6 8 14", "--angle",
            "60", "-o", str(out)]  # fmt: skip
    code, _, err = cli(*argv)
    assert code == 2 and "has 140 atoms but input" in one_error_line(err)
    assert not out.exists()


# ------------------------------------------------------------------ PSF + DCD, prmtop + NetCDF


@pytest.mark.parametrize(("top", "traj"), [(PSF, DCD), (PRMTOP, NC)])
def test_prep_with_psf_and_prmtop(tmp_path, top, traj):
    out = tmp_path / "ca.dcd"
    code, stdout, stderr = cli("prep", traj, "--top", top, "-o", out, "--select", "name CA")
    assert code == 0, stderr
    ref = load(traj, top=top)
    ca = ref.topology.select("name CA")
    got = load(out, top=ref.topology.subset(ca))
    np.testing.assert_allclose(got.xyz, ref.xyz[:, ca], atol=1e-5)
    # The DCD plugin's own chatter must not reach stdout: one summary line.
    assert "dcdplugin" not in stdout and len(stdout.splitlines()) == 1, stdout


@pytest.mark.parametrize(("top", "traj", "suffix"), [(PSF, DCD, ".dcd"), (PRMTOP, NC, ".ncdf")])
def test_dihedrals_with_psf_and_prmtop(tmp_path, top, traj, suffix):
    copy = tmp_path / f"x{suffix}"
    shutil.copy(traj, copy)
    out = tmp_path / "t.csv"
    code, _, stderr = cli("dihedrals", copy, "--top", top, "--named", "phi,psi", "-o", out)
    assert code == 0, stderr
    ref = load(traj, top=top)
    phi = np.degrees(md.compute_phi(ref)[1])
    table = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    np.testing.assert_allclose(table[:, 1 : 1 + phi.shape[1]], phi, atol=1e-3)


@pytest.mark.parametrize(("top", "traj"), [(PSF, DCD), (PRMTOP, NC)])
def test_set_with_psf_and_prmtop(tmp_path, top, traj):
    ref = load(traj, top=top)
    quartet = md.compute_phi(ref)[0][0]
    out = tmp_path / "set.nc"
    code, _, stderr = cli(
        "set", traj, "--top", top, "--torsion", " ".join(map(str, quartet)), "--angle", "60",
        "-o", out,
    )  # fmt: skip
    assert code == 0, stderr
    got = load(out, top=ref.topology)
    assert got.n_frames == ref.n_frames
    np.testing.assert_allclose(md.compute_dihedrals(got, [quartet]), np.radians(60.0), atol=1e-3)


@pytest.mark.parametrize(("top", "traj"), [(PSF, DCD), (PRMTOP, NC)])
def test_sample_with_psf_and_prmtop(tmp_path, top, traj):
    out = tmp_path / "s.dcd"
    code, _, stderr = cli(
        "sample", traj, "--top", top, "-o", out, "--steps", "40", "--stride", "20", "--seed", "0",
        "--no-progress",
    )  # fmt: skip
    assert code == 0, stderr
    assert load(out, top=load_topology(traj, top)).n_frames == 2


# ------------------------------------------------------------------ one writer, one rule set


def test_lammpstrj_written_by_prep_and_sample_with_the_same_rule(tmp_path):
    # With a box, prep streams LAMMPS frames; mdtraj reads them back.
    out = tmp_path / "run.lammpstrj"
    code, _, stderr = cli("prep", SOLVATED_XTC, "--top", SOLVATED, "-o", out, "--frames", "0:3")
    assert code == 0, stderr
    ref = load(SOLVATED_XTC, top=SOLVATED)[:3]
    got = load(out, top=ref.topology)
    np.testing.assert_allclose(got.xyz, ref.xyz, atol=1e-3)
    # Without a box, both commands refuse for the same reason, before writing.
    reasons = []
    for argv in (
        ["prep", PROTEIN_XTC, "--top", PROTEIN, "-o", tmp_path / "p.lammpstrj"],
        ["sample", DIPEPTIDE, "-o", tmp_path / "s.lammpstrj", "--steps", "20", "--no-progress"],
    ):
        code, _, stderr = cli(*argv)
        assert code == 2
        reasons.append(one_error_line(stderr).split(": ", 3)[-1])
    assert reasons[0] == reasons[1]
    assert "needs a periodic cell" in reasons[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.lammpstrj"]


def test_sample_writes_lammpstrj_through_the_writer_when_frames_have_a_box(tmp_path):
    # The one writer takes boxed frames from any caller, the sampler's reporter included.
    ref = load(NC, top=PRMTOP)
    path = tmp_path / "w.lammpstrj"
    with ChunkWriter(path) as writer:
        writer.write(ref)
    got = load(path, top=ref.topology)
    np.testing.assert_allclose(got.xyz, ref.xyz, atol=1e-3)
    np.testing.assert_allclose(got.unitcell_lengths, ref.unitcell_lengths, rtol=1e-5)


def test_restart_format_holds_one_frame_everywhere(tmp_path):
    one = tmp_path / "one.rst7"
    summary = tk.prep(PROTEIN_XTC, one, top=PROTEIN, frames="0:1")
    assert summary.n_frames_out == 1 and load(one, top=PROTEIN).n_frames == 1
    many = tmp_path / "many.rst7"
    with pytest.raises(ValueError, match="holds one frame"):
        tk.prep(PROTEIN_XTC, many, top=PROTEIN, frames="0:3")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.rst7"]
    with pytest.raises(ValueError, match="holds one frame"):
        check_output_format(many, n_frames=2)


def test_output_format_rules_are_one_table():
    with pytest.raises(ValueError, match=r"mdtraj cannot write format '\.abc'"):
        check_output_format("x.abc")
    with pytest.raises(ValueError, match="periodic cell"):
        check_output_format("x.dtr", has_box=False)
    assert check_output_format("x.lammpstrj", has_box=True) == ".lammpstrj"
    assert check_output_format("x.pdb.gz") == ".pdb.gz"


def test_sampler_and_prep_write_the_same_bytes_for_the_same_frames(tmp_path):
    from torsionkit.sampling import TrajectoryWriter

    ref = load(DIPEPTIDE)
    frames = md.join([ref] * 3)
    frames.time = np.arange(3, dtype=np.float64)
    a, b = tmp_path / "a.dcd", tmp_path / "b.dcd"
    with ChunkWriter(a) as writer:
        writer.write(frames)
    reporter = TrajectoryWriter(b, ref.topology)
    reporter.write(frames.xyz, np.arange(3))
    reporter.close()
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize("ext", [".xtc", ".trr", ".dcd", ".nc"])
def test_bytes_do_not_depend_on_how_frames_are_cut_into_chunks(tmp_path, ext):
    frames = load(PROTEIN_XTC, top=PROTEIN)[:6]
    outputs = []
    for name, cuts in (("one", [6]), ("two", [2, 4]), ("three", [1, 1, 4])):
        path = tmp_path / f"{name}{ext}"
        with ChunkWriter(path) as writer:
            start = 0
            for n in cuts:
                writer.write(frames[start : start + n])
                start += n
        outputs.append(path.read_bytes())
    assert outputs[0] == outputs[1] == outputs[2]


@pytest.mark.parametrize("ext", [".dcd", ".nc"])
def test_headers_carry_no_date_host_or_stray_bytes(tmp_path, ext, monkeypatch):
    # mdtraj writes the date (and for NetCDF the host name) into these headers,
    # and VMD's DCD writer leaves uninitialised bytes after it.
    import datetime
    import socket

    frames = load(PROTEIN_XTC, top=PROTEIN)[:3]
    outputs = []
    for i, host in enumerate(("one", "two")):
        monkeypatch.setattr(socket, "gethostname", lambda host=host: host)
        path = tmp_path / f"{i}{ext}"
        with ChunkWriter(path) as writer:
            writer.write(frames)
        outputs.append(path.read_bytes())
    assert outputs[0] == outputs[1]
    assert str(datetime.date.today().year).encode() not in outputs[0][:2000]
    back = load(tmp_path / f"0{ext}", top=PROTEIN)
    np.testing.assert_allclose(back.xyz, frames.xyz, atol=1e-3)
