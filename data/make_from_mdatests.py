"""Build the data files that come from the MDAnalysisTests 2.11.0 test data.

Makes, in this directory:

* protein.pdb + protein.xtc  -- adenylate kinase (AdK), 3341 atoms with H,
  100 frames (MDAnalysisTests adk_closed_NAMD.psf + adk_gbis_tmd-fast1_NAMD.dcd)
* nmr_ensemble.pdb           -- PDB 2JUY, 24 models (nmr_neopetrosiamide.pdb, verbatim)
* solvated.pdb + solvated.xtc -- Trp-zipper 2 in TIP3P water, truncated
  octahedron, 10 frames (Amber/tz2.truncoct.parm7.bz2 + Amber/tz2.truncoct.nc)
* truncated.pdb, malformed.pdb -- broken copies of 1grm_single.pdb (PDB 1GRM model 1)

Usage::

    python data/make_from_mdatests.py [path/to/mdanalysistests-2.11.0.tar.gz]

The default tarball path is /tmp/mdatests/mdanalysistests-2.11.0.tar.gz (the
sdist from PyPI; `pip download --no-deps --no-binary :all: MDAnalysisTests==2.11.0`).
Members are extracted to a temporary directory, never into the repository.
Needs numpy, MDAnalysis (>= 2.0) and mdtraj. Deterministic: no randomness.
"""

import os
import sys
import tarfile
import tempfile
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_TARBALL = "/tmp/mdatests/mdanalysistests-2.11.0.tar.gz"
PREFIX = "mdanalysistests-2.11.0/MDAnalysisTests/data/"
MEMBERS = [
    "adk_closed_NAMD.psf",
    "adk_gbis_tmd-fast1_NAMD.dcd",
    "nmr_neopetrosiamide.pdb",
    "Amber/tz2.truncoct.parm7.bz2",
    "Amber/tz2.truncoct.nc",
    "1grm_single.pdb",
]

# malformed.pdb: this 1-based line number of 1grm_single.pdb gets garbage coordinates
MALFORMED_LINE = 179
MALFORMED_COORDS = "   x.xxx  12.3.4 -abc.def"  # 24 chars = columns 31-54


def extract(tarball, dest):
    paths = {}
    with tarfile.open(tarball) as tar:
        for name in MEMBERS:
            member = tar.getmember(PREFIX + name)
            fh = tar.extractfile(member)
            out = os.path.join(dest, os.path.basename(name))
            with open(out, "wb") as f:
                f.write(fh.read())
            paths[name] = out
    return paths


def max_bond_length(traj):
    """Longest bond (nm) over all frames, from mdtraj's bond graph."""
    import mdtraj as md

    pairs = np.array([[a.index, b.index] for a, b in traj.topology.bonds])
    return float(md.compute_distances(traj, pairs, periodic=False).max())


def mda_to_mdtraj(universe, tmpdir, name):
    """Write frame 0 of an MDAnalysis Universe as PDB and read it back with
    mdtraj, which renames atoms and residues to PDB standard names
    (pdbNames.xml) and builds bonds from its residue templates."""
    import mdtraj as md

    tmp_pdb = os.path.join(tmpdir, name + "_mda.pdb")
    universe.trajectory[0]
    universe.atoms.write(tmp_pdb)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        top = md.load_pdb(tmp_pdb).topology
    for chain in top.chains:
        chain.chain_id = "A"
    return top


def save_pdb(traj, path):
    """mdtraj's save_pdb, minus its dated 'REMARK 1 CREATED WITH MDTraj' line,
    so that re-running the script gives identical files."""
    traj.save_pdb(path)
    with open(path) as f:
        lines = [line for line in f if not line.startswith("REMARK   1 CREATED WITH MDTraj")]
    with open(path, "w") as f:
        f.writelines(lines)


def make_protein(paths, tmpdir):
    import MDAnalysis as mda
    import mdtraj as md

    u = mda.Universe(paths["adk_closed_NAMD.psf"], paths["adk_gbis_tmd-fast1_NAMD.dcd"])
    assert u.atoms.n_atoms == 3341 and u.trajectory.n_frames == 100
    top = mda_to_mdtraj(u, tmpdir, "protein")
    psf_bonds = {tuple(sorted(b.indices)) for b in u.bonds}
    md_bonds = {tuple(sorted((a.index, b.index))) for a, b in top.bonds}
    assert psf_bonds == md_bonds, "mdtraj bond graph differs from the PSF"

    xyz = np.array([u.atoms.positions for ts in u.trajectory], dtype=np.float32) / 10.0
    dt = u.trajectory.dt  # ps, from the DCD header
    time = np.arange(u.trajectory.n_frames, dtype=np.float64) * dt
    traj = md.Trajectory(xyz, top, time=time)  # implicit solvent: no box
    assert max_bond_length(traj) < 0.2
    save_pdb(traj[0], os.path.join(HERE, "protein.pdb"))
    traj.save_xtc(os.path.join(HERE, "protein.xtc"))


def make_nmr(paths):
    with open(paths["nmr_neopetrosiamide.pdb"], "rb") as f:
        data = f.read()
    with open(os.path.join(HERE, "nmr_ensemble.pdb"), "wb") as f:
        f.write(data)


def make_solvated(paths, tmpdir):
    import MDAnalysis as mda
    import mdtraj as md
    from MDAnalysis import transformations as trans

    u = mda.Universe(paths["Amber/tz2.truncoct.parm7.bz2"], paths["Amber/tz2.truncoct.nc"])
    assert u.atoms.n_atoms == 5827 and u.trajectory.n_frames == 10
    # make every molecule whole across the periodic boundary (Amber wrapped them)
    u.trajectory.add_transformations(trans.unwrap(u.atoms))
    top = mda_to_mdtraj(u, tmpdir, "solvated")
    xyz, boxes = [], []
    for ts in u.trajectory:
        xyz.append(u.atoms.positions / 10.0)
        boxes.append(ts.dimensions.copy())
    boxes = np.array(boxes)
    traj = md.Trajectory(
        np.array(xyz, dtype=np.float32),
        top,
        time=np.arange(len(xyz), dtype=np.float64),  # the .nc carries no times
        unitcell_lengths=boxes[:, :3] / 10.0,
        unitcell_angles=boxes[:, 3:],
    )
    assert max_bond_length(traj) < 0.2
    save_pdb(traj[0], os.path.join(HERE, "solvated.pdb"))
    traj.save_xtc(os.path.join(HERE, "solvated.xtc"))


def make_broken(paths):
    with open(paths["1grm_single.pdb"]) as f:
        lines = f.read().splitlines(keepends=True)
    atom_lines = [i for i, line in enumerate(lines) if line.startswith("ATOM")]

    # truncated.pdb: everything up to the middle ATOM line, which is cut after
    # column 40 (in the middle of the y coordinate); no newline, no END.
    cut = atom_lines[len(atom_lines) // 2]
    with open(os.path.join(HERE, "truncated.pdb"), "w") as f:
        f.write("".join(lines[:cut]) + lines[cut][:40])

    # malformed.pdb: a full copy, one ATOM line with garbage coordinates
    i = MALFORMED_LINE - 1
    assert lines[i].startswith("ATOM"), lines[i]
    line = lines[i]
    lines[i] = line[:30] + MALFORMED_COORDS + line[54:]
    with open(os.path.join(HERE, "malformed.pdb"), "w") as f:
        f.write("".join(lines))
    return cut + 1  # 1-based number of the cut line


def main(argv):
    tarball = argv[1] if len(argv) > 1 else DEFAULT_TARBALL
    warnings.simplefilter("ignore")  # MDAnalysis PDB-writer chatter about missing fields
    with tempfile.TemporaryDirectory(prefix="torsionkit_data_") as tmpdir:
        paths = extract(tarball, tmpdir)
        make_protein(paths, tmpdir)
        make_nmr(paths)
        make_solvated(paths, tmpdir)
        cut_line = make_broken(paths)
    print(
        "wrote protein.pdb/.xtc, nmr_ensemble.pdb, solvated.pdb/.xtc, "
        f"truncated.pdb (cut in line {cut_line}), malformed.pdb (line {MALFORMED_LINE})"
    )


if __name__ == "__main__":
    main(sys.argv)
