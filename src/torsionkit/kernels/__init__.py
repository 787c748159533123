"""Compiled kernels: numba ``@njit`` functions on arrays and scalars only.

Nothing here validates its input or imports the rest of the package; the
public modules check arguments once and call these.

Numba's on-disk cache (``cache=True``) checks only the source file of the
function it compiled, yet kernels inline kernels from other files (the
Monte Carlo loop inlines the energy terms). After an edit of one file, the
cached code of the others would still hold the old version. So the cache of
this folder is keyed on all of its sources together: when any of them
changes, the whole cache is dropped before a kernel module is imported.

The pair sums are plain IEEE arithmetic (no reassoc: see kernels.nonbonded),
which LLVM's loop vectoriser leaves scalar on x86 unless it may vectorise
in-order reductions; `ordered_reductions` lets it, before any kernel is
compiled.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__: list[str] = []


def drop_stale_cache(folder: Path) -> bool:
    """Delete numba's cache files in ``folder/__pycache__`` unless its sources are unchanged.

    Returns whether anything was dropped (the stamp was missing or different).
    """
    here = Path(folder)
    digest = hashlib.sha1()
    for source in sorted(here.rglob("*.py")):
        digest.update(source.relative_to(here).as_posix().encode())
        digest.update(source.read_bytes())
    cache = here / "__pycache__"
    stamp = cache / "torsionkit-kernels.sha1"
    try:
        if stamp.read_text() == digest.hexdigest():
            return False
    except OSError:
        pass
    try:
        for entry in here.rglob("__pycache__/*.nb[ic]"):
            entry.unlink()
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:
        # A read-only install: numba then caches elsewhere, by file, as usual.
        pass
    return True


def ordered_reductions() -> bool:
    """Let LLVM vectorise floating-point sums that must keep their order (process-wide).

    A loop ``s += term(j)`` without fastmath reassoc is then vectorised as
    an ordered reduction: the terms are computed in vector registers
    (packed divide and square root) and added one by one in source order.
    The option decides only which loops are vectorised, never a result (an
    ordered reduction is the scalar loop's sum, bit for bit), so code that
    numba compiled before, or in a process without it, gives the same bits.
    Returns whether the option was set (LLVM 13 or later has it).
    """
    import llvmlite.binding as llvm

    if llvm.llvm_version_info < (13,):
        return False
    llvm.set_option("torsionkit", "-force-ordered-reductions")
    return True


drop_stale_cache(Path(__file__).resolve().parent)
ordered_reductions()
