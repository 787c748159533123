"""kernels.transfer: a seed carried to new held angles with the relaxed torsions compensating."""

from __future__ import annotations

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import torsionkit as tk
from torsionkit.kernels.dihedral import torsion_moves
from torsionkit.kernels.transfer import TRANSFER_DAMPING, transfer

from conftest import DATA  # isort: skip
from reference import carried, dihedral, rotate  # isort: skip


@pytest.fixture(scope="module")
def peptide():
    """The 140-atom peptide, phi of GLY7 held (its l side moving), the other torsions relaxed."""
    traj = md.load(DATA / "peptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    held = mol.named_torsions("phi")[5]
    return traj.xyz[0].astype(np.float64), held, _relaxed_around(mol, held), traj.topology


def _relaxed_around(mol, held):
    """The torsions a relaxed scan of `held` optimises: the rotatable ones off its bond."""
    axis = {int(held.quartets[0, 1]), int(held.quartets[0, 2])}
    others = mol.rotatable_torsions(exclude_amides=True, move="smaller")
    return others[[t for t, q in enumerate(others.quartets) if {int(q[1]), int(q[2])} != axis]]


def _carry(frame, held, relaxed, target, max_step):
    out = frame.copy()
    transfer(out, relaxed.quartets, relaxed.moving, relaxed.offsets, held.quartets, held.moving,
             held.offsets, held.signs, np.array([target]), max_step, TRANSFER_DAMPING)  # fmt: skip
    return out


def _held_angle(xyz, held):
    i, j, k, l = (int(a) for a in held.quartets[0])  # noqa: E741
    return dihedral(xyz[i], xyz[j], xyz[k], xyz[l])


def _bond_lengths(xyz, topology):
    pairs = np.array([[b[0].index, b[1].index] for b in topology.bonds])
    return np.linalg.norm(xyz[pairs[:, 0]] - xyz[pairs[:, 1]], axis=1)


def test_the_rotation_turns_as_the_jacobian_says():
    """d/dtheta of a turn about j -> k at theta = 0 is u x (r - r_j): the columns' sign."""
    rng = np.random.default_rng(0)
    point, direction, r = rng.normal(size=(3, 3))
    h = 1e-6
    numeric = (rotate(r, point, direction, h) - rotate(r, point, direction, -h)) / (2 * h)
    u = direction / np.linalg.norm(direction)
    np.testing.assert_allclose(numeric, np.cross(u, r - point), atol=1e-8)


@pytest.mark.parametrize("turn_deg, step_deg", [(30.0, 10.0), (-100.0, 25.0), (170.0, 180.0)])
def test_transfer_matches_the_numpy_reference(peptide, turn_deg, step_deg):
    frame, held, relaxed, _ = peptide
    assert held.signs[0] == 1.0  # the reference turns the l side
    target = _held_angle(frame, held) + np.deg2rad(turn_deg)
    target = (target + np.pi) % (2 * np.pi) - np.pi
    out = _carry(frame, held, relaxed, target, np.deg2rad(step_deg))
    sides = [(relaxed.quartets[t], relaxed.moving_atoms(t)) for t in range(len(relaxed))]
    expected = carried(frame, sides, held.quartets[0], held.moving, target,
                       np.deg2rad(step_deg), TRANSFER_DAMPING)  # fmt: skip
    np.testing.assert_allclose(out, expected, atol=1e-9)


def test_a_carried_seed_moves_far_less_than_a_set_one(peptide):
    """Held torsion at its target, bonds kept, and the atoms far nearer their places."""
    frame, held, relaxed, topology = peptide
    target = _held_angle(frame, held) + np.deg2rad(30.0)
    out = _carry(frame, held, relaxed, target, np.deg2rad(10.0))
    plain = frame.copy()
    values = np.array([target])
    torsion_moves(plain, held.quartets, held.moving, held.offsets, held.signs, values, False)
    assert abs(_held_angle(out, held) - target) < 1e-6
    np.testing.assert_allclose(_bond_lengths(out, topology), _bond_lengths(frame, topology),
                               atol=1e-9)  # fmt: skip
    moved = np.sqrt(np.mean(np.sum((out - frame) ** 2, axis=1)))
    swung = np.sqrt(np.mean(np.sum((plain - frame) ** 2, axis=1)))
    assert moved < 0.25 * swung, (moved, swung)


def test_no_change_leaves_the_frame_as_it_was(peptide):
    frame, held, relaxed, _ = peptide
    out = _carry(frame, held, relaxed, _held_angle(frame, held), np.deg2rad(10.0))
    np.testing.assert_allclose(out, frame, atol=1e-12)


@pytest.fixture(scope="module")
def dipeptide():
    traj = md.load(DATA / "dipeptide.pdb")
    return traj, tk.Molecule.from_trajectory(traj)


@given(target=st.floats(-np.pi, np.pi), step=st.floats(0.05, np.pi))
def test_carried_dipeptide_keeps_its_geometry(dipeptide, target, step):
    """Any target, any step: the held phi ends there, bonds and finiteness kept."""
    traj, mol = dipeptide
    frame = traj.xyz[0].astype(np.float64)
    held = mol.named_torsions("phi")
    out = _carry(frame, held, _relaxed_around(mol, held), target, step)
    assert np.all(np.isfinite(out))
    error = (_held_angle(out, held) - target + np.pi) % (2 * np.pi) - np.pi
    assert abs(error) < 1e-6
    np.testing.assert_allclose(_bond_lengths(out, traj.topology),
                               _bond_lengths(frame, traj.topology), atol=1e-9)  # fmt: skip
