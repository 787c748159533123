"""Bad values and noisy readers: refused or silenced in the io layer, for every command."""

from __future__ import annotations

import gzip
import os
import shutil

import numpy as np
import pytest

import torsionkit as tk

from conftest import DATA, load_quietly as load, run_cli as cli, one_error_line as one_line  # isort: skip
from torsionkit.io import ChunkWriter, check_frames, iter_chunks, load_topology

DIPEPTIDE = DATA / "dipeptide.pdb"
PROTEIN, PROTEIN_XTC = DATA / "protein.pdb", DATA / "protein.xtc"
PSF, DCD = DATA / "adk4.psf", DATA / "adk4.dcd"
PRMTOP, NC = DATA / "ddwei.prmtop", DATA / "ddwei.nc"


# ------------------------------------------------------------------ non-finite input


@pytest.mark.parametrize("ext", [".dcd", ".nc", ".trr", ".h5"])
def test_non_finite_coordinates_are_refused_for_every_input_format(tmp_path, ext):
    traj = load(DCD, top=PSF)[:4]
    traj.xyz[2, 7, 1] = np.nan
    path = tmp_path / f"nan{ext}"
    traj.save(str(path))
    out = tmp_path / "out.xtc"
    with pytest.raises(ValueError, match=r"frame 2: atom 7 \(.*\) has non-finite coordinates"):
        tk.prep(path, out, top=PSF, chunk=3)
    assert not out.exists()
    code, _, stderr = cli(
        "dihedrals", path, "--top", PSF, "--named", "phi", "-o", tmp_path / "t.csv"
    )
    assert code == 2 and "non-finite" in one_line(stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]


# ------------------------------------------------------------------ values a format cannot hold


def test_xtc_overflow_is_refused_naming_frame_and_atom(tmp_path):
    traj = load(NC, top=PRMTOP)
    traj.xyz[1, 5, 0] = 3.0e6  # nm: XTC's integer packing overflows
    src = tmp_path / "big.nc"
    traj.save(str(src))
    out = tmp_path / "out.xtc"
    code, _, stderr = cli("prep", src, "--top", PRMTOP, "-o", out)
    line = one_line(stderr)
    assert code == 2
    assert "frame 1, atom 5" in line and "XTC" in line and "Internal overflow" not in stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.nc"]
    # The same frames go to a format that holds them.
    assert cli("prep", src, "--top", PRMTOP, "-o", tmp_path / "out.dcd")[0] == 0


def test_writer_refuses_before_writing_anything(tmp_path):
    traj = load(DIPEPTIDE)
    topology = traj.topology
    with pytest.raises(
        ValueError, match=r"frame 3, atom 2 \(H2, ACE1\) has coordinates out of range"
    ):
        far = traj.xyz.copy()
        far[0, 2, 1] = 2e4  # nm: more than a PDB column holds
        check_frames(far, "x.pdb", topology, first_frame=3)
    bad = traj.xyz.copy()
    bad[0, 2] = np.inf
    path = tmp_path / "w.dcd"
    writer = ChunkWriter(path)
    with pytest.raises(ValueError, match="non-finite"):
        writer.write_xyz(bad, topology)
    writer.abort()
    assert not path.exists()


# ------------------------------------------------------------------ noise


def test_dcd_reading_prints_nothing(tmp_path):
    code, stdout, stderr = cli(
        "dihedrals", DCD, "--top", PSF, "--named", "psi", "-o", tmp_path / "t.csv"
    )
    assert code == 0, stderr
    assert stdout.count("\n") == 1 and "dcdplugin" not in stdout + stderr
    assert stderr == ""


def test_netcdf_read_and_write_print_no_warning(tmp_path):
    code, stdout, stderr = cli("prep", NC, "--top", PRMTOP, "-o", tmp_path / "o.nc")
    assert code == 0 and stderr == "", stderr
    assert len(stdout.splitlines()) == 1


def test_missing_pytables_is_one_line(tmp_path):
    code, _, stderr = cli("prep", NC, "--top", PRMTOP, "-o", tmp_path / "x.h5", without=["tables"])
    assert code == 2 and "PyTables" in one_line(stderr)
    fake = tmp_path / "in.h5"
    fake.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(100))
    code, _, stderr = cli("prep", fake, "-o", tmp_path / "x.dcd", without=["tables"])
    assert code == 2 and "tables" in one_line(stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.h5"]


def test_mol2_topology_without_pandas_is_one_line(tmp_path):
    mol2 = tmp_path / "t.mol2"
    mol2.write_text("@<TRIPOS>MOLECULE\nx\n 1 0 0 0 0\nSMALL\nNO_CHARGES\n\n@<TRIPOS>ATOM\n")
    code, _, stderr = cli("prep", DCD, "--top", mol2, "-o", tmp_path / "x.dcd", without=["pandas"])
    assert code == 2 and "pandas" in one_line(stderr)


# ------------------------------------------------------------------ sharper messages


def test_binary_file_named_pdb_names_the_file(tmp_path):
    path = tmp_path / "binary.pdb"
    path.write_bytes(b"ATOM  \xff\xfe\x00garbage\n")
    code, _, stderr = cli("prep", path, "-o", tmp_path / "o.dcd")
    line = one_line(stderr)
    assert code == 2 and "binary.pdb" in line and "line 1" in line and "UTF-8" in line


def test_utf8_bom_keeps_the_first_atom(tmp_path):
    path = tmp_path / "bom.pdb"
    path.write_bytes(b"\xef\xbb\xbf" + DIPEPTIDE.read_bytes())
    topology = load_topology(path)
    ref = load(DIPEPTIDE)
    assert topology.n_atoms == ref.n_atoms == 22
    (chunk,) = iter_chunks(path, topology, 10)
    np.testing.assert_array_equal(chunk.xyz, ref.xyz)


def test_truncated_gzip_pdb_is_a_clear_error(tmp_path):
    data = gzip.compress(DIPEPTIDE.read_bytes())
    path = tmp_path / "cut.pdb.gz"
    path.write_bytes(data[: len(data) // 2])
    code, _, stderr = cli("prep", path, "-o", tmp_path / "o.dcd")
    line = one_line(stderr)
    assert code == 2 and "cut.pdb.gz" in line and "truncated or corrupt" in line
    assert "EOFError" not in line.split("(")[0]


def test_symlink_loop_and_dangling_link_are_named(tmp_path):
    loop = tmp_path / "loop.pdb"
    os.symlink(loop, loop)
    code, _, stderr = cli("prep", loop, "-o", tmp_path / "o.dcd")
    assert code == 2 and "loop of symbolic links" in one_line(stderr)
    dangling = tmp_path / "gone.pdb"
    os.symlink(tmp_path / "target.pdb", dangling)
    with pytest.raises(FileNotFoundError, match=r"symbolic link to .*target\.pdb.*does not exist"):
        load_topology(dangling)
    with pytest.raises(ValueError, match="loop of symbolic links"):
        load_topology(DCD, top=loop)


def test_truncated_dcd_is_an_error_not_fewer_frames(tmp_path):
    cut = tmp_path / "cut.dcd"
    cut.write_bytes(DCD.read_bytes()[:5000])
    code, stdout, stderr = cli("prep", cut, "--top", PSF, "-o", tmp_path / "o.dcd")
    line = one_line(stderr)
    assert code == 2 and "cut.dcd" in line and "truncated" in line and "frame 4" in line
    assert stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.dcd"]


def test_named_pipe_input_is_refused_not_waited_on(tmp_path):
    fifo = tmp_path / "in.pdb"
    os.mkfifo(fifo)
    code, _, stderr = cli("prep", fifo, "-o", tmp_path / "o.dcd")
    assert code == 2 and "not a regular file" in one_line(stderr)
    with pytest.raises(ValueError, match="not a regular file"):
        load_topology(DCD, top=fifo)


@pytest.mark.parametrize(("traj", "wrong"), [(DCD, PROTEIN), (PROTEIN_XTC, PSF)])
def test_header_atom_count_differs_from_topology(traj, wrong):
    topology = load_topology(traj, wrong)
    n_file = load(traj, top=PSF if traj == DCD else PROTEIN).n_atoms
    with pytest.raises(ValueError, match=rf"has {n_file} atoms per frame, the topology has"):
        next(iter_chunks(traj, topology, 10))


def test_damaged_checkpoint_names_the_file(tmp_path):
    from torsionkit.sampling import load_checkpoint

    junk = tmp_path / "ck.npz"
    junk.write_text("not an archive")
    with pytest.raises(ValueError, match=r"ck\.npz.*(damaged|not an \.npz)"):
        load_checkpoint(junk)


def test_copy_of_a_file_as_input_and_output_elsewhere_is_fine(tmp_path):
    shutil.copy(DIPEPTIDE, tmp_path / "a.pdb")
    code, _, stderr = cli("prep", tmp_path / "a.pdb", "-o", tmp_path / "b.pdb")
    assert code == 0, stderr
    assert load(tmp_path / "b.pdb").n_atoms == 22
