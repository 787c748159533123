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
    "cutoff_pair_matrix",
    "dihedral",
    "metropolis_chain",
    "moving_side",
    "nonbonded_energy",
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
