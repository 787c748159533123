"""Independent chains (``MonteCarlo.run(..., n_chains=k)``): each chain is bit for bit a
separate run seeded with the matching child of ``spawn_seeds(seed, k)``."""

from __future__ import annotations

import mdtraj as md
import numpy as np
import pytest

import torsionkit as tk
from conftest import DATA
from torsionkit.errors import InputError, InputTypeError
from torsionkit.sampling import MonteCarlo, ReplicaExchange
from torsionkit.seeding import spawn_seeds
from torsionkit.topology import Molecule


def _system(name):
    traj = md.load(str(DATA / name))
    mol = Molecule.from_trajectory(traj)
    return mol, tk.ForceField.steric(mol), traj


@pytest.fixture(scope="module")
def dipeptide():
    return _system("dipeptide.pdb")


def _same(a, b, top=None):
    assert np.array_equal(a.steps, b.steps)
    assert np.array_equal(a.energies, b.energies)
    assert np.array_equal(a.load(top).xyz, b.load(top).xyz)
    assert a.acceptance == b.acceptance
    assert np.array_equal(a.acceptance_per_torsion, b.acceptance_per_torsion, equal_nan=True)
    assert a.step == b.step
    assert a.n_steps == b.n_steps


@pytest.mark.parametrize("k", [2, 3])
@pytest.mark.parametrize("name", ["dipeptide.pdb", "ligands/salbutamol.pdb"])
def test_chains_equal_separate_runs_bit_for_bit(name, k):
    mol, ff, traj = _system(name)
    kw = dict(n_steps=1_234, stride=37, progress=False, equilibrate=1_500)
    chains = MonteCarlo(mol, ff, seed=11).run(traj, n_chains=k, **kw)
    assert isinstance(chains, list) and len(chains) == k
    for i, child in enumerate(spawn_seeds(11, k)):
        _same(chains[i], MonteCarlo(mol, ff, seed=child).run(traj, **kw))
    # The chains are independent streams, not copies.
    assert not np.array_equal(chains[0].energies, chains[1].energies)


def test_chains_with_several_moves_and_files(tmp_path):
    # The peptide has a backbone shear (a two-component move: run_chunk's general path).
    mol, ff, traj = _system("peptide.pdb")
    moves = [tk.sampling.SingleTorsion(0.7), tk.sampling.BackboneShear(0.3)]
    kw = dict(n_steps=600, stride=50, progress=False, equilibrate=300)
    out = tmp_path / "chain{chain}.dcd"
    log = tmp_path / "chain{chain}.csv"
    chains = MonteCarlo(mol, ff, seed=5, moves=moves).run(
        traj, n_chains=2, output=out, log=log, **kw
    )
    for i, child in enumerate(spawn_seeds(5, 2)):
        ref = MonteCarlo(mol, ff, seed=child, moves=moves).run(
            traj, output=tmp_path / f"ref{i}.dcd", log=tmp_path / f"ref{i}.csv", **kw
        )
        assert chains[i].path == tmp_path / f"chain{i}.dcd"
        _same(chains[i], ref, traj.topology)
        assert (tmp_path / f"chain{i}.csv").read_text() == (tmp_path / f"ref{i}.csv").read_text()


def test_later_runs_spawn_fresh_children_and_generator_seeds(dipeptide):
    mol, ff, traj = dipeptide
    kw = dict(n_steps=300, stride=100, progress=False)
    mc = MonteCarlo(mol, ff, seed=3)
    first = mc.run(traj, n_chains=2, **kw)
    second = mc.run(traj, n_chains=2, **kw)
    children = np.random.SeedSequence(3).spawn(4)
    for i in range(2):
        _same(first[i], MonteCarlo(mol, ff, seed=children[i]).run(traj, **kw))
        _same(second[i], MonteCarlo(mol, ff, seed=children[2 + i]).run(traj, **kw))
    # A Generator seed: the children are drawn from it (as torsionkit.seeding does).
    chains = MonteCarlo(mol, ff, seed=np.random.default_rng(9)).run(traj, n_chains=2, **kw)
    for i, child in enumerate(spawn_seeds(np.random.default_rng(9), 2)):
        _same(chains[i], MonteCarlo(mol, ff, seed=child).run(traj, **kw))


def test_one_chain_is_the_plain_run(dipeptide):
    mol, ff, traj = dipeptide
    kw = dict(n_steps=500, stride=50, progress=False, equilibrate=200)
    a = MonteCarlo(mol, ff, seed=8).run(traj, **kw)
    b = MonteCarlo(mol, ff, seed=8).run(traj, n_chains=1, **kw)
    assert isinstance(b, tk.sampling.SamplingResult)
    _same(a, b)
    assert np.array_equal(a.energies, MonteCarlo(mol, ff, seed=8).run(traj, **kw).energies)


def test_bad_n_chains_and_unsupported_options(dipeptide, tmp_path):
    mol, ff, traj = dipeptide
    mc = MonteCarlo(mol, ff, seed=1)
    for bad in (0, -2):
        with pytest.raises(InputError, match="n_chains"):
            mc.run(traj, 10, n_chains=bad, progress=False)
    for bad in (1.5, "2", True):
        with pytest.raises(InputTypeError, match="n_chains"):
            mc.run(traj, 10, n_chains=bad, progress=False)
    with pytest.raises(InputError, match=r"\{chain\}"):
        mc.run(traj, 10, n_chains=2, output=tmp_path / "one.dcd", progress=False)
    assert not (tmp_path / "one.dcd").exists()
    with pytest.raises(InputError, match=r"\{chain\}"):
        mc.run(traj, 10, n_chains=2, log=tmp_path / "one.csv", progress=False)
    with pytest.raises(InputError, match="checkpoint"):
        mc.run(traj, 10, n_chains=2, checkpoint=tmp_path / "c.npz", progress=False)
    with pytest.raises(InputError, match="restart"):
        mc.run(traj, 10, n_chains=2, restart=tmp_path / "c.npz", progress=False)
    rex = ReplicaExchange(mol, ff, temperatures=[300.0, 400.0], seed=1)
    with pytest.raises(InputError, match="n_chains"):
        rex.run(traj, 10, n_chains=2, progress=False)


@pytest.mark.parametrize("k", [1, 3])
def test_rows_drawn_in_threads_are_each_generators_own_draws(k):
    # Each chain's random numbers are drawn on its own thread: the numbers and
    # the generators' states after are those of numpy's own calls.
    from torsionkit.kernels import montecarlo as kmc

    seeds = spawn_seeds(11, k)
    ours = tuple(np.random.default_rng(s) for s in seeds)
    theirs = [np.random.default_rng(s) for s in seeds]
    out = np.empty((k, 1001, 3))
    kmc.draw_rows(ours, out)
    np.testing.assert_array_equal(out, np.stack([g.random((1001, 3)) for g in theirs]))
    assert [g.random() for g in ours] == [g.random() for g in theirs]
