"""Conformer ensembles: symmetric RMSD, graph automorphisms, search, pruning, CLI."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mdtraj.core.topology import Aromatic, Single

import torsionkit as tk
from conftest import DATA
from torsionkit.cli import main
from torsionkit.conformers.rmsd import (
    atom_classes,
    kabsch_rmsd,
    pair_rmsd,
    rmsd_lower_bound,
    symmetric_rmsd,
)
from torsionkit.conformers.symmetry import automorphisms

LIGANDS = DATA / "ligands"


# ----------------------------------------------------------------- references
def reference_rmsd(a, b, perms):
    """Least RMSD over perms, each by an explicit Kabsch rotation applied to b."""
    best = np.inf
    for perm in perms:
        p = b[perm] - b[perm].mean(axis=0)
        q = a - a.mean(axis=0)
        u, _, vt = np.linalg.svd(p.T @ q)
        d = np.sign(np.linalg.det(u @ vt))
        rot = u @ np.diag([1.0, 1.0, d]) @ vt
        best = min(best, float(np.sqrt(np.mean(np.sum((p @ rot - q) ** 2, axis=1)))))
    return best


def reference_automorphisms(molecule):
    """All label- and bond-preserving permutations of the heavy atoms, by brute force."""
    elements = [a.element.symbol for a in molecule.topology.atoms]
    heavy = [i for i, e in enumerate(elements) if e != "H"]
    hydrogens = {i: 0 for i in heavy}
    edges = set()
    for a, b in molecule.bonds.tolist():
        if elements[a] == "H" or elements[b] == "H":
            hydrogens[b if elements[a] == "H" else a] += 1
        else:
            edges.add((heavy.index(a), heavy.index(b)))
            edges.add((heavy.index(b), heavy.index(a)))
    labels = [(elements[i], hydrogens[i]) for i in heavy]
    n = len(heavy)
    found = []
    for perm in itertools.permutations(range(n)):
        if all(labels[i] == labels[perm[i]] for i in range(n)) and all(
            (perm[i], perm[j]) in edges for i, j in edges
        ):
            found.append(perm)
    return found


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def build_molecule(elements, bonds, orders=None, seed=0):
    """A Molecule of the given elements and bonds (topology bonds, optional orders)."""
    top = md.Topology()
    residue = top.add_residue("MOL", top.add_chain())
    atoms = [
        top.add_atom(f"{e}{i}", md.element.get_by_symbol(e), residue)
        for i, e in enumerate(elements)
    ]
    for n, (a, b) in enumerate(bonds):
        order = None if orders is None else orders[n]
        top.add_bond(atoms[a], atoms[b], order=order)
    # Any layout with bonds of covalent length will do for the graph.
    rng = np.random.default_rng(seed)
    xyz = np.zeros((len(elements), 3))
    placed = {0}
    while len(placed) < len(elements):
        for a, b in bonds:
            for p, c in ((a, b), (b, a)):
                if p in placed and c not in placed:
                    v = rng.normal(size=3)
                    xyz[c] = xyz[p] + 0.1 * v / np.linalg.norm(v)
                    placed.add(c)
    return tk.Molecule.from_topology(top, xyz, infer_bonds="none")


def with_hydrogens(heavy, bonds, hydrogens, orders=None):
    """Elements and bonds with hydrogens[i] hydrogens added to heavy atom i."""
    elements, bonds = list(heavy), list(bonds)
    orders = None if orders is None else list(orders)
    for i, count in enumerate(hydrogens):
        for _ in range(count):
            bonds.append((i, len(elements)))
            elements.append("H")
            if orders is not None:
                orders.append(1)
    return elements, bonds, orders


BENZENE = with_hydrogens(["C"] * 6, [(i, (i + 1) % 6) for i in range(6)], [1] * 6)
# CC(=O)[O-], Kekulé orders: the two oxygens still swap.
ACETATE = with_hydrogens(["C", "C", "O", "O"], [(0, 1), (1, 2), (1, 3)], [3, 0, 0, 0], [1, 2, 1])
ACETIC_ACID = with_hydrogens(["C", "C", "O", "O"], [(0, 1), (1, 2), (1, 3)], [3, 0, 0, 1])
TERT_BUTANOL = with_hydrogens(
    ["C", "C", "C", "C", "O"], [(0, 1), (0, 2), (0, 3), (0, 4)], [0, 3, 3, 3, 1]
)
NEOPENTANE = with_hydrogens(["C"] * 5, [(0, 1), (0, 2), (0, 3), (0, 4)], [0, 3, 3, 3, 3])


# ------------------------------------------------------------- automorphisms
@pytest.mark.parametrize(
    ("spec", "count"),
    [(BENZENE, 12), (ACETATE, 2), (ACETIC_ACID, 1), (TERT_BUTANOL, 6), (NEOPENTANE, 24)],
    ids=["benzene", "acetate", "acetic-acid", "tert-butanol", "neopentane"],
)
def test_automorphism_counts(spec, count):
    mol = build_molecule(*spec)
    found = automorphisms(mol)
    assert len(found) == count
    assert not found.capped
    assert found.permutations[0].tolist() == list(range(found.atoms.size))
    rows = {tuple(p) for p in found.permutations.tolist()}
    assert len(rows) == count
    if spec[2] is None:  # no bond orders: the brute force sees the same graph
        assert rows == set(reference_automorphisms(mol))


def test_kekule_benzene_with_aromatic_orders_keeps_its_symmetry():
    # A phenyl's 180-degree turn swaps single and double bonds of one Kekulé
    # form; aromatic bonds (mdtraj's Aromatic type) keep all 12.
    elements, bonds, _ = BENZENE
    top_orders = [Aromatic if n < 6 else Single for n in range(len(bonds))]
    top = md.Topology()
    residue = top.add_residue("BNZ", top.add_chain())
    atoms = [
        top.add_atom(f"{e}{i}", md.element.get_by_symbol(e), residue)
        for i, e in enumerate(elements)
    ]
    for (a, b), kind in zip(bonds, top_orders, strict=True):
        top.add_bond(atoms[a], atoms[b], type=kind)
    angle = np.arange(6) * np.pi / 3
    ring = np.stack([np.cos(angle), np.sin(angle), np.zeros(6)], axis=1)
    xyz = np.concatenate([0.139 * ring, 0.247 * ring])
    mol = tk.Molecule.from_topology(top, xyz, infer_bonds="none")
    assert len(automorphisms(mol)) == 12
    kekule = build_molecule(elements, bonds, [2, 1, 2, 1, 2, 1] + [1] * 6)
    assert len(automorphisms(kekule)) == 6  # rotations by 120 degrees and mirrors keep orders


def test_automorphisms_are_capped_with_a_flag():
    mol = build_molecule(*NEOPENTANE)
    capped = automorphisms(mol, max_count=5)
    assert len(capped) == 5 and capped.capped
    assert not automorphisms(mol, max_count=24).capped
    with pytest.raises(ValueError, match="max_count"):
        automorphisms(mol, max_count=0)


@pytest.mark.parametrize("name", ["ibuprofen", "salbutamol", "imatinib", "diazepam", "aspirin"])
def test_automorphisms_match_rdkit_self_matches(name):
    Chem = pytest.importorskip("rdkit.Chem")
    rdmol = Chem.RemoveHs(Chem.MolFromMolFile(str(LIGANDS / f"{name}.sdf"), removeHs=False))
    matches = rdmol.GetSubstructMatches(rdmol, uniquify=False, maxMatches=100_000)
    traj = md.load(str(LIGANDS / f"{name}.pdb"))
    assert len(automorphisms(tk.Molecule.from_trajectory(traj))) == len(matches)


# ---------------------------------------------------------------------- RMSD
@st.composite
def clouds_and_permutations(draw):
    n = draw(st.integers(3, 9))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    a = rng.normal(size=(n, 3))
    b = a + draw(st.floats(0.0, 2.0)) * rng.normal(size=(n, 3))
    perms = [np.arange(n)] + [rng.permutation(n) for _ in range(draw(st.integers(0, 5)))]
    return a, b, np.array(perms), rng


@settings(max_examples=100)
@given(clouds_and_permutations())
def test_symmetric_rmsd_equals_brute_force_reference(case):
    a, b, perms, _ = case
    # The closed form loses digits to cancellation as the RMSD nears 0 (~1e-8 nm).
    got = symmetric_rmsd(a, b, perms)[0]
    assert got == pytest.approx(reference_rmsd(a, b, perms), rel=1e-7, abs=1e-7)
    assert kabsch_rmsd(a, b)[0] == pytest.approx(reference_rmsd(a, b, perms[:1]), abs=1e-7)


@settings(max_examples=100)
@given(clouds_and_permutations())
def test_symmetric_rmsd_is_invariant_to_superposition(case):
    a, b, perms, rng = case
    moved = b @ random_rotation(rng).T + rng.normal(size=3) * 10
    again = a @ random_rotation(rng).T - rng.normal(size=3)
    base = symmetric_rmsd(a, b, perms)[0]
    assert symmetric_rmsd(a, moved, perms)[0] == pytest.approx(base, rel=1e-7, abs=1e-7)
    assert symmetric_rmsd(again, b, perms)[0] == pytest.approx(base, rel=1e-7, abs=1e-7)
    # A rotated copy with its atoms relabelled by one of the permutations is the same.
    perm = perms[rng.integers(len(perms))]
    relabelled = np.empty_like(a)
    relabelled[perm] = a @ random_rotation(rng).T
    assert symmetric_rmsd(a, relabelled, perms)[0] == pytest.approx(0.0, abs=1e-6)


@settings(max_examples=100)
@given(clouds_and_permutations())
def test_centroid_distance_bound_is_below_the_symmetric_rmsd(case):
    a, b, perms, rng = case
    classes = atom_classes(perms)
    for perm in perms:  # every permutation keeps every class
        assert np.array_equal(classes[perm], classes)
    others = np.stack([b, b @ random_rotation(rng).T, a[rng.permutation(len(a))]])
    bound = rmsd_lower_bound(a, others, classes)
    assert np.all(bound <= symmetric_rmsd(a, others, perms) + 1e-7)


@settings(max_examples=50)
@given(clouds_and_permutations())
def test_pair_rmsd_equals_brute_force_reference(case):
    a, b, perms, rng = case
    xyz = np.stack([a, b, b @ random_rotation(rng).T, a[rng.permutation(len(a))]])
    xyz -= xyz.mean(axis=1, keepdims=True)
    first, second = np.array([0, 1, 3, 2, 0]), np.array([1, 0, 2, 3, 0])
    got = pair_rmsd(xyz, first, second, perms)
    want = [reference_rmsd(xyz[i], xyz[j], perms) for i, j in zip(first, second, strict=True)]
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-7)
    assert pair_rmsd(xyz, [], [], perms).shape == (0,)


def reference_prune(heavy, energies, perms, rmsd, window, n):
    """The greedy pruning, one structure at a time against every kept one."""
    order = np.lexsort((np.arange(energies.size), energies))
    kept = []
    for i in order:
        if len(kept) >= n or energies[i] > energies[order[0]] + window:
            break
        if all(reference_rmsd(heavy[k], heavy[i], perms) > rmsd for k in kept):
            kept.append(int(i))
    return kept


@pytest.mark.parametrize("chunk", [1, 3, 64])
def test_chunked_pruning_equals_one_by_one_greedy(monkeypatch, chunk):
    from torsionkit.conformers import search
    from torsionkit.conformers.symmetry import Automorphisms

    monkeypatch.setattr(search, "_CHUNK", chunk)
    rng = np.random.default_rng(5)
    base = rng.normal(scale=0.3, size=(7, 3))
    # Clusters of near copies (some relabelled by the symmetry) and far ones.
    xyz = np.concatenate([base + rng.normal(scale=s, size=(12, 7, 3)) for s in (0.01, 0.05, 0.3)])
    swap = np.array([1, 0, 2, 3, 4, 5, 6])
    xyz[::4] = xyz[::4][:, swap]
    perms = np.stack([np.arange(7), swap])
    energies = rng.normal(size=len(xyz))
    energies[5] = energies[9]  # a tie: the lower index goes first
    sym = Automorphisms(np.arange(7), perms, False)
    for rmsd, window, n in [(0.05, np.inf, 100), (0.1, 1.0, 100), (0.08, np.inf, 5), (0.0, 2.0, 9)]:
        got = search._prune(xyz.astype(np.float32), energies, sym, rmsd, window, n)
        centred = xyz.astype(np.float32).astype(np.float64)
        assert got.tolist() == reference_prune(centred, energies, perms, rmsd, window, n)


def test_atom_classes_of_symmetric_groups():
    assert np.unique(atom_classes(automorphisms(build_molecule(*BENZENE)).permutations)).size == 1
    tbu = atom_classes(automorphisms(build_molecule(*TERT_BUTANOL)).permutations)
    assert tbu[1] == tbu[2] == tbu[3] and len({tbu[0], tbu[1], tbu[4]}) == 3


def test_symmetric_rmsd_batches_and_checks_arguments():
    rng = np.random.default_rng(1)
    a, others = rng.normal(size=(6, 3)), rng.normal(size=(4, 6, 3))
    perms = np.array([np.arange(6), [1, 0, 2, 3, 4, 5]])
    batch = symmetric_rmsd(a, others, perms)
    assert batch.shape == (4,)
    for k in range(4):
        assert batch[k] == pytest.approx(reference_rmsd(a, others[k], perms), abs=1e-9)
    with pytest.raises(ValueError, match="permut"):
        symmetric_rmsd(a, others, [[0, 0, 1, 2, 3, 4]])
    with pytest.raises(ValueError, match="atoms"):
        symmetric_rmsd(a, others[:, :5])


def test_tert_butyl_turned_by_120_degrees_is_the_same_conformer():
    traj = md.load(str(LIGANDS / "salbutamol.pdb"))
    mol = tk.Molecule.from_trajectory(traj)
    sym = automorphisms(mol)
    elements = [a.element.symbol for a in traj.topology.atoms]
    # The bond from the quaternary carbon (four carbon/nitrogen neighbours) to N.
    quaternary = next(
        i for i in range(traj.n_atoms) if sum(elements[j] != "H" for j in mol.neighbors(i)) == 4
    )
    nitrogen = next(j for j in mol.neighbors(quaternary) if elements[j] == "N")
    far = next(j for j in mol.neighbors(nitrogen) if j != quaternary and elements[j] != "H")
    methyl = next(j for j in mol.neighbors(quaternary) if elements[j] == "C")
    turned = tk.rotate_dihedral(traj, [far, nitrogen, quaternary, methyl], 120.0)
    a, b = traj.xyz[0][sym.atoms], turned.xyz[0][sym.atoms]
    # The start's three methyls are not exactly alike: symmetric, not zero.
    plain, symmetric = kabsch_rmsd(a, b)[0], symmetric_rmsd(a, b, sym.permutations)[0]
    assert symmetric < 0.01 < plain


# -------------------------------------------------------------------- search
@pytest.fixture(scope="module")
def ibuprofen():
    return md.load(str(LIGANDS / "ibuprofen.pdb"))


@pytest.fixture(scope="module")
def ibuprofen_set(ibuprofen):
    return tk.conformers(ibuprofen, n=20, rmsd=0.03, seed=3)


def test_conformers_are_distinct_and_ascending(ibuprofen, ibuprofen_set):
    res = ibuprofen_set
    assert 2 <= len(res) <= 20
    assert res.trajectory.n_atoms == ibuprofen.n_atoms
    assert np.all(np.diff(res.energies) >= 0)
    ff = tk.ForceField.steric(res.molecule)
    np.testing.assert_allclose(ff.energy(res.trajectory), res.energies, rtol=1e-6, atol=1e-6)
    sym = automorphisms(res.molecule)
    heavy = res.trajectory.xyz[:, sym.atoms]
    for i in range(len(res)):
        for j in range(i):
            assert symmetric_rmsd(heavy[i], heavy[j], sym.permutations)[0] > 0.03
    assert res.info["n_automorphisms"] == 4 and not res.info["automorphisms_capped"]


def test_conformers_keep_bond_lengths_and_rings(ibuprofen, ibuprofen_set):
    bonds = ibuprofen_set.molecule.bonds
    start = md.compute_distances(ibuprofen, bonds)
    np.testing.assert_allclose(md.compute_distances(ibuprofen_set.trajectory, bonds),
                               np.repeat(start, len(ibuprofen_set), axis=0), atol=2e-5)  # fmt: skip


def test_energy_window_keeps_a_prefix(ibuprofen, ibuprofen_set):
    window = float(ibuprofen_set.relative_energies[len(ibuprofen_set) // 2]) + 1e-6
    res = tk.conformers(ibuprofen, n=20, rmsd=0.03, seed=3, energy_window=window)
    assert np.all(res.energies - res.energies[0] <= window)
    expected = ibuprofen_set.relative_energies <= window
    np.testing.assert_array_equal(res.energies, ibuprofen_set.energies[expected])


def test_n_caps_the_set_and_keeps_the_lowest(ibuprofen, ibuprofen_set):
    # The same candidates as ibuprofen_set (n=20 asks for the floor of 30):
    # a smaller n refines no more of them, yet keeps the same lowest.
    res = tk.conformers(ibuprofen, n=3, rmsd=0.03, seed=3, n_candidates=30)
    assert len(res) == 3 and res.info["n_refined"] <= ibuprofen_set.info["n_refined"]
    assert res.energies[0] == ibuprofen_set.energies[0]


def test_same_seed_same_bits_other_seed_other_set(ibuprofen, ibuprofen_set):
    again = tk.conformers(ibuprofen, n=20, rmsd=0.03, seed=3)
    assert again.trajectory.xyz.tobytes() == ibuprofen_set.trajectory.xyz.tobytes()
    assert again.energies.tobytes() == ibuprofen_set.energies.tobytes()
    other = tk.conformers(ibuprofen, n=20, rmsd=0.03, seed=4)
    assert other.trajectory.xyz.tobytes() != ibuprofen_set.trajectory.xyz.tobytes()
    gen = tk.conformers(ibuprofen, n=5, seed=np.random.default_rng(9))
    assert len(gen) >= 1 and gen.info["seed"] is None


def test_capped_symmetries_warn_and_say_so(ibuprofen):
    with pytest.warns(UserWarning, match="more than 2 heavy-atom symmetries"):
        res = tk.conformers(ibuprofen, n=3, seed=0, n_candidates=10, max_automorphisms=2)
    assert res.info["automorphisms_capped"] and res.info["n_automorphisms"] == 2


def test_starts_add_start_structures(ibuprofen):
    res = tk.conformers(ibuprofen, n=5, seed=0, n_candidates=20)
    starts = res.trajectory[:2]
    more = tk.conformers(ibuprofen, n=5, seed=0, n_candidates=20, starts=starts)
    assert more.info["n_starts"] == 1 + starts.n_frames
    assert more.info["n_candidates"] >= 20


def test_conformers_are_refined_to_the_fine_step(ibuprofen, ibuprofen_set):
    from torsionkit.conformers.minimise import minimise_torsions
    from torsionkit.conformers.search import FINE_STEP

    res = ibuprofen_set
    torsions = res.molecule.rotatable_torsions(exclude_amides=True, move="smaller")
    ff = tk.ForceField.steric(res.molecule)
    xyz = res.trajectory.xyz.astype(np.float64)
    before = ff.energy(xyz)
    seeds = np.zeros(len(xyz), dtype=np.uint64)
    # Greedy steps of FINE_STEP find (almost) nothing lower: each is a minimum at that step.
    after = minimise_torsions(ff, xyz, torsions, seeds, n_sweeps=0, greedy_step=FINE_STEP * 1.25,
                              min_step=FINE_STEP)  # fmt: skip
    assert np.all(after <= before + 1e-9)
    assert np.max(before - after) < 0.05
    # Coarse minima are not: one step of 10 degrees leaves energy to gain.
    coarse = ibuprofen.xyz.astype(np.float64).repeat(4, axis=0)
    minimise_torsions(ff, coarse, torsions, np.arange(4, dtype=np.uint64), greedy_step=40.0,
                      min_step=40.0)  # fmt: skip
    fine = coarse.copy()
    minimise_torsions(ff, fine, torsions, np.arange(4, dtype=np.uint64), n_sweeps=0)
    assert np.max(ff.energy(coarse) - ff.energy(fine)) > 0.05


def test_rigid_molecule_gives_its_start():
    elements, bonds, _ = BENZENE
    mol = build_molecule(elements, bonds)
    angle = np.arange(6) * np.pi / 3
    ring = np.stack([np.cos(angle), np.sin(angle), np.zeros(6)], axis=1)
    xyz = np.concatenate([0.139 * ring, 0.247 * ring]).astype(np.float32)
    frame = md.Trajectory(xyz[None], mol.topology)
    res = tk.conformers(frame, n=10, molecule=tk.Molecule.from_trajectory(frame))
    assert len(res) == 1 and res.info["n_torsions"] == 0
    np.testing.assert_array_equal(res.trajectory.xyz, frame.xyz)


def test_bad_arguments_raise(ibuprofen):
    with pytest.raises(ValueError, match="n must be at least 1, got 0"):
        tk.conformers(ibuprofen, n=0)
    with pytest.raises(ValueError, match="rmsd must not be negative"):
        tk.conformers(ibuprofen, rmsd=-0.1)
    with pytest.raises(ValueError, match="energy_window"):
        tk.conformers(ibuprofen, energy_window=-1.0)
    with pytest.raises(ValueError, match="exactly one frame"):
        tk.conformers(md.join([ibuprofen, ibuprofen]))
    with pytest.raises(TypeError, match="frame must be an mdtraj"):
        tk.conformers(ibuprofen.xyz[0])
    with pytest.raises(TypeError, match="seed"):
        tk.conformers(ibuprofen, seed=1.5)
    with pytest.raises(TypeError, match="forcefield"):
        tk.conformers(ibuprofen, forcefield="mmff94")
    with pytest.raises(ValueError, match="ring_starts must be 'auto' or a non-negative"):
        tk.conformers(ibuprofen, ring_starts=-1)
    with pytest.raises(TypeError, match="ring_starts must be 'auto'"):
        tk.conformers(ibuprofen, ring_starts="yes")
    with pytest.raises(ValueError, match="starts has"):
        tk.conformers(ibuprofen, starts=md.load(str(LIGANDS / "aspirin.pdb")))


# ----------------------------------------------------------------------- CLI
def test_cli_writes_conformers_same_seed_same_file(tmp_path, capsys):
    a, b = tmp_path / "a.pdb", tmp_path / "b.pdb"
    base = ["conformers", str(LIGANDS / "ibuprofen.pdb"), "-n", "5", "--rmsd", "0.03",
            "--seed", "2", "--no-progress"]  # fmt: skip
    assert main([*base, "-o", str(a)]) == 0
    assert main([*base, "-o", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    out = capsys.readouterr().out
    assert "conformers to" in out
    assert md.load(str(a)).n_frames == len(tk.conformers(
        md.load(str(LIGANDS / "ibuprofen.pdb")), n=5, rmsd=0.03, seed=2))  # fmt: skip


def test_cli_same_file_on_one_thread_in_another_process(tmp_path):
    here, there = tmp_path / "here.pdb", tmp_path / "there.pdb"
    args = ["conformers", str(LIGANDS / "salbutamol.pdb"), "-n", "6", "--seed", "8",
            "--no-progress"]  # fmt: skip
    assert main([*args, "-o", str(here)]) == 0
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    done = subprocess.run(
        [sys.executable, "-m", "torsionkit.cli", *args, "-o", str(there)],
        env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert here.read_bytes() == there.read_bytes()


def test_cli_help_says_rmsd_is_in_nm(capsys):
    assert main(["conformers", "--help"]) == 0
    text = capsys.readouterr().out
    assert "nm" in text and "0.5 Angstrom" in text


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--rmsd", "-0.1"], "--rmsd"),
        (["-n", "0"], "argument -n: must be at least 1, got 0"),
        (["--window", "-5"], "--window"),
    ],
)
def test_cli_bad_options_exit_2_with_one_line(tmp_path, capsys, extra, message):
    out = tmp_path / "c.sdf"
    code = main(["conformers", str(LIGANDS / "ibuprofen.pdb"), "-o", str(out), *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_missing_file_exit_2(tmp_path, capsys):
    code = main(["conformers", str(tmp_path / "nope.pdb"), "-o", str(tmp_path / "c.sdf")])
    err = capsys.readouterr().err
    assert code == 2 and "does not exist" in err and len(err.strip().splitlines()) == 1


def test_ring_starts_without_rdkit(monkeypatch, ibuprofen):
    # Blocking rdkit: "auto" quietly embeds nothing, an explicit count names the extra.
    for name in [m for m in sys.modules if m == "rdkit" or m.startswith("rdkit.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "rdkit", None)
    from torsionkit.conformers.rings import ring_starts

    mol = tk.Molecule.from_trajectory(ibuprofen)
    mol.chemistry = object()  # as if from RDKit, so that auto gets as far as the import
    seed = np.random.SeedSequence(0)
    assert ring_starts(ibuprofen, mol, 2, seed, auto=True).shape == (0, ibuprofen.n_atoms, 3)
    with pytest.raises(ImportError, match=r"torsionkit\[rdkit\]"):
        ring_starts(ibuprofen, tk.Molecule.from_trajectory(ibuprofen), 2, seed)
