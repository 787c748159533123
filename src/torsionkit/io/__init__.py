"""Every file torsionkit reads or writes: format checks, readers, streams, writers."""

from torsionkit.io.atomic import atomic_output
from torsionkit.io.stream import (
    ChunkWriter,
    PDBFormatError,
    check_output_format,
    describe_atom,
    iter_chunks,
    load_topology,
    open_input,
)

__all__ = [
    "ChunkWriter",
    "PDBFormatError",
    "atomic_output",
    "check_output_format",
    "describe_atom",
    "iter_chunks",
    "load_topology",
    "open_input",
]
