"""Build the small topology + trajectory pairs (CHARMM PSF + DCD, Amber prmtop + NetCDF).

Makes, in this directory, from the MDAnalysisTests 2.11.0 test data:

* adk4.psf + adk4.dcd   -- the first four residues (MET1-ILE4, 81 atoms with H)
  of adenylate kinase, cut from ``adk.psf``; 10 frames (every 10th) of
  ``adk_dims.dcd``. The PSF keeps the atom lines verbatim (renumbered) and
  the bonds inside the fragment; the other sections are written empty.
* ddwei.prmtop + ddwei.nc -- ``Amber/cpptraj_traj.prmtop`` and
  ``Amber/cpptraj_traj.nc`` copied byte for byte (a 5-residue peptide
  ASP-ASP-TRP-GLU-ILE, 84 atoms, 3 frames with a periodic box).

Usage::

    python data/make_topology_files.py [path/to/mdanalysistests-2.11.0.tar.gz]

The default tarball path is /tmp/mdatests/mdanalysistests-2.11.0.tar.gz (the
sdist from PyPI; ``pip download --no-deps --no-binary :all: MDAnalysisTests==2.11.0``).
Members are extracted to a temporary directory. Needs numpy and mdtraj.
Deterministic: no randomness.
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
N_RESIDUES = 4  # residues of AdK kept in adk4.psf
FRAME_STEP = 10  # every 10th frame of adk_dims.dcd


def extract(tarball, dest, names):
    paths = {}
    with tarfile.open(tarball) as tar:
        for name in names:
            data = tar.extractfile(tar.getmember(PREFIX + name)).read()
            paths[name] = os.path.join(dest, os.path.basename(name))
            with open(paths[name], "wb") as handle:
                handle.write(data)
    return paths


def cut_psf(source, target, n_residues):
    """Write the atoms of the first `n_residues` residues of `source` and their bonds."""
    with open(source) as handle:
        lines = handle.read().splitlines()
    natom = next(i for i, line in enumerate(lines) if "!NATOM" in line)
    nbond = next(i for i, line in enumerate(lines) if "!NBOND" in line)
    n_atoms_all = int(lines[natom].split()[0])
    atoms = lines[natom + 1 : natom + 1 + n_atoms_all]
    keep = [line for line in atoms if int(line.split()[2]) <= n_residues]
    n_keep = len(keep)
    n_bonds_all = int(lines[nbond].split()[0])
    numbers = []
    for line in lines[nbond + 1 :]:
        if not line.strip():
            break
        numbers.extend(int(x) for x in line.split())
    pairs = np.array(numbers[: 2 * n_bonds_all]).reshape(-1, 2)
    pairs = pairs[(pairs <= n_keep).all(axis=1)]
    out = lines[:natom]
    out.append(f"{n_keep:8d} !NATOM")
    out.extend(f"{i + 1:8d}{line[8:]}" for i, line in enumerate(keep))
    out += ["", f"{len(pairs):8d} !NBOND: bonds"]
    flat = [f"{int(x):8d}" for x in pairs.ravel()]
    out.extend("".join(flat[i : i + 8]) for i in range(0, len(flat), 8))
    for title in ("!NTHETA: angles", "!NPHI: dihedrals", "!NIMPHI: impropers"):
        out += ["", f"{0:8d} {title}"]
    out += ["", f"{0:8d} !NDON: donors", "", f"{0:8d} !NACC: acceptors", "", f"{0:8d} !NNB", ""]
    out += [f"{0:8d}{0:8d} !NGRP NST2", ""]
    with open(target, "w") as handle:
        handle.write("\n".join(out) + "\n")
    return n_keep


def main(tarball):
    import mdtraj as md

    names = ["adk.psf", "adk_dims.dcd", "Amber/cpptraj_traj.prmtop", "Amber/cpptraj_traj.nc"]
    with tempfile.TemporaryDirectory() as tmp:
        paths = extract(tarball, tmp, names)
        psf = os.path.join(HERE, "adk4.psf")
        n_keep = cut_psf(paths["adk.psf"], psf, N_RESIDUES)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            full = md.load(paths["adk_dims.dcd"], top=paths["adk.psf"])
        frames = full[::FRAME_STEP].atom_slice(np.arange(n_keep))
        dcd = os.path.join(HERE, "adk4.dcd")
        if os.path.exists(dcd):
            os.unlink(dcd)
        frames.save_dcd(dcd)
        for name, target in (
            ("Amber/cpptraj_traj.prmtop", "ddwei.prmtop"),
            ("Amber/cpptraj_traj.nc", "ddwei.nc"),
        ):
            with open(paths[name], "rb") as src, open(os.path.join(HERE, target), "wb") as dst:
                dst.write(src.read())
    # Checks: both pairs load, the topology's bonds are the fragment's.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        adk = md.load(dcd, top=psf)
        amber = md.load(os.path.join(HERE, "ddwei.nc"), top=os.path.join(HERE, "ddwei.prmtop"))
    assert adk.n_atoms == n_keep and adk.n_frames == len(full[::FRAME_STEP])
    assert adk.topology.n_bonds == n_keep - 1  # a chain of residues: a tree
    assert np.allclose(adk.xyz, frames.xyz, atol=1e-5)
    assert md.compute_phi(adk)[0].shape[0] == N_RESIDUES - 1
    assert amber.n_atoms == 84 and amber.n_frames == 3
    print(f"adk4.psf/dcd: {adk}; ddwei.prmtop/nc: {amber}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else DEFAULT_TARBALL)
