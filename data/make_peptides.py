"""Make dipeptide.pdb and peptide.pdb by cutting segments out of the real
AdK structure in data/protein.pdb (frame 0), capping them, and adding
hydrogens with OpenMM.

* dipeptide.pdb: ACE-ALA-NME (22 atoms) around ALA 17 of AdK
* peptide.pdb:   ACE-ALA-ALA-VAL-LYS-SER-GLY-SER-GLU-LEU-GLY-NME around
  AdK residues 37-46 (AAVKSGSELG); LYS is protonated (+1), GLU
  deprotonated (-1), as Modeller.addHydrogens gives at pH 7.

Recipe, for a segment of residues first..last:
  1. keep the heavy atoms of residues first..last; from residue first-1 keep
     CA, C, O and rename it ACE (CA -> CH3); from residue last+1 keep N, CA
     and rename it NME (CA -> C). The caps thus sit where the real
     neighbouring backbone was.
  2. add all hydrogens with openmm.app.Modeller.addHydrogens(amber14-all.xml,
     pH 7, Reference platform, Python's `random` seeded with SEED).
  3. minimise in vacuum (NoCutoff, Reference platform) with the heavy atoms
     harmonically restrained to their crystal positions (1000 kJ/mol/nm^2),
     so the added hydrogens relax and nothing clashes.
  4. write with openmm.app.PDBFile (standard PDB/amber names), without the
     dated REMARK line, so re-running gives identical files.

Usage: python data/make_peptides.py     (needs mdtraj and openmm; deterministic)
"""

import io
import os
import random

import mdtraj as md
import openmm
import openmm.app as app
import openmm.unit as unit

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.join(HERE, "protein.pdb")
SEED = 20240611

PEPTIDES = {
    "dipeptide.pdb": (17, 17),  # AdK resSeq range of the uncapped residues
    "peptide.pdb": (37, 46),
}


def cut_and_cap(protein, first, last):
    """PDB text of residues first..last (heavy atoms) with ACE/NME caps."""
    top = protein.topology
    keep = []
    for res in top.residues:
        if res.resSeq == first - 1:
            keep += [a.index for a in res.atoms if a.name in ("CA", "C", "O")]
        elif first <= res.resSeq <= last:
            keep += [a.index for a in res.atoms if a.element.symbol != "H" and a.name != "OXT"]
        elif res.resSeq == last + 1:
            keep += [a.index for a in res.atoms if a.name in ("N", "CA")]
    seg = protein.atom_slice(sorted(keep))
    residues = list(seg.topology.residues)
    ace, nme = residues[0], residues[-1]
    assert ace.resSeq == first - 1 and nme.resSeq == last + 1
    ace.name, nme.name = "ACE", "NME"
    for a in ace.atoms:
        if a.name == "CA":
            a.name = "CH3"
    for a in nme.atoms:
        if a.name == "CA":
            a.name = "C"
    # renumber 1..n
    for i, res in enumerate(seg.topology.residues, start=1):
        res.resSeq = i
    tmp = os.path.join(HERE, ".tmp_segment.pdb")
    try:
        seg.save_pdb(tmp)
        with open(tmp) as f:
            text = f.read()
    finally:
        os.remove(tmp)
    return text


def protonate_and_relax(pdb_text):
    forcefield = app.ForceField("amber14-all.xml")
    pdb = app.PDBFile(io.StringIO(pdb_text))
    modeller = app.Modeller(pdb.topology, pdb.positions)
    reference = openmm.Platform.getPlatformByName("Reference")
    # addHydrogens starts new hydrogens at positions drawn from Python's global
    # `random` module, then minimises them: seed it for a reproducible file.
    random.seed(SEED)
    modeller.addHydrogens(forcefield, pH=7.0, platform=reference)  # Reference: deterministic
    system = forcefield.createSystem(
        modeller.topology, nonbondedMethod=app.NoCutoff, constraints=None
    )
    restraint = openmm.CustomExternalForce("0.5*k*((x-x0)^2+(y-y0)^2+(z-z0)^2)")
    restraint.addGlobalParameter("k", 1000.0)
    for name in ("x0", "y0", "z0"):
        restraint.addPerParticleParameter(name)
    positions = modeller.positions.value_in_unit(unit.nanometer)
    for atom in modeller.topology.atoms():
        if atom.element.symbol != "H":
            restraint.addParticle(atom.index, list(positions[atom.index]))
    system.addForce(restraint)
    integrator = openmm.VerletIntegrator(0.001)
    context = openmm.Context(system, integrator, reference)
    context.setPositions(modeller.positions)
    openmm.LocalEnergyMinimizer.minimize(context, 1.0, 2000)
    state = context.getState(getPositions=True)
    return modeller.topology, state.getPositions()


def write_pdb(topology, positions, path):
    out = io.StringIO()
    app.PDBFile.writeFile(topology, positions, out, keepIds=False)
    lines = [
        line
        for line in out.getvalue().splitlines(keepends=True)
        if not line.startswith("REMARK   1 CREATED WITH OPENMM")
    ]
    with open(path, "w") as f:
        f.writelines(lines)


def check(path):
    """amber14-all accepts it; report its energy."""
    forcefield = app.ForceField("amber14-all.xml")
    pdb = app.PDBFile(path)
    system = forcefield.createSystem(pdb.topology, nonbondedMethod=app.NoCutoff)
    context = openmm.Context(
        system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference")
    )
    context.setPositions(pdb.positions)
    energy = (
        context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole)
    )
    return pdb.topology.getNumAtoms(), energy


def main():
    protein = md.load(SOURCE)
    for name, (first, last) in PEPTIDES.items():
        text = cut_and_cap(protein, first, last)
        topology, positions = protonate_and_relax(text)
        path = os.path.join(HERE, name)
        write_pdb(topology, positions, path)
        n_atoms, energy = check(path)
        seq = "-".join(r.name for r in topology.residues())
        print(f"{name}: {seq}, {n_atoms} atoms, amber14 vacuum energy {energy:.1f} kJ/mol")


if __name__ == "__main__":
    main()
