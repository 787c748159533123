"""Every file torsionkit reads or writes: format checks, readers, streams, one writer.

- :mod:`~torsionkit.io.formats`: what mdtraj reads, takes a topology from, writes;
- :mod:`~torsionkit.io.pdb`: the line-checking PDB reader;
- :mod:`~torsionkit.io.stream`: topologies and chunks of frames of any input;
- :mod:`~torsionkit.io.writer`: the trajectory writer every job uses;
- :mod:`~torsionkit.io.atomic`: all-or-nothing outputs;
- :mod:`~torsionkit.io.paths`: outputs checked against inputs by file identity;
- :mod:`~torsionkit.io.mdtraj_compat`: the only module touching mdtraj internals.
"""

from torsionkit.io.atomic import Transaction, atomic_output, check_output_path
from torsionkit.io.formats import check_input_format, check_output_format, check_topology_format
from torsionkit.io.paths import check_outputs, file_identity
from torsionkit.io.pdb import PDBFormatError
from torsionkit.io.stream import (
    describe_atom,
    iter_chunks,
    iter_frames,
    load_topology,
    open_input,
    resolve_inputs,
)
from torsionkit.io.writer import ChunkWriter, check_frames, write_trajectory

__all__ = [
    "ChunkWriter",
    "PDBFormatError",
    "Transaction",
    "atomic_output",
    "check_frames",
    "check_input_format",
    "check_output_format",
    "check_output_path",
    "check_outputs",
    "check_topology_format",
    "describe_atom",
    "file_identity",
    "iter_chunks",
    "iter_frames",
    "load_topology",
    "open_input",
    "resolve_inputs",
    "write_trajectory",
]
