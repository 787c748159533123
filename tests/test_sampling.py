"""Torsion-space Monte Carlo: the compiled chain against a plain reference, the
sampled distributions against exact quadrature, restarts, interrupts, errors."""

from __future__ import annotations

import itertools
import math
import sys

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import DATA
from torsionkit import config
from torsionkit.forcefield import ForceField
from torsionkit.kernels import montecarlo as kmc
from torsionkit.sampling import (
    BOLTZMANN,
    BackboneShear,
    MonteCarlo,
    ReplicaExchange,
    SingleTorsion,
    load_checkpoint,
)
from torsionkit.topology import Molecule, TorsionSet

from reference import boltzmann_grid, metropolis_chain, set_torsion

# Ryckaert-Bellemans butane, C_n in kJ/mol for psi = phi - 180 degrees
# (J.-P. Ryckaert, A. Bellemans, Chem. Phys. Lett. 30, 123 (1975); as in GROMOS/OPLS-UA).
RB = (9.28, 12.16, -13.12, -3.06, 26.24, -31.5)


def _four_carbons(phi_deg=60.0):
    top = md.Topology()
    res = top.add_residue("BUT", top.add_chain())
    atoms = [top.add_atom(f"C{i + 1}", md.element.carbon, res) for i in range(4)]
    for a, b in itertools.pairwise(atoms):
        top.add_bond(a, b)
    b, ang, phi = 0.153, math.radians(112.0), math.radians(phi_deg)
    xyz = np.array(
        [
            [b * math.cos(ang), b * math.sin(ang), 0.0],
            [0.0, 0.0, 0.0],
            [b, 0.0, 0.0],
            [
                b - b * math.cos(ang),
                b * math.sin(ang) * math.cos(phi),
                b * math.sin(ang) * math.sin(phi),
            ],
        ]
    )
    return Molecule.from_topology(top, xyz), md.Trajectory(xyz[None].astype(np.float32), top)


def _torsion_only(terms):
    """A force field with no pair terms and periodic torsion terms (n, phase_deg, k) on 0-1-2-3."""
    zeros = np.zeros(4)
    return ForceField(
        zeros, zeros, zeros, torsions=[[0, 1, 2, 3]] * len(terms), torsion_params=terms
    )


def _rb_as_fourier():
    """RB in cos(psi) powers rewritten as k (1 + cos(n phi - phase)) terms, exactly."""
    _, c1, c2, c3, c4, c5 = RB
    # cos psi = -cos phi; cos^n expanded into multiple angles.
    a = {
        1: -c1 - 0.75 * c3 - 10.0 / 16.0 * c5,
        2: 0.5 * c2 + 0.5 * c4,
        3: -0.25 * c3 - 5.0 / 16.0 * c5,
        4: c4 / 8.0,
        5: -c5 / 16.0,
    }
    return [[n, 0.0 if k > 0 else 180.0, abs(k)] for n, k in a.items()]


def _rb(phi):
    psi = phi - np.pi
    return sum(c * np.cos(psi) ** n for n, c in enumerate(RB))


def _beta(t=300.0):
    return 1.0 / (BOLTZMANN * t)


def test_rb_fourier_form_matches_the_literature_potential():
    _, traj = _four_carbons()
    ff = _torsion_only(_rb_as_fourier())
    phis = np.deg2rad(np.arange(-175.0, 180.0, 5.0))
    xyz = np.array([set_torsion(traj.xyz[0], [0, 1, 2, 3], [3], p) for p in phis])
    got = ff.energy(xyz)
    want = _rb(phis)
    np.testing.assert_allclose(got - got.min(), want - want.min(), atol=1e-4)


def test_single_torsion_histogram_is_boltzmann_by_chi_square():
    mol, traj = _four_carbons()
    terms = [[1, 0.0, 4.0], [2, 90.0, 2.0], [3, 30.0, 1.0]]
    ff = _torsion_only(terms)
    mc = MonteCarlo(mol, ff, temperature=300.0, step=180.0, seed=11)
    assert len(mc.torsions) == 1
    res = mc.run(traj, n_steps=400_000, stride=4, progress=False)
    phi = md.compute_dihedrals(res.trajectory, [[0, 1, 2, 3]])[:, 0]
    edges = np.linspace(-np.pi, np.pi, 37)
    observed, _ = np.histogram(phi, edges)
    fine = np.linspace(-np.pi, np.pi, 36 * 200, endpoint=False) + np.pi / (36 * 200)
    v = sum(k * (1 + np.cos(n * fine - np.deg2rad(ph))) for n, ph, k in terms)
    weights = np.exp(-_beta() * v).reshape(36, 200).sum(axis=1)
    expected = weights / weights.sum() * observed.sum()
    chi2 = float(((observed - expected) ** 2 / expected).sum())
    # 35 degrees of freedom: the iid 1e-5 tail is at 77; stride 4 keeps correlation small.
    assert chi2 < 77.0, chi2
    # The energies reported are those of the frames.
    np.testing.assert_allclose(res.energies, ff.energy(res.trajectory), atol=1e-3)


def test_butane_trans_fraction_matches_quadrature():
    mol, traj = _four_carbons()
    ff = _torsion_only(_rb_as_fourier())
    mc = MonteCarlo(mol, ff, temperature=300.0, step=180.0, seed=5)
    res = mc.run(traj, n_steps=400_000, stride=4, progress=False)
    phi = md.compute_dihedrals(res.trajectory, [[0, 1, 2, 3]])[:, 0]
    sampled = float(np.mean(np.abs(phi) > np.deg2rad(120.0)))
    grid = np.linspace(-np.pi, np.pi, 72_000, endpoint=False)
    w = np.exp(-_beta() * (_rb(grid) - _rb(grid).min()))
    exact = float(w[np.abs(grid) > np.deg2rad(120.0)].sum() / w.sum())
    assert 0.5 < exact < 0.9  # butane is mostly trans at 300 K
    assert abs(sampled - exact) < 0.01, (sampled, exact)


@pytest.fixture(scope="module")
def dipeptide():
    traj = md.load(str(DATA / "dipeptide.pdb"))
    mol = Molecule.from_trajectory(traj)
    ff = ForceField.steric(mol)
    phi = mol.named_torsions("phi", move="smaller")
    psi = mol.named_torsions("psi", move="smaller")
    return traj, mol, ff, TorsionSet.concatenate([phi, psi])


@pytest.fixture(scope="module")
def dipeptide_grid(dipeptide):
    """Exact (phi, psi) bin populations at 300 K: 144 x 144 grid into 12 x 12 bins."""
    traj, _, ff, ts = dipeptide
    fine = np.deg2rad(np.arange(-180.0, 180.0, 2.5) + 1.25)
    frames = []
    for a in fine:
        x = set_torsion(traj.xyz[0], ts.quartets[0], ts.moving_atoms(0), a, ts.signs[0] > 0)
        for b in fine:
            frames.append(set_torsion(x, ts.quartets[1], ts.moving_atoms(1), b, ts.signs[1] > 0))
    energies = ff.energy(np.array(frames)).reshape(fine.size, fine.size)
    return boltzmann_grid(energies, _beta(), 12)


def _phi_psi_hist(traj, ts):
    angles = md.compute_dihedrals(traj, ts.quartets)
    h, _, _ = np.histogram2d(angles[:, 0], angles[:, 1], bins=12, range=[[-np.pi, np.pi]] * 2)
    return h / h.sum()


def _jsd(p, q):
    m = 0.5 * (p + q)

    def kl(a):
        # np.where evaluates both branches: the empty bins' log(0) is discarded.
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(a > 0, a * np.log(a / m), 0.0).sum()

    return 0.5 * kl(p) + 0.5 * kl(q)


# Sampling noise alone gives a JSD of about (bins - 1) / (8 N_eff) ~ 1e-3 here.
JSD_BOUND = 0.01


def test_dipeptide_phi_psi_match_quadrature(dipeptide, dipeptide_grid):
    traj, mol, ff, ts = dipeptide
    mc = MonteCarlo(mol, ff, temperature=300.0, torsions=ts, step=180.0, seed=3)
    res = mc.run(traj, n_steps=600_000, stride=6, progress=False)
    jsd = _jsd(_phi_psi_hist(res.trajectory, ts), dipeptide_grid)
    assert jsd < JSD_BOUND, jsd
    # A uniform histogram is far away: the test can fail.
    assert _jsd(np.full((12, 12), 1 / 144), dipeptide_grid) > 10 * JSD_BOUND


def test_replica_exchange_lowest_temperature_matches_plain_sampling(dipeptide, dipeptide_grid):
    traj, mol, ff, ts = dipeptide
    rex = ReplicaExchange(
        mol, ff, temperatures=[450.0, 300.0, 650.0], torsions=ts, step=180.0, seed=4,
        exchange_every=500,
    )  # fmt: skip
    assert rex.temperatures.tolist() == [300.0, 450.0, 650.0]
    res = rex.run(traj, n_steps=300_000, stride=6, progress=False)
    assert res.exchange_acceptance.shape == (2,)
    assert np.all((res.exchange_acceptance > 0.05) & (res.exchange_acceptance <= 1.0))
    assert res.replica_energies.shape == (3, 50_000)
    np.testing.assert_array_equal(res.energies, res.replica_energies[0])
    hist = _phi_psi_hist(res.trajectory, ts)
    assert _jsd(hist, dipeptide_grid) < JSD_BOUND
    plain = MonteCarlo(mol, ff, temperature=300.0, torsions=ts, step=180.0, seed=8)
    ref = plain.run(traj, n_steps=300_000, stride=6, progress=False)
    assert _jsd(hist, _phi_psi_hist(ref.trajectory, ts)) < JSD_BOUND
    # Hotter replicas are higher in energy on average.
    means = res.replica_energies.mean(axis=1)
    assert means[0] < means[1] < means[2]


def test_chunk_kernel_matches_plain_reference_chain(dipeptide):
    traj, mol, ff, _ = dipeptide
    mc = MonteCarlo(mol, ff, temperature=300.0, step=60.0, seed=0)
    ts = mc.move_torsions
    n = 300
    randoms = np.random.default_rng(21).random((n, 3))
    frame = traj.xyz[0].astype(np.float64)
    moves = [
        [(int(mc._comp_torsion[c]), float(mc._comp_coef[c]))
         for c in range(mc._comp_offsets[m], mc._comp_offsets[m + 1])]
        for m in range(mc.n_moves)
    ]  # fmt: skip
    steps = np.deg2rad(mc._move_steps_deg)
    want, accepted = metropolis_chain(
        frame, lambda x: float(ff.energy(x)[0]), ts.quartets.tolist(),
        [ts.moving_atoms(t) for t in range(len(ts))], ts.signs, moves, mc._move_cdf, steps,
        _beta(), randoms,
    )  # fmt: skip
    assert 0.2 < accepted.mean() < 0.95
    xyz = frame.copy()
    out = np.empty((n, mol.n_atoms, 3))
    out_e = np.empty(n)
    att = np.zeros(mc.n_moves, np.int64)
    acc = np.zeros(mc.n_moves, np.int64)
    stored = kmc.run_chunk(ff.kernel_params(), xyz, _beta(), *mc._kernel_args(), steps, randoms,
                           1, 0, out, out_e, att, acc)  # fmt: skip
    assert stored == n
    np.testing.assert_allclose(out, want, atol=1e-9)
    assert att.sum() == n and acc.sum() == accepted.sum()
    np.testing.assert_allclose(out_e, ff.energy(want), rtol=1e-9, atol=1e-6)


def test_plan_compiles_only_the_paths_a_run_takes(dipeptide):
    # The steric dipeptide (22 atoms, no torsion terms) with one-torsion moves
    # takes the fast step alone, without the pair cache, Coulomb loops or MMFF's buffered
    # exceptions: nothing else is compiled.
    _, mol, ff, _ = dipeptide
    params = ff.kernel_params()
    singles = np.arange(4, dtype=np.int64)
    form, *flags = kmc.plan(params, mol.n_atoms, singles)
    assert type(form).__name__ == "LJScalar"
    # fast, cached, uncached, general, torsions, cmap, charged, buffered
    assert flags == [True, None, True, None, None, None, None, None]
    # A move of two torsions (a backbone shear) needs the generic step too.
    assert kmc.plan(params, mol.n_atoms, np.array([0, 1, 3], dtype=np.int64))[4] is True


@settings(max_examples=30)
@given(cdf_raw=st.lists(st.floats(0.01, 1.0), min_size=1, max_size=8), u=st.floats(0.0, 0.999999))
def test_choose_move_is_searchsorted(cdf_raw, u):
    cdf = np.cumsum(cdf_raw) / np.sum(cdf_raw)
    cdf[-1] = 1.0
    want = min(int(np.searchsorted(cdf, u, side="right")), len(cdf) - 1)
    assert kmc.choose_move(cdf, u) == want


@settings(max_examples=50)
@given(delta=st.floats(-50, 50), u=st.floats(0.0, 0.999999), beta=st.floats(0.01, 2.0))
def test_metropolis_accept_is_min_one_exp(delta, u, beta):
    assert kmc.metropolis_accept(delta, beta, u) == (delta <= 0 or u < math.exp(-beta * delta))


def test_backbone_shear_turns_phi_and_previous_psi_oppositely():
    traj = md.load(str(DATA / "peptide.pdb"))
    mol = Molecule.from_trajectory(traj)
    mc = MonteCarlo(mol, temperature=1e30, step=40.0, seed=9, moves=BackboneShear())
    res = mc.run(traj, n_steps=1, stride=1, progress=False)
    u = np.random.default_rng(9).random((1, 1, 3))[0, 0]
    theta = 40.0 * (2 * u[1] - 1)
    phi = mol.named_torsions("phi")
    psi = mol.named_torsions("psi")
    quartets = np.concatenate([phi.quartets, psi.quartets])
    before = np.rad2deg(md.compute_dihedrals(traj, quartets)[0])
    after = np.rad2deg(md.compute_dihedrals(res.trajectory, quartets)[0])
    change = (after - before + 180.0) % 360.0 - 180.0
    moved = np.flatnonzero(np.abs(change) > 1e-3)
    assert moved.size == 2
    f, p = moved if moved[0] < len(phi) else moved[::-1]
    assert change[f] == pytest.approx(theta, abs=1e-3)
    assert change[p] == pytest.approx(-theta, abs=1e-3)
    assert phi.quartets[f][0] == psi.quartets[p - len(phi)][2]  # C(i-1) shared


def test_mixed_moves_and_per_torsion_acceptance():
    traj = md.load(str(DATA / "peptide.pdb"))
    mol = Molecule.from_trajectory(traj)
    mc = MonteCarlo(mol, seed=2, moves=[SingleTorsion(0.7), BackboneShear(0.3, step=10.0)])
    res = mc.run(traj, n_steps=5_000, stride=1_000, progress=False, equilibrate=2_000)
    assert len(res.acceptance_per_torsion) == len(res.torsion_labels) == len(mc.torsions)
    assert np.all((res.acceptance_per_torsion >= 0) & (res.acceptance_per_torsion <= 1))
    assert res.trajectory.n_frames == 5
    assert 0.0 < res.acceptance < 1.0
    assert res.step != 30.0  # tuned by equilibration


def test_same_seed_same_run_and_generator_seed(dipeptide):
    traj, mol, ff, _ = dipeptide
    a = MonteCarlo(mol, ff, seed=7).run(traj, 3_000, stride=100, progress=False)
    b = MonteCarlo(mol, ff, seed=np.random.default_rng(7)).run(traj, 3_000, 100, progress=False)
    c = MonteCarlo(mol, ff, seed=8).run(traj, 3_000, stride=100, progress=False)
    np.testing.assert_array_equal(a.trajectory.xyz, b.trajectory.xyz)
    np.testing.assert_array_equal(a.energies, b.energies)
    assert not np.array_equal(a.trajectory.xyz, c.trajectory.xyz)


class _StopAt:
    """A reporter that presses Ctrl-C once the run has passed `step`."""

    def __init__(self, step):
        self.step = step

    def report(self, chunk):
        if chunk.step >= self.step:
            raise KeyboardInterrupt

    def close(self, complete=True):
        pass


def test_interrupt_leaves_valid_output_and_restart_is_bit_for_bit(dipeptide, tmp_path, monkeypatch):
    traj, mol, ff, _ = dipeptide
    monkeypatch.setattr(config, "MC_MAX_CHUNK_STEPS", 1_000)
    full = MonteCarlo(mol, ff, seed=13).run(traj, 10_000, stride=100, progress=False)
    assert full.trajectory.n_frames == 100

    out, log, ck = tmp_path / "part.dcd", tmp_path / "part.csv", tmp_path / "state.npz"
    first = MonteCarlo(mol, ff, seed=13)
    with pytest.raises(KeyboardInterrupt):
        first.run(traj, 10_000, stride=100, output=out, log=log, checkpoint=ck,
                  progress=False, reporters=[_StopAt(4_000)])  # fmt: skip
    assert not list(tmp_path.glob(".part*"))  # temporary files renamed, none left
    part = md.load(str(out), top=traj.topology)
    assert part.n_frames == 40
    np.testing.assert_allclose(part.xyz, full.trajectory.xyz[:40], atol=1e-5)
    rows = np.loadtxt(log, delimiter=",", skiprows=1)
    assert rows.shape[0] == 40
    np.testing.assert_array_equal(rows[:, 1], full.energies[:40])
    assert load_checkpoint(ck)["step"] == 4_000

    # A new sampler with another seed: the checkpoint's generator state wins.
    second = MonteCarlo(mol, ff, seed=999)
    rest = second.run(None, 10_000, stride=100, restart=ck, progress=False)
    np.testing.assert_array_equal(rest.steps, full.steps[40:])
    np.testing.assert_array_equal(rest.trajectory.xyz, full.trajectory.xyz[40:])
    np.testing.assert_array_equal(rest.energies, full.energies[40:])
    assert rest.acceptance == full.acceptance
    np.testing.assert_array_equal(rest.acceptance_per_torsion, full.acceptance_per_torsion)


def test_replica_restart_is_bit_for_bit(dipeptide, tmp_path):
    traj, mol, ff, ts = dipeptide
    kw = dict(temperatures=[300.0, 500.0], torsions=ts, exchange_every=100)
    full = ReplicaExchange(mol, ff, seed=1, **kw).run(traj, 2_000, stride=50, progress=False)
    ck = tmp_path / "rex.npz"
    with pytest.raises(KeyboardInterrupt):
        ReplicaExchange(mol, ff, seed=1, **kw).run(
            traj, 2_000, stride=50, checkpoint=ck, progress=False, reporters=[_StopAt(700)]
        )
    rest = ReplicaExchange(mol, ff, seed=2, **kw).run(None, 2_000, 50, restart=ck, progress=False)
    np.testing.assert_array_equal(rest.trajectory.xyz, full.trajectory.xyz[14:])
    np.testing.assert_array_equal(rest.exchange_acceptance, full.exchange_acceptance)


def test_failed_run_leaves_no_output(dipeptide, tmp_path):
    traj, mol, ff, _ = dipeptide

    class Broken:
        def report(self, chunk):
            raise RuntimeError("reporter failed")

        def close(self, complete=True):
            pass

    out = tmp_path / "x.xtc"
    with pytest.raises(RuntimeError, match="reporter failed"):
        MonteCarlo(mol, ff, seed=0).run(traj, 500, stride=100, output=out, progress=False,
                                        reporters=[Broken()])  # fmt: skip
    assert list(tmp_path.iterdir()) == []


def test_streamed_output_formats(dipeptide, tmp_path):
    traj, mol, ff, _ = dipeptide
    # .cif: mdtraj's PDBx writer keeps only the first frame of a 3-D array,
    # so frames must go one model at a time (4 frames in one chunk here).
    for ext in (".xtc", ".pdb", ".nc", ".cif"):
        path = tmp_path / f"s{ext}"
        res = MonteCarlo(mol, ff, seed=0).run(traj, 1_000, stride=250, output=path, progress=False)
        assert res.trajectory is None and res.path == path
        loaded = res.load(traj.topology) if ext != ".pdb" else res.load()
        assert loaded.n_frames == 4
        np.testing.assert_allclose(ff.energy(loaded), res.energies, atol=0.5)


def test_bad_arguments_are_named(dipeptide, tmp_path):
    traj, mol, ff, _ = dipeptide
    with pytest.raises(ValueError, match="temperature"):
        MonteCarlo(mol, ff, temperature=-1.0)
    with pytest.raises(ValueError, match="step"):
        MonteCarlo(mol, ff, step=0.0)
    with pytest.raises(TypeError, match="seed"):
        MonteCarlo(mol, ff, seed="x")
    with pytest.raises(TypeError, match="mol"):
        MonteCarlo("not a molecule")
    mc = MonteCarlo(mol, ff, seed=0)
    with pytest.raises(ValueError, match="frame has 3 atoms"):
        mc.run(np.zeros((3, 3)), 10)
    with pytest.raises(ValueError, match="n_steps"):
        mc.run(traj, -1)
    with pytest.raises(ValueError, match="mdtraj cannot write format"):
        mc.run(traj, 10, output=tmp_path / "x.abc", progress=False)
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        mc.run(None, 10, restart=tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="BackboneShear"):
        MonteCarlo(mol, ff, moves=BackboneShear())
    ck = tmp_path / "c.npz"
    mc.run(traj, 200, stride=100, checkpoint=ck, progress=False)
    with pytest.raises(ValueError, match="stride"):
        mc.run(None, 400, stride=50, restart=ck, progress=False)
    with pytest.raises(ValueError, match="temperatures"):
        MonteCarlo(mol, ff, temperature=310.0).run(None, 400, stride=100, restart=ck)


@pytest.mark.parametrize(
    ("name", "why"),
    [("r.rst7", "holds one frame"), ("r.ncrst", "holds one frame"), ("r.dtr", "periodic cell"),
     ("r.lammpstrj", "periodic cell"), ("r.arc", "cannot write")],
)  # fmt: skip
def test_outputs_that_cannot_hold_a_run_are_refused_before_it(dipeptide, tmp_path, name, why):
    traj, mol, ff, _ = dipeptide
    with pytest.raises(ValueError, match=why):
        MonteCarlo(mol, ff, seed=0).run(traj, 100, stride=10, output=tmp_path / name,
                                        progress=False)  # fmt: skip
    assert list(tmp_path.iterdir()) == []


def test_hdf5_output_names_pytables_when_missing(dipeptide, tmp_path, monkeypatch):
    traj, mol, ff, _ = dipeptide
    mc = MonteCarlo(mol, ff, seed=0)
    path = tmp_path / "s.h5"
    assert mc.run(traj, 100, stride=50, output=path, progress=False).load().n_frames == 2
    path.unlink()
    monkeypatch.setitem(sys.modules, "tables", None)  # as if PyTables were not installed
    with pytest.raises(ImportError, match="PyTables"):
        mc.run(traj, 100, stride=50, output=path, progress=False)
    assert list(tmp_path.iterdir()) == []
