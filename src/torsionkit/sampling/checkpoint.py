"""Checkpoints of a sampler's state: coordinates, counters and the generator's state.

A checkpoint is an ``.npz`` archive of plain arrays plus the JSON of the
numpy Generator's ``bit_generator.state``; nothing is pickled, so loading one
runs no code. It is written at a chunk boundary, through a temporary file
renamed over the target, so a crash while writing leaves the previous
checkpoint intact. It carries a SHA-256 checksum of its contents, so a
damaged file is refused, and the sampler stores a fingerprint of what it
samples (molecule, force field, moves, settings), so a checkpoint of another
run is refused too.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from torsionkit._validation import describe
from torsionkit.errors import InputError, InputFileNotFoundError
from torsionkit.io.atomic import atomic_output

__all__ = [
    "FORMAT_VERSION",
    "checkpoint_file",
    "checkpoint_to_read",
    "checksum",
    "load_checkpoint",
    "restore_generator",
    "save_checkpoint",
]

#: Bumped when the layout of a checkpoint changes.
FORMAT_VERSION = 2


def save_checkpoint(path: str | os.PathLike, rng: np.random.Generator, **arrays) -> None:
    """Write `arrays` and the state of `rng` to the ``.npz`` file `path`, atomically.

    Parameters
    ----------
    path : path-like
        Target file; the ``.npz`` suffix is added if missing (as numpy does).
    rng : numpy.random.Generator
        Its ``bit_generator.state`` is stored as JSON.
    **arrays
        Named arrays or scalars (numbers, strings).

    Raises
    ------
    FileNotFoundError
        If the directory of `path` does not exist.
    """
    target = checkpoint_file(path)
    state = json.dumps(rng.bit_generator.state, default=int)
    contents = {
        "format_version": np.int64(FORMAT_VERSION),
        "rng_state": np.array(state),
        **{k: np.asarray(v) for k, v in arrays.items()},
    }
    with atomic_output(target) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, checksum=np.array(checksum(contents)), **contents)


def checkpoint_file(path: str | os.PathLike) -> Path:
    """The file :func:`save_checkpoint` writes for `path`: ``.npz`` added if missing."""
    target = Path(path)
    return target if target.suffix == ".npz" else target.with_name(target.name + ".npz")


def checkpoint_to_read(path: str | os.PathLike) -> Path:
    """The file :func:`load_checkpoint` reads for `path`: it as given if it exists, else
    :func:`checkpoint_file` of it (which may not exist either)."""
    source = Path(path)
    return source if source.exists() else checkpoint_file(path)


def checksum(arrays: dict) -> str:
    """SHA-256 of named arrays: their names, dtypes, shapes and bytes, in name order."""
    digest = hashlib.sha256()
    for key in sorted(arrays):
        value = np.ascontiguousarray(arrays[key])
        digest.update(f"{key}|{value.dtype.str}|{value.shape}|".encode())
        digest.update(value.tobytes())
    return digest.hexdigest()


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Returns
    -------
    dict
        The stored arrays (0-d arrays as scalars) and ``"rng_state"``, the
        generator's state as a dict.

    Raises
    ------
    FileNotFoundError
        If `path` does not exist.
    ValueError
        If it is not a torsionkit checkpoint or is of another format version.
    """
    source = checkpoint_to_read(path)
    if not source.exists():
        raise InputFileNotFoundError(f"checkpoint {str(path)!r} does not exist")
    name = repr(str(source))
    try:
        with np.load(source, allow_pickle=False) as data:
            out = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise InputError(f"checkpoint {name} is damaged or not a checkpoint: {exc}") from None
    except (AttributeError, TypeError):  # np.load of a non-archive gives an array
        raise InputError(f"checkpoint {name} is not an .npz archive") from None
    if "rng_state" not in out or "format_version" not in out:
        raise InputError(f"{name} is not a torsionkit checkpoint (no generator state)")
    if out["format_version"].shape != () or int(out["format_version"]) != FORMAT_VERSION:
        raise InputError(
            f"checkpoint {name} has format version {out['format_version']}, "
            f"this torsionkit reads version {FORMAT_VERSION}"
        )
    stored = out.pop("checksum", None)
    if stored is None or stored.shape != () or str(stored) != checksum(out):
        raise InputError(f"checkpoint {name} is damaged: its checksum does not match its contents")
    for key, value in list(out.items()):
        if value.ndim == 0:
            out[key] = value.item()
    try:
        out["rng_state"] = json.loads(out["rng_state"])
    except (TypeError, ValueError) as exc:
        raise InputError(f"checkpoint {name} holds no readable generator state: {exc}") from None
    return out


def restore_generator(rng: np.random.Generator, state: dict) -> None:
    """Set `rng` to a stored ``bit_generator.state``.

    Raises
    ------
    ValueError
        If the state is of another bit generator than `rng`'s.
    """
    mine = type(rng.bit_generator).__name__
    if not isinstance(state, dict) or state.get("bit_generator") != mine:
        raise InputError(
            f"checkpoint holds no {mine} generator state (it has "
            f"{state.get('bit_generator') if isinstance(state, dict) else describe(state)}); "
            f"the sampler uses {mine}"
        )
    try:
        rng.bit_generator.state = state
    except (TypeError, ValueError, KeyError) as exc:
        raise InputError(f"checkpoint holds a damaged generator state: {exc}") from None
