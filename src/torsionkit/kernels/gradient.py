"""Analytic gradients in torsion space: the descent of :mod:`torsionkit.kernels.descent`.

Each BFGS step of a relaxation needs dE/dtheta of every relaxed torsion: by
central differences that is 2 one-torsion trials per torsion, ~20 total
energies on the 140-atom peptide; from the Cartesian gradient
(:func:`cartesian_gradient`) it is one pass over the pairs and a torque sum
over each moving side (:func:`torsion_gradient`). The gradient is written for
LJ + plain Coulomb and MMFF94's buffered forms over all pairs with exceptions
and periodic torsions (the steric model, MMFF94, OpenMM imports without a
cutoff or CMAP: :func:`analytic_gradient_supported`); other force fields take
the differences.

The LJ pair pass sums the pairs' energy on the way to their forces: a
descent's trial point then costs one pass over the pairs, not a total energy
followed by a gradient; it visits each pair from both rows, so that its
loops sum nothing across a row and are vectorised (`_lj_coulomb_gradient`).
Coordinates nm, energies kJ/mol, float64; kernels validate nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import overload

from torsionkit.kernels.dihedral import dihedral_yx
from torsionkit.kernels.energy.bonded import _MAX_RECURRENCE, exception_energy
from torsionkit.kernels.energy.buffered import buffered_exceptions, buffered_pairs
from torsionkit.kernels.energy.nonbonded import R2_FLOOR, lj_columns
from torsionkit.kernels.energy.params import PAIR_BUFFERED_14_7, PAIR_LJ_COULOMB
from torsionkit.kernels.energy.total import N_COMPONENTS, Buffered, marker_of

__all__ = [
    "analytic_gradient_supported",
    "cartesian_gradient",
    "cartesian_gradient_for",
    "torsion_gradient",
]


def analytic_gradient_supported(params) -> bool:
    """True if `cartesian_gradient` covers every term of this force field.

    Plain Python (a job asks once, before its compiled calls).
    """
    return bool(
        params.pair_form in (PAIR_LJ_COULOMB, PAIR_BUFFERED_14_7)
        and params.cutoff <= 0.0
        and params.cmap_atoms.shape[0] == 0
    )


@njit(cache=True, inline="always")
def _buffered_de_dr2(rstar, eps, qq, r2, buffer, power):
    """dE/d(r^2) of MMFF's buffered 14-7 vdW and buffered Coulomb (`buffered_pair`)."""
    if r2 < R2_FLOOR:
        return 0.0
    r = math.sqrt(r2)
    de_dr = 0.0
    if eps != 0.0:
        rs2 = rstar * rstar
        rs7 = rs2 * rs2 * rs2 * rstar
        r7 = r2 * r2 * r2 * r
        shifted = r + 0.07 * rstar
        a = 1.07 * rstar / shifted
        a7 = a * a * a
        a7 = a7 * a7 * a
        inner = r7 + 0.12 * rs7
        b = 1.12 * rs7 / inner
        de_dr += eps * a7 * (-7.0 * (b - 2.0) / shifted - 7.0 * (r7 / r) * b / inner)
    if qq != 0.0:
        d = r + buffer
        de_dr -= qq / (d * d) if power == 1 else 2.0 * qq / (d * d * d)
    return de_dr / (2.0 * r)


@njit(cache=True, inline="always")
def _lj_coulomb_de_dr2(sig, eps, qq, r2):
    """dE/d(r^2) of 4 eps ((sig^2/r2)^6 - (sig^2/r2)^3) + qq / r; 0 below the r2 floor."""
    if r2 < R2_FLOOR:
        return 0.0
    inv_r2 = 1.0 / r2
    de = 0.0
    if eps != 0.0:
        s6 = sig * sig * inv_r2
        s6 = s6 * s6 * s6
        de += 4.0 * eps * (3.0 * s6 - 6.0 * s6 * s6) * inv_r2
    if qq != 0.0:
        de -= 0.5 * qq * math.sqrt(inv_r2) * inv_r2
    return de


@njit(cache=True, inline="always")
def _add_pair(grad, frame, a, b, de):
    for d in range(3):
        f = 2.0 * de * (frame[a, d] - frame[b, d])
        grad[a, d] += f
        grad[b, d] -= f


@njit(cache=True)
def cartesian_gradient(params, frame, grad):
    """dE/dr (N, 3) kJ/mol/nm of one frame into grad; returns its total energy (kJ/mol).

    For `analytic_gradient_supported` fields: ordinary pairs (every pair not
    an exception), exceptions and periodic torsions, the terms of
    :func:`torsionkit.kernels.energy.total.total_energy` for those force
    fields. The energy equals ``total_energy`` up to rounding: the LJ form's
    pairs and exceptions, and the torsions, are summed in the gradient's
    passes, in other orders.
    """
    p = params
    if p.pair_form == PAIR_BUFFERED_14_7:
        energy = _buffered_energy_gradient(p, frame, grad)
    else:
        energy = _lj_coulomb_gradient(p, frame, grad)
    return energy + _torsions_gradient(p, frame, grad)


def cartesian_gradient_for(form, params, frame, grad):
    """`cartesian_gradient` of the pair form `form` (a marker instance); compiled code only.

    Only that form's pair gradient is compiled, and the torsion terms' only
    if the marker has them (the same bits: without torsions they add 0.0).
    """
    raise NotImplementedError("compiled code only")


@overload(cartesian_gradient_for)
def _cartesian_gradient_of_form(form, params, frame, grad):
    marker, torsions, _ = marker_of(form)
    pairs = _buffered_energy_gradient if marker is Buffered else _lj_coulomb_gradient

    def impl(form, params, frame, grad):
        energy = pairs(params, frame, grad)
        if torsions:  # a constant: its branch is pruned before typing
            energy += _torsions_gradient(params, frame, grad)
        return energy

    return impl


@njit(cache=True)
def _buffered_energy_gradient(p, frame, grad):
    """MMFF94's pairs and exceptions: grad = their dE/dr; returns their energy (kJ/mol)."""
    _buffered_gradient(p, frame, grad)
    out = np.zeros(N_COMPONENTS, dtype=np.float64)
    buffered_pairs(p, frame, out)
    buffered_exceptions(p, frame, out)
    return out.sum()


@njit(cache=True)
def _buffered_gradient(p, frame, grad):
    """Ordinary pairs and exceptions of MMFF94's forms: grad = their dE/dr."""
    vt, rstar, eps, q = p.vdw_type, p.vdw_rstar, p.vdw_eps, p.charge
    offsets, partners = p.exc_offsets, p.exc_partner
    buffer, power = p.elec_buffer, p.elec_power
    n = frame.shape[0]
    grad[:] = 0.0
    w = np.ones(n, dtype=np.float64)
    for i in range(n):
        w[i] = 0.0
        for ptr in range(offsets[i], offsets[i + 1]):
            w[partners[ptr]] = 0.0
        ti = vt[i]
        cq = p.coulomb * q[i]
        gx = 0.0
        gy = 0.0
        gz = 0.0
        for j in range(n):
            if w[j] == 0.0:
                continue
            dx = frame[i, 0] - frame[j, 0]
            dy = frame[i, 1] - frame[j, 1]
            dz = frame[i, 2] - frame[j, 2]
            de = _buffered_de_dr2(
                rstar[ti, vt[j]], eps[ti, vt[j]], cq * q[j], dx * dx + dy * dy + dz * dz,
                buffer, power,
            )  # fmt: skip
            gx += de * dx
            gy += de * dy
            gz += de * dz
        grad[i, 0] = 2.0 * gx
        grad[i, 1] = 2.0 * gy
        grad[i, 2] = 2.0 * gz
        w[i] = 1.0
        for ptr in range(offsets[i], offsets[i + 1]):
            w[partners[ptr]] = 1.0
    pairs = p.exc_pairs
    for e in range(pairs.shape[0]):
        if p.exc_qq[e] == 0.0 and p.exc_eps[e] == 0.0:
            continue
        a = pairs[e, 0]
        b = pairs[e, 1]
        dx = frame[a, 0] - frame[b, 0]
        dy = frame[a, 1] - frame[b, 1]
        dz = frame[a, 2] - frame[b, 2]
        de = _buffered_de_dr2(
            p.exc_sigma[e], p.exc_eps[e], p.exc_qq[e], dx * dx + dy * dy + dz * dz, buffer, power
        )
        _add_pair(grad, frame, a, b, de)


@njit(cache=True, inline="always")
def _column_lj_coulomb(i, x, y, z, h, s, q, w, gx, gy, gz, elj, eel, si, qi, a4, c2):
    """Row i of the pair pass over every column j: pair (i, j)'s share into j's sums.

    elj[j] gets s_i s_j (s6^2 - s6), eel[j] q_i q_j / r, and gx, gy, gz of
    atom j dE/d(r^2) times (r_j - r_i) (the half gradient, without its factor
    2); `a4` is 4 s_i, `c2` half coulomb q_i. Weights w: 0 on i itself and its
    exception partners. Nothing is summed across j, so LLVM vectorises the
    loop; unsigned indices, since with a signed start numba wraps negative ones.
    """
    xi, yi, zi, hi = x[i], y[i], z[i], h[i]
    for j in range(np.uint64(0), np.uint64(x.shape[0])):
        dx = x[j] - xi
        dy = y[j] - yi
        dz = z[j] - zi
        r2 = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        inv_r2 = 1.0 / r2
        inv_r = math.sqrt(inv_r2)
        sig = hi + h[j]
        s6 = sig * sig * inv_r2
        s6 = s6 * s6 * s6
        wj = w[j]
        elj[j] += wj * si * s[j] * (s6 * s6 - s6)
        eel[j] += wj * qi * q[j] * inv_r
        de = wj * (a4 * s[j] * (3.0 * s6 - 6.0 * s6 * s6) - c2 * q[j] * inv_r) * inv_r2
        gx[j] += de * dx
        gy[j] += de * dy
        gz[j] += de * dz


@njit(cache=True, inline="always")
def _column_lj(i, x, y, z, h, s, w, gx, gy, gz, elj, si, a4):
    """`_column_lj_coulomb` of an uncharged atom i: no square root."""
    xi, yi, zi, hi = x[i], y[i], z[i], h[i]
    for j in range(np.uint64(0), np.uint64(x.shape[0])):
        dx = x[j] - xi
        dy = y[j] - yi
        dz = z[j] - zi
        r2 = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        inv_r2 = 1.0 / r2
        sig = hi + h[j]
        s6 = sig * sig * inv_r2
        s6 = s6 * s6 * s6
        wj = w[j]
        elj[j] += wj * si * s[j] * (s6 * s6 - s6)
        de = wj * a4 * s[j] * (3.0 * s6 - 6.0 * s6 * s6) * inv_r2
        gx[j] += de * dx
        gy[j] += de * dy
        gz[j] += de * dz


# No runtime refcounts: the column views are the caller's, and their atomic
# increfs and decrefs at every row cost a third of the pass.
@njit(cache=True, _nrt=False)
def _pair_columns(x, y, z, h, s, q, w, gx, gy, gz, elj, eel, offsets, partners, coulomb):
    """Every ordinary pair from both of its rows into the per-atom sums (`_column_lj_coulomb`)."""
    for i in range(x.shape[0]):
        s_i = s[i]
        q_i = q[i]
        if s_i == 0.0 and q_i == 0.0:
            continue  # every pair of atom i is 0
        w[i] = 0.0
        for ptr in range(offsets[i], offsets[i + 1]):
            w[partners[ptr]] = 0.0
        if q_i == 0.0:
            _column_lj(i, x, y, z, h, s, w, gx, gy, gz, elj, s_i, 4.0 * s_i)
        else:
            _column_lj_coulomb(
                i, x, y, z, h, s, q, w, gx, gy, gz, elj, eel, s_i, q_i, 4.0 * s_i,
                0.5 * coulomb * q_i,
            )  # fmt: skip
        w[i] = 1.0
        for ptr in range(offsets[i], offsets[i + 1]):
            w[partners[ptr]] = 1.0


@njit(cache=True)
def _lj_coulomb_gradient(p, frame, grad):
    """Ordinary pairs and exceptions of LJ + plain Coulomb: grad = their dE/dr.

    Returns the energy of both (kJ/mol): the pair pass computes it on the
    way, so a descent's trial point costs one pass over the pairs, not a
    total energy and then a gradient. Each pair is visited from both of its
    rows, each visit adding to one atom's sums only: twice the pairs, but
    vectorised, where one visit adding to both atoms sums along the row and
    is not (docs/algorithms.md, "The gradient's pair pass"). Every sum runs
    over the rows in order, so the result does not depend on the vector width.
    """
    n = frame.shape[0]
    buf = np.zeros((12, n), dtype=np.float64)
    x, y, z, h, s, qc, w = lj_columns(p, frame, buf)
    gx, gy, gz, elj, eel = buf[7], buf[8], buf[9], buf[10], buf[11]
    _pair_columns(x, y, z, h, s, qc, w, gx, gy, gz, elj, eel, p.exc_offsets, p.exc_partner,
                  p.coulomb)  # fmt: skip
    lj_sum = 0.0
    el_sum = 0.0
    for a in range(n):
        grad[a, 0] = 2.0 * gx[a]
        grad[a, 1] = 2.0 * gy[a]
        grad[a, 2] = 2.0 * gz[a]
        lj_sum += elj[a]
        el_sum += eel[a]
    pairs = p.exc_pairs
    exceptions = 0.0
    for e in range(pairs.shape[0]):
        qq, sig, eps = p.exc_qq[e], p.exc_sigma[e], p.exc_eps[e]
        if qq == 0.0 and eps == 0.0:
            continue
        a = pairs[e, 0]
        b = pairs[e, 1]
        dx = frame[a, 0] - frame[b, 0]
        dy = frame[a, 1] - frame[b, 1]
        dz = frame[a, 2] - frame[b, 2]
        r2 = dx * dx + dy * dy + dz * dz
        lj, el = exception_energy(qq, sig, eps, r2)  # the energy kernels' one definition
        exceptions += lj + el
        _add_pair(grad, frame, a, b, _lj_coulomb_de_dr2(sig, eps, qq, r2))
    # each pair was summed twice
    return 2.0 * lj_sum + 0.5 * p.coulomb * el_sum + exceptions


@njit(cache=True, inline="always")
def _cos_sin_term(c, s, n, phase):
    """(cos, sin) of n phi - phase from c = cos phi, s = sin phi, as ``bonded.periodic``.

    Integer n by de Moivre's recurrence (no trigonometry for the phases 0 and
    pi, all of amber's); others by atan2, cos and sin.
    """
    ni = int(n)
    if ni != n or ni < 0 or ni > _MAX_RECURRENCE:
        angle = n * math.atan2(s, c) - phase
        return math.cos(angle), math.sin(angle)
    cn = 1.0
    sn = 0.0
    for _ in range(ni):
        cn, sn = cn * c - sn * s, sn * c + cn * s
    if phase == 0.0:
        return cn, sn
    if phase == math.pi:
        return -cn, -sn
    cp, sp = math.cos(phase), math.sin(phase)
    return cn * cp + sn * sp, sn * cp - cn * sp


@njit(cache=True)
def _torsions_gradient(p, frame, grad):
    """Add the periodic torsions' dE/dr to grad; returns their energy (kJ/mol).

    Terms on one quartet are consecutive (as the energy kernels read them):
    each run shares one dihedral and one set of its derivatives.
    """
    atoms = p.tor_atoms
    n_terms = atoms.shape[0]
    energy = 0.0
    t = 0
    while t < n_terms:
        i, j, k, l = atoms[t, 0], atoms[t, 1], atoms[t, 2], atoms[t, 3]  # noqa: E741
        end = t + 1
        while (
            end < n_terms
            and atoms[end, 0] == i
            and atoms[end, 1] == j
            and atoms[end, 2] == k
            and atoms[end, 3] == l
        ):
            end += 1
        # Blondel & Karplus (1996): F = r_i - r_j, G = r_j - r_k, H = r_l - r_k.
        fx, fy, fz = frame[i, 0] - frame[j, 0], frame[i, 1] - frame[j, 1], frame[i, 2] - frame[j, 2]
        gx, gy, gz = frame[j, 0] - frame[k, 0], frame[j, 1] - frame[k, 1], frame[j, 2] - frame[k, 2]
        hx, hy, hz = frame[l, 0] - frame[k, 0], frame[l, 1] - frame[k, 1], frame[l, 2] - frame[k, 2]
        # phi with the energy kernels' formula (IUPAC sign; (1, 0) where undefined), then dE/dphi.
        y, x, _, _ = dihedral_yx(-fx, -fy, -fz, -gx, -gy, -gz, hx, hy, hz)
        rho = math.sqrt(x * x + y * y)
        c, sn1 = (x / rho, y / rho) if rho > 0.0 else (1.0, 0.0)
        de = 0.0
        for u in range(t, end):
            cos_term, sin_term = _cos_sin_term(c, sn1, p.tor_n[u], p.tor_phase[u])
            energy += p.tor_k[u] * (1.0 + cos_term)
            de -= p.tor_k[u] * p.tor_n[u] * sin_term
        t = end
        ax, ay, az = fy * gz - fz * gy, fz * gx - fx * gz, fx * gy - fy * gx
        bx, by, bz = hy * gz - hz * gy, hz * gx - hx * gz, hx * gy - hy * gx
        a2 = ax * ax + ay * ay + az * az
        b2 = bx * bx + by * by + bz * bz
        g = math.sqrt(gx * gx + gy * gy + gz * gz)
        if a2 < 1e-24 or b2 < 1e-24 or g < 1e-12:
            continue
        fg = (fx * gx + fy * gy + fz * gz) / (a2 * g)
        hg = (hx * gx + hy * gy + hz * gz) / (b2 * g)
        ca = g / a2
        cb = g / b2
        for d, ad, bd in ((0, ax, bx), (1, ay, by), (2, az, bz)):
            di = -ca * ad
            dl = cb * bd
            dj = ca * ad + fg * ad - hg * bd
            dk = -cb * bd - fg * ad + hg * bd
            grad[i, d] += de * di
            grad[j, d] += de * dj
            grad[k, d] += de * dk
            grad[l, d] += de * dl
    return energy


@njit(cache=True)
def torsion_gradient(frame, quartets, moving, offsets, cartesian, out):
    """dE/dtheta (T,) of each torsion's turn from the Cartesian gradient (N, 3).

    Turning torsion t by theta moves each atom a of its side at
    u x (r_a - r_j) (u the unit axis j -> k), so dE/dtheta = u . sum_a
    (r_a - r_j) x dE/dr_a: the torque of the gradient about the bond.
    """
    for t in range(quartets.shape[0]):
        j = quartets[t, 1]
        k = quartets[t, 2]
        ux, uy, uz = frame[k, 0] - frame[j, 0], frame[k, 1] - frame[j, 1], frame[k, 2] - frame[j, 2]
        norm = math.sqrt(ux * ux + uy * uy + uz * uz)
        tx = 0.0
        ty = 0.0
        tz = 0.0
        for m in range(offsets[t], offsets[t + 1]):
            a = moving[m]
            rx, ry, rz = (
                frame[a, 0] - frame[j, 0],
                frame[a, 1] - frame[j, 1],
                frame[a, 2] - frame[j, 2],
            )
            gx, gy, gz = cartesian[a, 0], cartesian[a, 1], cartesian[a, 2]
            tx += ry * gz - rz * gy
            ty += rz * gx - rx * gz
            tz += rx * gy - ry * gx
        out[t] = (ux * tx + uy * ty + uz * tz) / norm
