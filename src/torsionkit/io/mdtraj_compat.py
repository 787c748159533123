"""The one module that touches mdtraj's private names.

mdtraj has no public list of the formats it reads, writes or takes a
topology from, nor of the residue names its ``remove_solvent`` drops. They
are read here, once, so an mdtraj release that moves them breaks one file.
"""

from __future__ import annotations

import functools
import os

import mdtraj as md
import numpy as np

__all__ = [
    "SOLVENT_TYPES",
    "extension",
    "file_classes",
    "fix_netcdf_title",
    "loader_extensions",
    "saver_extensions",
    "to_file_units",
    "topology_extensions",
]

try:  # the residue names mdtraj's remove_solvent drops
    from mdtraj.core.residue_names import _SOLVENT_TYPES as SOLVENT_TYPES
except ImportError:  # pragma: no cover - older or newer mdtraj layout
    SOLVENT_TYPES = frozenset(("HOH", "WAT", "SOL", "TIP3", "TIP3P", "T3P", "SPC", "NA", "CL"))


def extension(path: str | os.PathLike) -> str:
    """The extension mdtraj dispatches on, lower case (``".pdb.gz"``, ``".dcd"``)."""
    from mdtraj.core.trajectory import _get_extension

    return _get_extension(os.fspath(path)).lower()


@functools.cache
def loader_extensions() -> frozenset[str]:
    """Extensions ``mdtraj.load`` reads frames from."""
    from mdtraj.formats.registry import FormatRegistry

    return frozenset(FormatRegistry.loaders)


@functools.cache
def topology_extensions() -> frozenset[str]:
    """Extensions ``mdtraj.load_topology`` reads a topology from (PSF, prmtop, GRO, ...)."""
    from mdtraj.core.trajectory import _TOPOLOGY_EXTS

    # mdtraj lists .hdf5 but its topology parser has no case for it.
    return frozenset(_TOPOLOGY_EXTS) - {".hdf5"}


@functools.cache
def saver_extensions() -> frozenset[str]:
    """Extensions ``mdtraj.Trajectory.save`` writes."""
    # The saver table is built per instance; an empty trajectory is enough to ask.
    return frozenset(md.Trajectory(np.zeros((0, 0, 3), np.float32), md.Topology())._savers())


def to_file_units(values, file_handle):
    """Lengths in nm (mdtraj's unit) converted to the unit `file_handle` stores (None stays)."""
    from mdtraj.utils import in_units_of

    return in_units_of(values, md.Trajectory._distance_unit, file_handle.distance_unit)


def fix_netcdf_title(file_handle) -> None:
    """Replace the date and host name mdtraj puts in a NetCDF file's title by a fixed title.

    Call after the first write (which sets the headers): the same frames then
    give the same bytes on any machine, any day.
    """
    dataset = getattr(file_handle, "_handle", None)
    if dataset is not None and str(getattr(dataset, "title", "")).startswith("CREATED at"):
        dataset.title = "CREATED by torsionkit"


def file_classes() -> dict:
    """mdtraj's file classes by extension, for the formats written chunk by chunk."""
    from mdtraj.formats import (
        DCDTrajectoryFile,
        GroTrajectoryFile,
        HDF5TrajectoryFile,
        LAMMPSTrajectoryFile,
        MDCRDTrajectoryFile,
        NetCDFTrajectoryFile,
        PDBTrajectoryFile,
        TRRTrajectoryFile,
        XTCTrajectoryFile,
        XYZTrajectoryFile,
    )

    return {
        ".xtc": XTCTrajectoryFile,
        ".trr": TRRTrajectoryFile,
        ".dcd": DCDTrajectoryFile,
        ".h5": HDF5TrajectoryFile,
        ".nc": NetCDFTrajectoryFile,
        ".ncdf": NetCDFTrajectoryFile,
        ".netcdf": NetCDFTrajectoryFile,
        ".pdb": PDBTrajectoryFile,
        ".pdb.gz": PDBTrajectoryFile,
        ".gro": GroTrajectoryFile,
        ".xyz": XYZTrajectoryFile,
        ".lammpstrj": LAMMPSTrajectoryFile,
        ".mdcrd": MDCRDTrajectoryFile,
        ".crd": MDCRDTrajectoryFile,
    }
