"""Import of OpenMM systems into :class:`torsionkit.ForceField` (optional extra ``openmm``).

Read: ``NonbondedForce`` (``NoCutoff`` or ``CutoffNonPeriodic``, with its
exceptions), ``PeriodicTorsionForce`` and ``CMAPTorsionForce``. Ignored, as
constant under torsion moves: ``HarmonicBondForce``, ``HarmonicAngleForce``
(this includes CHARMM's Urey-Bradley 1-3 terms) and ``CMMotionRemover``.
Anything else is refused by name, so an imported energy never silently
differs from OpenMM's.
"""

from __future__ import annotations

import re

import numpy as np

from torsionkit._validation import describe
from torsionkit.errors import InputError, InputTypeError, MissingExtraError

__all__ = ["from_openmm", "from_openmm_xml", "require_openmm"]

_IGNORED = {"HarmonicBondForce", "HarmonicAngleForce", "CMMotionRemover"}


def require_openmm():
    """Import openmm or raise an ImportError that says how to install it."""
    try:
        import openmm
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise MissingExtraError(
            "ForceField.from_openmm needs OpenMM, an optional dependency: install it with "
            "`pip install torsionkit[openmm]` or `conda install -c conda-forge openmm`"
        ) from exc
    return openmm


def from_openmm(cls, system):
    """Build a ForceField from an ``openmm.System``.

    Parameters
    ----------
    system : openmm.System
        With a ``NonbondedForce`` using ``NoCutoff`` or ``CutoffNonPeriodic``
        (reaction field; switching honoured), any number of
        ``PeriodicTorsionForce`` and at most one ``CMAPTorsionForce``.

    Returns
    -------
    ForceField
        Energies equal OpenMM's potential energy minus its bond and angle
        terms (and minus the per-system constants those have).

    Raises
    ------
    ImportError
        If OpenMM is not installed.
    TypeError
        If `system` is not an ``openmm.System``.
    ValueError
        If the system has a force torsionkit cannot reproduce (named), a
        periodic nonbonded method, parameter offsets, or virtual sites.
    """
    openmm = require_openmm()
    from openmm import unit

    if not isinstance(system, openmm.System):
        raise InputTypeError(f"system must be an openmm.System, got {describe(system)}")
    n = system.getNumParticles()
    for i in range(n):
        if system.isVirtualSite(i):
            raise InputError(
                f"particle {i} is a virtual site; torsionkit cannot place virtual sites"
            )
    nonbonded = []
    torsion_forces = []
    cmap_forces = []
    for force in system.getForces():
        name = type(force).__name__
        if isinstance(force, openmm.NonbondedForce):
            nonbonded.append(force)
        elif isinstance(force, openmm.PeriodicTorsionForce):
            torsion_forces.append(force)
        elif isinstance(force, openmm.CMAPTorsionForce):
            cmap_forces.append(force)
        elif name not in _IGNORED:
            raise InputError(
                f"the system holds a {name}, which torsionkit cannot reproduce; supported: "
                "NonbondedForce, PeriodicTorsionForce, CMAPTorsionForce (HarmonicBondForce, "
                "HarmonicAngleForce and CMMotionRemover are ignored)"
            )
    if len(nonbonded) > 1:
        raise InputError(f"the system holds {len(nonbonded)} NonbondedForces; expected one")

    nm, kj, e = unit.nanometer, unit.kilojoule_per_mole, unit.elementary_charge
    sigma = np.zeros(n)
    epsilon = np.zeros(n)
    charge = np.zeros(n)
    pairs = np.zeros((0, 2), dtype=np.int64)
    exc = np.zeros((0, 3))
    kwargs = {}
    if nonbonded:
        nb = nonbonded[0]
        _check_nonbonded(nb, openmm)
        for i in range(n):
            q, s, eps = nb.getParticleParameters(i)
            charge[i] = q.value_in_unit(e)
            sigma[i] = s.value_in_unit(nm)
            epsilon[i] = eps.value_in_unit(kj)
        n_exc = nb.getNumExceptions()
        pairs = np.zeros((n_exc, 2), dtype=np.int64)
        exc = np.zeros((n_exc, 3))
        for k in range(n_exc):
            a, b, qq, s, eps = nb.getExceptionParameters(k)
            pairs[k] = a, b
            exc[k] = qq.value_in_unit(e * e), s.value_in_unit(nm), eps.value_in_unit(kj)
        if nb.getNonbondedMethod() == openmm.NonbondedForce.CutoffNonPeriodic:
            kwargs["cutoff"] = nb.getCutoffDistance().value_in_unit(nm)
            kwargs["reaction_field_dielectric"] = nb.getReactionFieldDielectric()
            if nb.getUseSwitchingFunction():
                kwargs["switch_distance"] = nb.getSwitchingDistance().value_in_unit(nm)

    quartets = []
    tparams = []
    for force in torsion_forces:
        for k in range(force.getNumTorsions()):
            a, b, c, d, per, phase, kk = force.getTorsionParameters(k)
            quartets.append((a, b, c, d))
            tparams.append(
                (per, np.rad2deg(phase.value_in_unit(unit.radian)), kk.value_in_unit(kj))
            )
    torsions = np.array(quartets, dtype=np.int64).reshape(-1, 4)
    torsion_params = np.array(tparams, dtype=np.float64).reshape(-1, 3)

    cmap = None
    if len(cmap_forces) > 1:
        raise InputError(f"the system holds {len(cmap_forces)} CMAPTorsionForces; expected one")
    if cmap_forces:
        cf = cmap_forces[0]
        maps = []
        for m in range(cf.getNumMaps()):
            size, energy = cf.getMapParameters(m)
            values = np.array([v.value_in_unit(kj) for v in energy]) if len(energy) else []
            # energy[i + size * j] is at phi = i 2pi/size, psi = j 2pi/size.
            maps.append(np.asarray(values, dtype=np.float64).reshape(size, size).T)
        atoms = np.zeros((cf.getNumTorsions(), 8), dtype=np.int64)
        which = np.zeros(cf.getNumTorsions(), dtype=np.int64)
        for k in range(cf.getNumTorsions()):
            row = cf.getTorsionParameters(k)
            which[k] = row[0]
            atoms[k] = row[1:]
        cmap = (maps, atoms, which)

    return cls(
        sigma,
        epsilon,
        charge,
        pairs,
        exc,
        torsions,
        torsion_params,
        cmap,
        **kwargs,
    )


def _check_nonbonded(nb, openmm):
    method = nb.getNonbondedMethod()
    allowed = (openmm.NonbondedForce.NoCutoff, openmm.NonbondedForce.CutoffNonPeriodic)
    if method not in allowed:
        names = {
            openmm.NonbondedForce.CutoffPeriodic: "CutoffPeriodic",
            openmm.NonbondedForce.Ewald: "Ewald",
            openmm.NonbondedForce.PME: "PME",
            openmm.NonbondedForce.LJPME: "LJPME",
        }
        raise InputError(
            f"NonbondedForce uses {names.get(method, method)}, a periodic method; torsionkit "
            "supports NoCutoff and CutoffNonPeriodic (createSystem(nonbondedMethod=NoCutoff))"
        )
    if nb.getNumParticleParameterOffsets() or nb.getNumExceptionParameterOffsets():
        raise InputError("NonbondedForce parameter offsets are not supported")


def from_openmm_xml(cls, topology, *xml_files, cutoff=None, **kwargs):
    """Parametrise a topology with OpenMM force-field XML files and import the System.

    Parameters
    ----------
    topology : openmm.app.Topology, mdtraj.Topology, mdtraj.Trajectory or Molecule
        The molecule, with hydrogens, as the force field's templates expect.
    *xml_files : str
        Force-field files, e.g. ``"amber14-all.xml"``.
    cutoff : float, optional
        ``None`` (default) builds the System with ``NoCutoff``; a distance in
        nm uses ``CutoffNonPeriodic`` (reaction field).
    **kwargs
        Passed to ``openmm.app.ForceField.createSystem``.

    Raises
    ------
    ImportError
        If OpenMM is not installed.
    TypeError
        If `topology` is none of those types.
    ValueError
        If no XML file is given, or OpenMM cannot match a residue to a
        template (OpenMM's message, which names the residue).
    """
    openmm = require_openmm()
    from openmm import app, unit

    if not xml_files:
        raise InputError(
            "from_openmm_xml needs at least one force-field file, e.g. amber14-all.xml"
        )
    top = _openmm_topology(topology, app)
    ff = app.ForceField(*xml_files)
    if cutoff is None:
        kwargs.setdefault("nonbondedMethod", app.NoCutoff)
    else:
        kwargs.setdefault("nonbondedMethod", app.CutoffNonPeriodic)
        kwargs.setdefault("nonbondedCutoff", float(cutoff) * unit.nanometer)
    try:
        system = ff.createSystem(top, **kwargs)
    except (ValueError, openmm.OpenMMException) as exc:
        raise InputError(
            f"OpenMM could not parametrise the topology: {_named_residue(str(exc), top)}"
        ) from exc
    return from_openmm(cls, system)


_NO_TEMPLATE = re.compile(r"No template found for residue (\d+) \(([^)]*)\)")
_WATER = {"HOH", "WAT", "SOL", "TIP3", "TIP4", "SPC"}


def _named_residue(message: str, top) -> str:
    """OpenMM's template error with the residue as the file numbers it (OpenMM's index is
    0-based), and for water the way out (a water model's file, or strip the solvent)."""
    match = _NO_TEMPLATE.search(message)
    if match is None:
        return message
    index = int(match.group(1))
    residues = list(top.residues())
    if not 0 <= index < len(residues):
        return message
    residue = residues[index]
    chain = residue.chain.id or str(residue.chain.index)
    named = (
        f"no template for residue {residue.name}{residue.id} (chain {chain}; OpenMM's "
        f"residue {index})"
    )
    if residue.name.upper() in _WATER:
        named += (
            ": the force-field files have no water model; add one (e.g. amber14/tip3p.xml) or "
            "strip the solvent first (torsionkit prep --strip-solvent)"
        )
    return f"{named}. OpenMM said: {message}"


def _openmm_topology(topology, app):
    import mdtraj as md

    if isinstance(topology, app.Topology):
        return topology
    if isinstance(topology, md.Trajectory):
        return topology.topology.to_openmm()
    if isinstance(topology, md.Topology):
        return topology.to_openmm()
    inner = getattr(topology, "topology", None)
    if isinstance(inner, md.Topology):
        return inner.to_openmm()
    raise InputTypeError(
        "topology must be an openmm.app.Topology, mdtraj.Topology, mdtraj.Trajectory or "
        f"torsionkit.Molecule, got {describe(topology)}"
    )
