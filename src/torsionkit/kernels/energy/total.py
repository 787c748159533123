"""Energy of a conformation, and its change when one side of a torsion turns.

Every kernel takes the force field as one argument, ``params``, the
:class:`~torsionkit.kernels.energy.params.EnergyParams` named tuple built by
:meth:`torsionkit.ForceField.kernel_params` (the built-in steric model and
OpenMM imports give the same layout, so one compiled loop serves both; its
members and the pair terms they define are documented in
:mod:`torsionkit.kernels.energy.params`). Coordinates are nm, energies
kJ/mol, arithmetic float64. Kernels validate nothing. Bonds and angles are
absent: a rigid turn about a bond does not change them.

The terms are computed in :mod:`torsionkit.kernels.energy.nonbonded` (ordinary
pairs, no cutoff), :mod:`torsionkit.kernels.energy.cells` (ordinary pairs within a
cutoff) and :mod:`torsionkit.kernels.energy.bonded` (exceptions, torsions, CMAP);
the entry points here dispatch to them. The Monte Carlo loop's one-torsion step
(:mod:`torsionkit.kernels.montecarlo`) puts the same terms together with two aids,
the pair energies of the current frame (:mod:`torsionkit.kernels.energy.paircache`)
and the bonded terms crossing each torsion (:mod:`torsionkit.kernels.energy.crossing`).

Compiled code that knows its pair form ahead (the Monte Carlo loop) passes a
*form*, an instance of one of the empty marker classes `LJScalar`,
`LJVector`, `LJCutoff`, `Buffered` (picked in Python by `form_of`), to
`energy_components_for`, `total_energy_for` and `delta_energy_for`: numba
compiles a marker's own kernels only (its type picks them), so a job never
compiles the pair forms it does not use. The plain entry points
(`energy_components`, `delta_energy_into`) pick the form at run time and
compile them all. A new pair form is one more marker, a case in `form_of`
and in the two ``_for_form`` tables below.
"""

from __future__ import annotations

from functools import cache
from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.extending import overload, register_jitable

from torsionkit.kernels.energy.bonded import (
    bonded_terms,
    cmap_terms,
    delta_cmap,
    delta_exceptions,
    delta_torsions,
    exception_terms,
    torsion_terms,
)
from torsionkit.kernels.energy.buffered import (
    buffered_exceptions,
    buffered_pairs,
    delta_buffered_pairs,
)
from torsionkit.kernels.energy.cells import delta_pairs_cutoff, pairs_cells
from torsionkit.kernels.energy.nonbonded import (
    MIN_VECTOR_ROW,
    PAD,
    R2_FLOOR,
    delta_pairs_all_apart,
    pairs_all,
    pairs_all_scalar,
    pairs_all_scalar_apart,
)
from torsionkit.kernels.energy.params import PAIR_BUFFERED_14_7
from torsionkit.kernels.threads import blocks, on_threads

__all__ = [
    "N_COMPONENTS",
    "R2_FLOOR",
    "Buffered",
    "LJAll",
    "LJCutoff",
    "LJScalar",
    "LJVector",
    "delta_energy",
    "delta_energy_for",
    "delta_energy_into",
    "delta_workspace",
    "energy_components",
    "energy_components_for",
    "energy_components_frames",
    "energy_components_into",
    "form_of",
    "marker_of",
    "total_energy",
    "total_energy_for",
    "total_energy_into",
    "workspace_shape",
]

# R2_FLOOR, the floor of squared pair distances, is defined with the pair
# terms in kernels.nonbonded and re-exported here.

#: Components returned by `energy_components`, in order:
#: lj, coulomb, lj14, coulomb14, torsion, cmap.
N_COMPONENTS = 6


# ------------------------------------------------------------ pair forms
# A marker's members `torsions` and `cmap` are None if the force field has
# no periodic torsions or no CMAP terms (their code is then not compiled),
# else True.
class LJScalar(NamedTuple):
    """Form marker: LJ 12-6 and Coulomb, every pair, the scalar double loop (small molecules)."""

    torsions: object = True
    cmap: object = True


class LJVector(NamedTuple):
    """Form marker: LJ 12-6 and Coulomb, every pair, vectorised rows."""

    torsions: object = True
    cmap: object = True


class LJAll(NamedTuple):
    """Form marker: LJ 12-6 and Coulomb, every pair, the scalar loop or vectorised rows by size.

    One marker for `LJScalar` and `LJVector`, whose choice is made at run time
    as `energy_components` makes it (the same bits): the relaxation kernels
    compile once for both (``kernels.relax.relax_plan``). `form_of` never gives it.
    """

    torsions: object = True
    cmap: object = True


class LJCutoff(NamedTuple):
    """Form marker: LJ 12-6 and reaction-field Coulomb within a cutoff (cell list)."""

    torsions: object = True
    cmap: object = True


class Buffered(NamedTuple):
    """Form marker: MMFF94's buffered 14-7 vdW and buffered Coulomb, every pair."""

    torsions: object = True
    cmap: object = True


def form_of(params, n_atoms: int):
    """The form marker of `params` on `n_atoms` atoms: the branch `energy_components` takes.

    Plain Python (called before a compiled call, never inside one).
    """
    bonded = (
        True if params.tor_atoms.shape[0] > 0 else None,
        True if params.cmap_atoms.shape[0] > 0 else None,
    )
    if params.pair_form == PAIR_BUFFERED_14_7:
        return Buffered(*bonded)
    if params.cutoff > 0.0:
        return LJCutoff(*bonded)
    if n_atoms < 2 * MIN_VECTOR_ROW:
        return LJScalar(*bonded)
    return LJVector(*bonded)


def marker_of(form):
    """(marker class, whether torsion code is compiled, ... CMAP code) of a marker's numba type."""
    torsions, cmap = (not isinstance(t, types.NoneType) for t in form.types)
    return form.instance_class, torsions, cmap


@njit(cache=True)
def energy_components(params, frame):
    """Energy terms of one frame (N, 3): float64 (6,) lj, coulomb, lj14, coulomb14, torsion, cmap.

    With no cutoff every pair is summed exactly (O(N^2)); with a cutoff, a
    cell list finds the pairs in range (O(N)). The pair form is picked at
    run time, as by `form_of` (`energy_components_for` of its marker gives the same bits).
    """
    out = np.zeros(N_COMPONENTS, dtype=np.float64)
    if params.pair_form == PAIR_BUFFERED_14_7:
        buffered_pairs(params, frame, out)
    elif params.cutoff > 0.0:
        pairs_cells(params, frame, out)
    else:
        _pairs_all_by_size(params, frame, out)
    bonded_terms(params, frame, out)
    return out


@njit(cache=True)
def _pairs_all_by_size(params, frame, out):
    """Every ordinary pair without a cutoff: the scalar loop for small systems, else the rows.

    The choice `form_of` makes between `LJScalar` and `LJVector`, made at run
    time (`energy_components`, and `LJAll`'s pairs).
    """
    if frame.shape[0] < 2 * MIN_VECTOR_ROW:
        pairs_all_scalar_apart(params, frame, out)
    else:
        pairs_all(params, frame, out)


def _form_terms(form, params, frame, out):
    """Add the terms of pair form `form` to out (as `energy_components`); compiled code only."""
    raise NotImplementedError("compiled code only")


_PAIR_TERMS = {
    LJAll: (_pairs_all_by_size, exception_terms),
    LJScalar: (pairs_all_scalar, exception_terms),
    LJVector: (pairs_all, exception_terms),
    LJCutoff: (pairs_cells, exception_terms),
    Buffered: (buffered_pairs, buffered_exceptions),
}


# Not inline="always": numba would compile the body twice (to type it, then inlined).
@overload(_form_terms)
def _form_terms_for_form(form, params, frame, out):
    marker, torsions, cmap = marker_of(form)
    pairs, exceptions = _PAIR_TERMS[marker]

    def impl(form, params, frame, out):
        pairs(params, frame, out)
        exceptions(params, frame, out)
        if torsions:  # constants: their branches are pruned before typing
            torsion_terms(params, frame, out)
        if cmap:
            cmap_terms(params, frame, out)

    return impl


@njit(cache=True, inline="always")
def energy_components_for(form, params, frame):
    """`energy_components` of the pair form `form` (a marker instance, e.g. ``form_of(...)``)."""
    return energy_components_into(form, params, frame, np.empty(N_COMPONENTS, dtype=np.float64))


@njit(cache=True, inline="always")
def energy_components_into(form, params, frame, out):
    """`energy_components_for` written into `out` (>= 6,) float64 (overwritten); returns it.

    Element by element: a caller's row assignment of the result would compile
    numba's shape-mismatch message (seconds on a first run).
    """
    for k in range(N_COMPONENTS):
        out[k] = 0.0
    _form_terms(form, params, frame, out)
    return out


@njit(cache=True)
def total_energy(params, frame):
    """Total energy of one frame (N, 3) float64, kJ/mol."""
    return energy_components(params, frame).sum()


@njit(cache=True)
def total_energy_for(form, params, frame):
    """`total_energy` of the pair form `form` (a marker instance)."""
    return total_energy_into(form, params, frame, np.empty(N_COMPONENTS, dtype=np.float64))


@njit(cache=True, inline="always")
def total_energy_into(form, params, frame, terms):
    """`total_energy_for` with the caller's scratch `terms` (>= 6,) float64 (overwritten).

    The components are summed in order from 0.0, as ``ndarray.sum`` does, so
    the bits are those of ``energy_components_for(...).sum()``.
    """
    energy_components_into(form, params, frame, terms)
    total = 0.0
    for k in range(N_COMPONENTS):
        total += terms[k]
    return total


def energy_components_frames(params, xyz):
    """`energy_components` of every frame of xyz (F, N, 3): float64 (F, 6).

    Plain Python: the compiled loop is that of the pair form of `params`
    only (`form_of`), so a job compiles no other form's kernels (a cell
    list's for a force field without a cutoff, say). The same bits. Blocks
    of frames run on the process's threads (``kernels.threads``) where the
    work pays for them.
    """
    form = form_of(params, xyz.shape[1])
    out = np.empty((xyz.shape[0], N_COMPONENTS), dtype=np.float64)
    bounds = blocks(xyz.shape[0], xyz.shape[1])

    def block(b):
        lo, hi = bounds[b], bounds[b + 1]
        _energy_components_frames(form, params, xyz[lo:hi], out[lo:hi])

    on_threads(block, len(bounds) - 1)
    return out


@njit(cache=True, nogil=True)
def _energy_components_frames(form, params, xyz, out):
    """`energy_components_frames` of the pair form `form` (a marker instance) into out (F, 6)."""
    for f in range(xyz.shape[0]):
        energy_components_into(form, params, xyz[f], out[f])


@njit(cache=True, inline="always")
def delta_workspace(params, n_atoms):
    """Work space for `delta_energy_into` on `n_atoms` atoms: a float64 (rows, cols) array.

    Its contents need no initialisation and are garbage between calls; one
    array serves any number of sequential calls (not concurrent ones).
    """
    return np.empty(workspace_shape(params.cutoff, n_atoms), dtype=np.float64)


@register_jitable
def workspace_shape(cutoff, n_atoms):
    """(rows, cols) of `delta_workspace`; plain Python when called from Python.

    With no cutoff (`cutoff` <= 0), 8 rows: the fixed atoms' 7 columns and
    `_slot`'s row; with one, `_slot`'s only. Columns padded to `PAD`.
    """
    rows = 8 if cutoff <= 0.0 else 1
    return rows, (n_atoms + PAD - 1) // PAD * PAD


@njit(cache=True)
def delta_energy(params, frame, moving, moving_mask, new_moving_xyz):
    """E(after) - E(before) when the atoms `moving` go rigidly to `new_moving_xyz`.

    Parameters
    ----------
    params : EnergyParams
        From ``ForceField.kernel_params()``.
    frame : float64 (N, 3)
        Current coordinates; not modified.
    moving : int64 (M,)
        Atoms that move (distinct).
    moving_mask : uint8 or bool (N,)
        1 exactly on `moving`.
    new_moving_xyz : float64 (M, 3)
        Their new positions, row m for atom moving[m].

    Only the terms coupling a moving atom with a fixed one are evaluated, so
    the result is exact for a rigid motion of the moving set (a torsion move)
    and ignores any change inside it otherwise. Cost: with no cutoff
    O(M (N - M)); with a cutoff O(N) cheap box tests plus O(M x neighbours).
    This allocates its work space on every call; a loop of many calls passes
    one from `delta_workspace` to `delta_energy_into` instead (same result,
    bit for bit).
    """
    if moving.shape[0] == 0:
        return 0.0
    work = delta_workspace(params, frame.shape[0])
    return delta_energy_into(params, frame, moving, moving_mask, new_moving_xyz, work)


@njit(cache=True, inline="always")
def delta_energy_into(params, frame, moving, moving_mask, new_moving_xyz, work):
    """`delta_energy` with caller-owned work space: nothing is allocated with no cutoff.

    `work` is ``delta_workspace(params, N)`` (any contents; overwritten).
    Inlined into its caller, which saves passing `params` through one more
    compiled call. With a cutoff, the cell search still allocates its own
    (O(M + neighbours)) arrays. The pair form is picked at run time (as by
    `form_of`; ``delta_energy_for`` of its marker sums the same terms in the same order).
    """
    m = moving.shape[0]
    if m == 0:
        return 0.0
    cutoff = params.cutoff
    slot = _slot(moving, work)
    p = params
    buffered = p.pair_form == PAIR_BUFFERED_14_7
    if buffered:
        delta = delta_buffered_pairs(params, frame, moving, moving_mask, new_moving_xyz)
    else:
        delta = _delta_exceptions(params, frame, moving, moving_mask, new_moving_xyz, work)
    if params.tor_atoms.shape[0] > 0:
        delta += _delta_torsions(params, frame, moving, moving_mask, new_moving_xyz, slot)
    if params.cmap_atoms.shape[0] > 0:
        delta += _delta_cmap(params, frame, moving, moving_mask, new_moving_xyz, slot)
    if buffered:
        pass  # every pair term is in delta_buffered_pairs
    elif cutoff > 0.0:
        delta += delta_pairs_cutoff(params, frame, moving, moving_mask, new_moving_xyz)
    else:
        delta += _delta_all(params, frame, moving, moving_mask, new_moving_xyz, work)
    return delta


def delta_energy_for(form, params, frame, moving, moving_mask, new_moving_xyz, work):
    """`delta_energy_into` of the pair form `form` (a marker instance); compiled code only.

    Inlined, and typed for that form alone.
    """
    raise NotImplementedError("compiled code only")


@njit(cache=True, inline="always")
def _slot(moving, work):
    """Row `slot` of `work`: slot[a] is the row in `moving` of a moving atom a, as float.

    With no cutoff, rows 0-6 of `work` are the fixed atoms' columns and row 7
    `slot` (slot[a] is also the column of a fixed atom a); with a cutoff only `slot`.
    """
    slot = work[work.shape[0] - 1]
    for r in range(moving.shape[0]):
        slot[moving[r]] = r
    return slot


@njit(cache=True, inline="always")
def _delta_exceptions(params, frame, moving, moving_mask, new_moving_xyz, work):
    p = params
    return delta_exceptions(
        p.exc_qq, p.exc_sigma, p.exc_eps, p.exc_offsets, p.exc_partner, p.exc_id,
        frame, moving, moving_mask, new_moving_xyz,
    )  # fmt: skip


@njit(cache=True, inline="always")
def _delta_buffered(params, frame, moving, moving_mask, new_moving_xyz, work):
    return delta_buffered_pairs(params, frame, moving, moving_mask, new_moving_xyz)


@njit(cache=True, inline="always")
def _delta_torsions(params, frame, moving, moving_mask, new_moving_xyz, slot):
    p = params
    return delta_torsions(
        p.tor_atoms, p.tor_n, p.tor_phase, p.tor_k, p.tor_offsets, p.tor_ids,
        frame, moving, moving_mask, new_moving_xyz, slot,
    )  # fmt: skip


@njit(cache=True, inline="always")
def _delta_cmap(params, frame, moving, moving_mask, new_moving_xyz, slot):
    p = params
    return delta_cmap(
        p.cmap_atoms, p.cmap_map, p.cmap_coeff, p.cmap_size, p.cmap_offsets, p.cmap_ids,
        frame, moving, moving_mask, new_moving_xyz, slot,
    )  # fmt: skip


@njit(cache=True, inline="always")
def _delta_all(params, frame, moving, moving_mask, new_moving_xyz, work):
    p = params
    lj, el = delta_pairs_all_apart(
        p.half_sigma, p.sqrt_eps, p.charge, p.exc_offsets, p.exc_partner,
        frame, moving, moving_mask, new_moving_xyz, work,
    )  # fmt: skip
    return lj + params.coulomb * el


@njit(cache=True, inline="always")
def _delta_cutoff(params, frame, moving, moving_mask, new_moving_xyz, work):
    return delta_pairs_cutoff(params, frame, moving, moving_mask, new_moving_xyz)


# Per form: the first term (exceptions, or MMFF's every pair) and the
# ordinary pairs added last (None: none apart).
_DELTA = {
    LJAll: (_delta_exceptions, _delta_all),
    LJScalar: (_delta_exceptions, _delta_all),
    LJVector: (_delta_exceptions, _delta_all),
    LJCutoff: (_delta_exceptions, _delta_cutoff),
    Buffered: (_delta_buffered, None),
}


@cache
def _delta_body(marker, torsions, cmap, inline):
    """`delta_energy_into` of one pair form, with or without torsion and CMAP code.

    One order for every form: the first term, torsions, CMAP, the ordinary
    pairs. `torsions`, `cmap` and `apart` are constants of the closure: numba
    prunes their branches before typing. Inlined into its caller, or (not
    `inline`) compiled on its own, once per process and form.
    """
    first, pairs = _DELTA[marker]
    apart = pairs is not None
    if not apart:
        pairs = first  # never called

    def body(params, frame, moving, moving_mask, new_moving_xyz, work):
        if moving.shape[0] == 0:
            return 0.0
        slot = _slot(moving, work)
        delta = first(params, frame, moving, moving_mask, new_moving_xyz, work)
        if torsions and params.tor_atoms.shape[0] > 0:
            delta += _delta_torsions(params, frame, moving, moving_mask, new_moving_xyz, slot)
        if cmap and params.cmap_atoms.shape[0] > 0:
            delta += _delta_cmap(params, frame, moving, moving_mask, new_moving_xyz, slot)
        if apart:
            delta += pairs(params, frame, moving, moving_mask, new_moving_xyz, work)
        return delta

    # Not cached: only ever compiled into (cached) callers.
    return njit(inline="always")(body) if inline else njit(body)


# inline="always": the loop's generic step calls it per component. Its body
# is inlined too only without torsion code: numba types an inlined function
# again inside each caller, level by level, and with the torsion terms that
# took ~20-30 s of a first run (a relaxation's one-torsion trial alone 29-31 s
# against 8.7-11 s; the peptide's backbone shears under amber14 52 s against
# 33 s), for no measurable speed (docs/benchmarks.md, "First run").
@overload(delta_energy_for, inline="always")
def _delta_energy_for_form(form, params, frame, moving, moving_mask, new_moving_xyz, work):
    marker, torsions, cmap = marker_of(form)
    body = _delta_body(marker, torsions, cmap, not torsions)

    def impl(form, params, frame, moving, moving_mask, new_moving_xyz, work):
        return body(params, frame, moving, moving_mask, new_moving_xyz, work)

    return impl
