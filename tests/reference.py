"""Plain-numpy references that the compiled kernels are held to.

Written independently of torsionkit's kernels, for clarity over speed:

- rotation: the seven steps of G. Murray's derivation, T^-1 Rx^-1 Ry^-1 Rz(θ)
  Ry Rx T, as explicit 4x4 matrices multiplied together;
- dihedral: the angle between the normals of the planes i-j-k and j-k-l by
  arccos, with its sign from the triple product;
- torsion moves: rotate the moving atoms one by one with the seven-step matrix.

Angles are radians here.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "boltzmann_grid",
    "bonded_distances",
    "buffered_energy",
    "cutoff_pair_matrix",
    "dihedral",
    "metropolis_chain",
    "moving_side",
    "nonbonded_energy",
    "ordered_delta_pairs",
    "ordered_pairs",
    "reachable",
    "ring_bonds",
    "rotate",
    "scan_axis",
    "set_torsion",
    "seven_step_matrix",
    "splitmix64",
    "torsion_energy",
]


def _translation(offset) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = offset
    return m


def seven_step_matrix(point, direction, theta) -> np.ndarray:
    """Murray's seven-step product for the axis through `point` along `direction`.

    1. T moves `point` to the origin;
    2. Rx turns the axis about x into the xz-plane;
    3. Ry turns it about y onto the z-axis;
    4. Rz(θ) is the rotation itself;
    5-7. Ry^-1, Rx^-1, T^-1 undo steps 3, 2, 1.

    Rx divides by d = sqrt(v² + w²), which vanishes for an axis along x: there
    the axis already lies in the xz-plane, so Rx is the identity.
    """
    u, v, w = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    t = _translation(-np.asarray(point, dtype=np.float64))
    d = np.hypot(v, w)
    rx = np.eye(4)
    if d > 1e-300:
        rx[1:3, 1:3] = [[w / d, -v / d], [v / d, w / d]]
    ry = np.eye(4)
    ry[0, 0], ry[0, 2], ry[2, 0], ry[2, 2] = d, -u, u, d
    rz = np.eye(4)
    c, s = np.cos(theta), np.sin(theta)
    rz[:2, :2] = [[c, -s], [s, c]]
    # The inverses of rotations are their transposes; of T, the opposite shift.
    t_inv = _translation(np.asarray(point, dtype=np.float64))
    return t_inv @ rx.T @ ry.T @ rz @ ry @ rx @ t


def rotate(xyz, point, direction, theta) -> np.ndarray:
    """Rotate points (..., 3) with the seven-step matrix; float64 result."""
    m = seven_step_matrix(point, direction, theta)
    pts = np.asarray(xyz, dtype=np.float64)
    homogeneous = np.concatenate([pts, np.ones((*pts.shape[:-1], 1))], axis=-1)
    return (homogeneous @ m.T)[..., :3]


def dihedral(p0, p1, p2, p3) -> float:
    """Dihedral of four points in radians, (-pi, pi], by arccos of the plane normals.

    Returns nan when either plane is undefined (collinear points).
    """
    p0, p1, p2, p3 = (np.asarray(p, dtype=np.float64) for p in (p0, p1, p2, p3))
    b1, b2, b3 = p1 - p0, p2 - p1, p3 - p2
    n1 = np.cross(b1, b2)
    n2 = np.cross(b2, b3)
    if np.linalg.norm(n1) <= 1e-6 * np.linalg.norm(b1) * np.linalg.norm(b2) or np.linalg.norm(
        n2
    ) <= 1e-6 * np.linalg.norm(b2) * np.linalg.norm(b3):
        return float("nan")
    cos_angle = np.dot(n1, n2) / (np.linalg.norm(n1) * np.linalg.norm(n2))
    angle = np.arccos(np.clip(cos_angle, -1.0, 1.0))
    # Positive when, looking down b2, the far bond turns clockwise from the near one.
    if np.dot(np.cross(n1, n2), b2) < 0:
        angle = -angle
    return float(np.pi if angle <= -np.pi else angle)


def set_torsion(frame, quartet, moving, target, moving_side_is_last=True) -> np.ndarray:
    """Set one dihedral of one frame (N, 3) by rotating the `moving` atoms about j -> k."""
    out = np.asarray(frame, dtype=np.float64).copy()
    i, j, k, l = quartet  # noqa: E741
    current = dihedral(out[i], out[j], out[k], out[l])
    delta = target - current
    theta = delta if moving_side_is_last else -delta
    moving = np.asarray(moving)
    out[moving] = rotate(out[moving], out[j], out[k] - out[j], theta)
    return out


# --- dihedral scans (issue 6) ---------------------------------------------------------------


def scan_axis(spacing, lo=None, hi=None) -> list[float]:
    """TorsionDrive grid angles by brute force: every whole multiple k of `spacing` from -180.

    The full axis is -180 + k * spacing for k = 1 .. 360 / spacing. With a window,
    walk k upwards through two turns and keep -180 + k * spacing in [lo, hi],
    then wrap each kept angle into (-180, 180].
    """
    n = round(360.0 / spacing)
    ks = range(1, n + 1) if lo is None else range(1, 2 * n + 1)
    kept = []
    for k in ks:
        angle = -180.0 + k * spacing
        if lo is None or lo - 1e-9 <= angle <= hi + 1e-9:
            kept.append(angle - 360.0 if angle > 180.0 + 1e-9 else angle)
    return kept


def splitmix64(seed: int, n: int) -> list[int]:
    """The first `n` outputs of Vigna's splitmix64 for `seed`, with Python integers."""
    mask = (1 << 64) - 1
    state = seed & mask
    out = []
    for _ in range(n):
        state = (state + 0x9E3779B97F4A7C15) & mask
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        out.append(z ^ (z >> 31))
    return out


# --------------------------------------------------------------------------
# Energy (issue 4): OpenMM's NonbondedForce and PeriodicTorsionForce written out
# with full distance matrices, and the 1-2/1-3/1-4 pairs by breadth-first search.


def bonded_distances(n_atoms, bonds, max_depth=3) -> dict:
    """{(a, b): d} for a < b at bond-graph distance d <= max_depth, by BFS from each atom."""
    adjacency = [[] for _ in range(n_atoms)]
    for a, b in bonds:
        adjacency[int(a)].append(int(b))
        adjacency[int(b)].append(int(a))
    out = {}
    for start in range(n_atoms):
        depth = {start: 0}
        frontier = [start]
        for d in range(1, max_depth + 1):
            nxt = []
            for atom in frontier:
                for nb in adjacency[atom]:
                    if nb not in depth:
                        depth[nb] = d
                        nxt.append(nb)
            frontier = nxt
        for other, d in depth.items():
            if other > start:
                out[(start, other)] = d
    return out


def close_pairs(a, cutoff, b=None):
    """(i, j, distance) of every pair at most `cutoff` apart, from the distance matrix.

    The matrix in blocks of 256 rows; without `b`, pairs of `a` with i < j.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    other = a if b is None else np.asarray(b, dtype=np.float64).reshape(-1, 3)
    found = [np.zeros(0, dtype=np.int64)] * 2 + [np.zeros(0)]
    for start in range(0, a.shape[0], 256):
        block = a[start : start + 256]
        distance = np.sqrt(((block[:, None, :] - other[None, :, :]) ** 2).sum(axis=2))
        near = distance <= cutoff
        if b is None:
            rows = np.arange(start, start + len(block))
            near &= np.arange(other.shape[0])[None, :] > rows[:, None]
        i, j = np.nonzero(near)
        found = [np.concatenate([found[0], i + start]), np.concatenate([found[1], j]),
                 np.concatenate([found[2], distance[i, j]])]  # fmt: skip
    return found[0], found[1], found[2]


def nonbonded_energy(
    xyz,
    sigma,
    epsilon,
    charge,
    exceptions,
    exception_params,
    cutoff=None,
    switch=None,
    dielectric=78.3,
    coulomb=138.93545764438198,
) -> tuple[float, float, float, float]:
    """(lj, coulomb, lj14, coulomb14) of one frame, as OpenMM's NonbondedForce defines them.

    Ordinary pairs: every i < j not in `exceptions`; Lorentz-Berthelot LJ and
    Coulomb, plain with no cutoff, reaction field within the cutoff otherwise
    (E = k q q (1/r + krf r^2 - crf), krf = (eps-1)/((2 eps+1) rc^3), crf =
    3 eps/((2 eps+1) rc)), LJ multiplied by the switching polynomial beyond
    `switch`. Exceptions: their own parameters, plain Coulomb, no cutoff.
    """
    x = np.asarray(xyz, dtype=np.float64)
    n = x.shape[0]
    r = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1))
    use = np.triu(np.ones((n, n), dtype=bool), k=1)
    for a, b in np.asarray(exceptions).reshape(-1, 2):
        use[min(a, b), max(a, b)] = False
    if cutoff is not None:
        use &= r < cutoff
    i, j = np.nonzero(use)
    rr = r[i, j]
    sig = 0.5 * (sigma[i] + sigma[j])
    eps = np.sqrt(epsilon[i] * epsilon[j])
    lj = 4 * eps * ((sig / rr) ** 12 - (sig / rr) ** 6)
    qq = charge[i] * charge[j]
    if cutoff is None:
        el = coulomb * qq / rr
    else:
        krf = (dielectric - 1) / ((2 * dielectric + 1) * cutoff**3)
        crf = 3 * dielectric / ((2 * dielectric + 1) * cutoff)
        el = coulomb * qq * (1 / rr + krf * rr**2 - crf)
        if switch is not None:
            t = np.clip((rr - switch) / (cutoff - switch), 0, 1)
            lj = lj * (1 - 10 * t**3 + 15 * t**4 - 6 * t**5)
    lj14 = el14 = 0.0
    for (a, b), (qp, s, e) in zip(
        np.asarray(exceptions).reshape(-1, 2),
        np.asarray(exception_params).reshape(-1, 3),
        strict=True,
    ):
        d = np.linalg.norm(x[a] - x[b])
        lj14 += 4 * e * ((s / d) ** 12 - (s / d) ** 6)
        el14 += coulomb * qp / d
    return float(lj.sum()), float(el.sum()), float(lj14), float(el14)


def buffered_energy(
    xyz, type_index, rstar, eps, charge, excluded, pairs14, prefactor, buffer, power, scale14=0.75
) -> tuple[float, float, float, float]:
    """(vdw, coulomb, vdw14, coulomb14) of one frame with MMFF94's buffered forms.

    Every pair i < j that is not in `excluded` has the buffered 14-7
    eps (1.07 R*/(R + 0.07 R*))^7 (1.12 R*^7/(R^7 + 0.12 R*^7) - 2) with R*
    and eps of the two atoms' types, and the buffered Coulomb prefactor q_i q_j
    / (R + buffer)^power; the 1-4 pairs (counted apart) have the same vdW and
    `scale14` times the Coulomb term. Units those of the arguments.
    """
    x = np.asarray(xyz, dtype=np.float64)
    n = x.shape[0]
    r = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1))
    kind = np.triu(np.ones((n, n), dtype=np.int64), k=1)  # 1 ordinary, 2 1-4, 0 none
    for a, b in np.asarray(excluded).reshape(-1, 2):
        kind[min(a, b), max(a, b)] = 0
    for a, b in np.asarray(pairs14).reshape(-1, 2):
        kind[min(a, b), max(a, b)] = 2
    out = []
    for k, scale in ((1, 1.0), (2, scale14)):
        i, j = np.nonzero(kind == k)
        rr = r[i, j]
        rs = rstar[type_index[i], type_index[j]]
        ee = eps[type_index[i], type_index[j]]
        vdw = ee * (1.07 * rs / (rr + 0.07 * rs)) ** 7 * (1.12 * rs**7 / (rr**7 + 0.12 * rs**7) - 2)
        el = scale * prefactor * charge[i] * charge[j] / (rr + buffer) ** power
        out.append((float(vdw.sum()), float(el.sum())))
    return out[0][0], out[0][1], out[1][0], out[1][1]


def torsion_energy(xyz, quartets, periodicity, phase_deg, k) -> float:
    """Sum of k (1 + cos(n phi - phase)) with phi from the arccos reference `dihedral`."""
    x = np.asarray(xyz, dtype=np.float64)
    total = 0.0
    for (a, b, c, d), n, ph, kk in zip(quartets, periodicity, phase_deg, k, strict=True):
        phi = dihedral(x[a], x[b], x[c], x[d])
        total += kk * (1 + np.cos(n * phi - np.deg2rad(ph)))
    return float(total)


# ---------------------------------------------------------------- bond graph
# Brute-force graph references for torsionkit.topology: a bond lies on a ring
# exactly when its two atoms stay connected after the bond is deleted, and the
# moving side of j-k is what a breadth-first search from k reaches without
# crossing j-k.


def _adjacency(n_atoms, bonds):
    adj = [[] for _ in range(n_atoms)]
    for a, b in np.asarray(bonds).tolist():
        adj[a].append(b)
        adj[b].append(a)
    return adj


def reachable(n_atoms, bonds, start, cut):
    """Atoms reached from `start` by BFS that never uses the bond `cut` = (a, b)."""
    adj = _adjacency(n_atoms, bonds)
    cut = set(cut)
    seen = {start}
    frontier = [start]
    while frontier:
        nxt = []
        for node in frontier:
            for other in adj[node]:
                if {node, other} == cut or other in seen:
                    continue
                seen.add(other)
                nxt.append(other)
        frontier = nxt
    return seen


def ring_bonds(n_atoms, bonds):
    """Bonds (a, b) whose atoms stay connected without the bond; sorted list of tuples."""
    return sorted(
        (a, b) for a, b in np.asarray(bonds).tolist() if b in reachable(n_atoms, bonds, a, (a, b))
    )


def moving_side(n_atoms, bonds, j, k):
    """Sorted atoms on k's side of the bond j-k, without j and k."""
    return sorted(reachable(n_atoms, bonds, k, (j, k)) - {j, k})


# --- torsion-space Monte Carlo (issue 5) --------------------------------------------------


def metropolis_chain(
    frame, energy, quartets, moving_lists, signs, moves, cdf, steps, beta, randoms
):
    """The Metropolis chain written plainly: full energies, seven-step rotations.

    `moves` is a list of elementary moves, each a list of (torsion, coefficient);
    `randoms` (n, 3) pick the move (searchsorted in `cdf`), the angle
    ``steps[m] * (2 u - 1)`` and the test ``u < exp(-beta dE)``. `energy(xyz)` is
    the total energy of one frame. Returns the frames after every step (n, N, 3)
    and the accepted flags (n,).
    """
    xyz = np.asarray(frame, dtype=np.float64).copy()
    e_now = energy(xyz)
    frames, accepted = [], []
    for u_move, u_angle, u_test in randoms:
        m = min(int(np.searchsorted(cdf, u_move, side="right")), len(moves) - 1)
        theta = steps[m] * (2.0 * u_angle - 1.0)
        trial = xyz.copy()
        for t, c in moves[m]:
            j, k = quartets[t][1], quartets[t][2]
            atoms = np.asarray(moving_lists[t])
            trial[atoms] = rotate(trial[atoms], trial[j], trial[k] - trial[j], signs[t] * c * theta)
        e_new = energy(trial)
        ok = e_new - e_now <= 0 or u_test < np.exp(-beta * (e_new - e_now))
        if ok:
            xyz, e_now = trial, e_new
        frames.append(xyz.copy())
        accepted.append(ok)
    return np.array(frames), np.array(accepted)


def boltzmann_grid(energies, beta, factor):
    """Bin probabilities from energies on a fine periodic grid (n, n) by plain quadrature.

    Each bin of the coarse grid (n / factor, n / factor) gets the sum of
    exp(-beta E) over its fine points, normalised to 1.
    """
    e = np.asarray(energies, dtype=np.float64)
    w = np.exp(-beta * (e - e.min()))
    n = w.shape[0] // factor
    coarse = w.reshape(n, factor, n, factor).sum(axis=(1, 3))
    return coarse / coarse.sum()


def cutoff_pair_matrix(
    xyz, sigma, epsilon, charge, exceptions, cutoff, switch=None, dielectric=78.3,
    coulomb=138.93545764438198,
) -> np.ndarray:  # fmt: skip
    """(N, N) symmetric matrix of ordinary pair energies with a cutoff (kJ/mol).

    Entry (i, j): Lorentz-Berthelot LJ (switched beyond `switch`) plus
    reaction-field Coulomb if r^2 < cutoff^2 with r^2 = dx^2 + dy^2 + dz^2
    summed in that order (the kernels' pair selection), else 0; 0 on the
    diagonal and on exception pairs. The full sum is the upper triangle's sum;
    a move's change is the moving x fixed block after minus before.
    """
    x = np.asarray(xyz, dtype=np.float64)
    d = x[:, None, :] - x[None, :, :]
    r2 = d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2
    n = x.shape[0]
    use = (r2 < cutoff * cutoff) & ~np.eye(n, dtype=bool)
    for a, b in np.asarray(exceptions).reshape(-1, 2):
        use[a, b] = use[b, a] = False
    rr = np.sqrt(np.where(use, r2, 1.0))
    sig = 0.5 * (sigma[:, None] + sigma[None, :])
    eps = np.sqrt(epsilon[:, None] * epsilon[None, :])
    lj = 4 * eps * ((sig / rr) ** 12 - (sig / rr) ** 6)
    if switch is not None:
        t = np.clip((rr - switch) / (cutoff - switch), 0, 1)
        lj = lj * (1 - 10 * t**3 + 15 * t**4 - 6 * t**5)
    krf = (dielectric - 1) / ((2 * dielectric + 1) * cutoff**3)
    crf = 3 * dielectric / ((2 * dielectric + 1) * cutoff)
    el = coulomb * charge[:, None] * charge[None, :] * (1 / rr + krf * rr**2 - crf)
    return np.where(use, lj + el, 0.0)


# Squared distances are floored here (nm^2), as kernels.nonbonded.R2_FLOOR.
_R2_FLOOR = 1e-6


def _in_order(terms) -> float:
    """Sum of `terms` added one by one, first to last, from 0.0."""
    total = 0.0
    for v in terms:
        total += float(v)
    return total


def ordered_pairs(hs, se, q, offsets, partners, xyz, coulomb, min_vector_row=32):
    """(LJ, Coulomb) of ordinary pairs as ``kernels.nonbonded.pairs_all`` adds them.

    Not an independent energy (`nonbonded_energy` is one): it pins the order
    of every addition, so the compiled sums can be compared bit for bit.
    Row i (atoms j > i, skipped if atom i has neither LJ nor charge) is one
    left-to-right sum; a row shorter than `min_vector_row` skips exception
    partners, a longer one gives them weight 0, and uses the formula variant
    (LJ only, Coulomb only, both) of the kernel. Parameters are the columns of
    ``ForceField.kernel_params()`` (half sigma, sqrt epsilon, charge, the
    exception graph as offsets/partners).
    """
    x = np.asarray(xyz, dtype=np.float64)
    n = x.shape[0]
    lj_sum = 0.0
    el_sum = 0.0
    for i in range(n - 1):
        s_i, q_i = se[i], q[i]
        if s_i == 0.0 and q_i == 0.0:
            continue
        partner = set(partners[offsets[i] : offsets[i + 1]].tolist())
        j = np.arange(i + 1, n)
        d = x[i] - x[j]
        r2 = np.maximum(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2], _R2_FLOOR)
        sig = hs[i] + hs[j]
        if n - i - 1 < min_vector_row:
            keep = np.array([b not in partner for b in j], dtype=bool)
            inv = 1.0 / r2
            s6 = sig * sig * inv
            s6 = s6 * s6 * s6
            lj = _in_order((se[j] * (s6 * s6 - s6))[keep]) if s_i != 0.0 else 0.0
            el = _in_order((q[j] * np.sqrt(inv))[keep]) if q_i != 0.0 else 0.0
            lj_sum += s_i * lj
            el_sum += q_i * el
            continue
        w = np.array([0.0 if b in partner else 1.0 for b in j])
        if q_i == 0.0:
            s6 = sig * sig / r2
            s6 = s6 * s6 * s6
            lj_sum += s_i * _in_order(w * se[j] * (s6 * s6 - s6))
        elif s_i == 0.0:
            el_sum += q_i * _in_order(w * q[j] / np.sqrt(r2))
        else:
            inv = 1.0 / r2
            s6 = sig * sig * inv
            s6 = s6 * s6 * s6
            lj_sum += s_i * _in_order(w * se[j] * (s6 * s6 - s6))
            el_sum += q_i * _in_order(w * q[j] * np.sqrt(inv))
    return 4.0 * lj_sum, coulomb * el_sum


def ordered_delta_pairs(hs, se, q, offsets, partners, xyz, moving, new_xyz, pad=16):
    """(4 LJ, Coulomb / coulomb) change as ``kernels.nonbonded.delta_pairs_all`` adds it.

    Like `ordered_pairs`, it pins the order of the additions: the fixed atoms
    in index order, padded with weight-0 entries to a multiple of `pad`; for
    each moving atom in order (skipped with neither LJ nor charge) one
    left-to-right sum before and one after, weight 0 on its exception
    partners, then ``s_a (after - before)`` (resp. ``q_a``) added up.
    """
    x = np.asarray(xyz, dtype=np.float64)
    new = np.asarray(new_xyz, dtype=np.float64)
    is_moving = np.zeros(x.shape[0], dtype=bool)
    is_moving[moving] = True
    fixed = np.flatnonzero(~is_moving)
    k = fixed.size
    cols = np.zeros((7, -(-k // pad) * pad))
    cols[0:3, :k] = x[fixed].T
    cols[3, :k] = hs[fixed]
    cols[4, :k] = se[fixed]
    cols[5, :k] = q[fixed]
    cols[6, :k] = 1.0
    fx, fy, fz, h, s, qc, ones = cols
    lj = 0.0
    el = 0.0
    for m, a in enumerate(moving):
        s_a, q_a = se[a], q[a]
        if s_a == 0.0 and q_a == 0.0:
            continue
        partner = set(partners[offsets[a] : offsets[a + 1]].tolist())
        w = ones.copy()
        w[[t for t, b in enumerate(fixed) if b in partner]] = 0.0
        sums = []
        for px, py, pz in (x[a], new[m]):
            dx, dy, dz = px - fx, py - fy, pz - fz
            r2 = np.maximum(dx * dx + dy * dy + dz * dz, _R2_FLOOR)
            sig = hs[a] + h
            sig2 = sig * sig
            if q_a == 0.0:
                so = sig2 / r2
                so = so * so * so
                sums.append((_in_order(w * s * (so * so - so)), 0.0))
            elif s_a == 0.0:
                sums.append((0.0, _in_order(w * qc / np.sqrt(r2))))
            else:
                inv = 1.0 / r2
                so = sig2 * inv
                so = so * so * so
                sums.append((_in_order(w * s * (so * so - so)), _in_order(w * qc * np.sqrt(inv))))
        (lj0, el0), (lj1, el1) = sums
        if q_a == 0.0:
            lj += s_a * (lj1 - lj0)
        elif s_a == 0.0:
            el += q_a * (el1 - el0)
        else:
            lj += s_a * (lj1 - lj0)
            el += q_a * (el1 - el0)
    return 4.0 * lj, el


# --- carrying a conformation to new held angles (kernels.transfer) --------------------------


def carried(frame, relaxed, held_quartet, held_moving, target, max_step, damping):
    """A seed carried to `target` (radians) of one held torsion, relaxed torsions compensating.

    `relaxed` is a list of (quartet, moving atoms). The held torsion (its l side
    moving) turns by the shortest change in equal steps of at most `max_step`;
    after each, the relaxed torsions turn by the damped least-squares turns
    (np.linalg.solve of the normal equations) that bring the atoms nearest
    their places before the step, one after another with `rotate`. The
    Jacobian column of a torsion holds u x (r_a - r_j) on its moving atoms.
    """
    out = np.asarray(frame, dtype=np.float64).copy()
    i, j, k, l = held_quartet  # noqa: E741
    change = target - dihedral(out[i], out[j], out[k], out[l])
    change = (change + np.pi) % (2 * np.pi) - np.pi
    n_steps = int(np.ceil(abs(change) / max_step))
    held_moving = np.asarray(held_moving)
    for _ in range(n_steps):
        before = out.copy()
        out[held_moving] = rotate(out[held_moving], out[j], out[k] - out[j], change / n_steps)
        jac = np.zeros((out.size, len(relaxed)))
        for t, (q, moving) in enumerate(relaxed):
            axis = out[q[2]] - out[q[1]]
            axis = axis / np.linalg.norm(axis)
            column = np.zeros_like(out)
            column[moving] = np.cross(axis, out[moving] - out[q[1]])
            jac[:, t] = column.ravel()
        normal = jac.T @ jac + damping * np.eye(len(relaxed))
        turns = np.linalg.solve(normal, -jac.T @ (out - before).ravel())
        for (q, moving), theta in zip(relaxed, turns, strict=True):
            moving = np.asarray(moving)
            out[moving] = rotate(out[moving], out[q[1]], out[q[2]] - out[q[1]], theta)
    return out
