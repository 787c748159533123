"""Bad input to the geometry API: errors that name the argument and what it got."""

from __future__ import annotations

import numpy as np
import pytest

import torsionkit as tk
from torsionkit.errors import InputError, InputTypeError

GOOD = np.zeros((4, 3))


@pytest.mark.parametrize(
    ("call", "error", "words"),
    [
        (
            lambda: tk.rotation_matrix([0, 0], [0, 0, 1], 10),
            ValueError,
            "point must have shape (3,)",
        ),
        (
            lambda: tk.rotation_matrix([0, 0, 0], [0, 0, 0], 10),
            ValueError,
            "direction must have non-zero length",
        ),
        (
            lambda: tk.rotation_matrix([0, 0, np.nan], [0, 0, 1], 10),
            ValueError,
            "point must be finite",
        ),
        (
            lambda: tk.rotation_matrix([0, 0, 0], [0, 0, 1], np.inf),
            ValueError,
            "angle must be finite",
        ),
        (
            lambda: tk.rotation_matrix([0, 0, 0], [0, 0, 1], "90"),
            TypeError,
            "angle must be a real number",
        ),
        (
            lambda: tk.rotation_matrix("abc", [0, 0, 1], 1),
            TypeError,
            "point must be an array of numbers",
        ),
        (
            lambda: tk.rotate_point([0, 0, 0], [0, 0, 0], [0, 0, 0], 1),
            ValueError,
            "direction must have non-zero",
        ),
        (
            lambda: tk.rotate_point([1, 2], [0, 0, 0], [0, 0, 1], 1),
            ValueError,
            "point must have shape (3,)",
        ),
        (
            lambda: tk.rotate_about_axis(np.zeros((4, 2)), [0, 0, 0], [0, 0, 1], 1),
            ValueError,
            "xyz must have shape (n_atoms, 3) or (n_frames, n_atoms, 3), got shape (4, 2)",
        ),
        (
            lambda: tk.rotate_about_axis(np.array([["a", "b", "c"]]), [0, 0, 0], [0, 0, 1], 1),
            TypeError,
            "xyz must be an array of real numbers",
        ),
        (
            lambda: tk.rotate_about_axis(np.full((2, 3), np.inf), [0, 0, 0], [0, 0, 1], 1),
            ValueError,
            "xyz must be finite, got inf at index [0, 0]",
        ),
        (
            lambda: tk.rotate_about_axis(GOOD, [0, 0, 0], [0, 0, 1], 1, atoms=[0, 4]),
            ValueError,
            "atoms holds atom index 4, out of range for 4 atoms",
        ),
        (
            lambda: tk.rotate_about_axis(GOOD, [0, 0, 0], [0, 0, 1], 1, atoms=[-1]),
            ValueError,
            "atoms holds atom index -1",
        ),
        (
            lambda: tk.rotate_about_axis(GOOD, [0, 0, 0], [0, 0, 1], 1, atoms=[0.5]),
            TypeError,
            "atoms must hold integer atom indices",
        ),
        (
            lambda: tk.rotate_about_axis(GOOD, [0, 0, 0], [0, 0, 1], [1.0, 2.0]),
            ValueError,
            "angle must be a number or one value per frame, shape (1,)",
        ),
        (
            lambda: tk.compute_dihedrals(GOOD, [0, 1, 2]),
            ValueError,
            "quartets must have shape (4,) or (n, 4)",
        ),
        (
            lambda: tk.compute_dihedrals(GOOD, [0, 1, 2, 4]),
            ValueError,
            "quartets[0] = [0, 1, 2, 4] holds atom index 4, out of range for 4 atoms",
        ),
        (
            lambda: tk.compute_dihedrals(GOOD, [[0, 1, 2, 3], [0, 1, 1, 3]]),
            ValueError,
            "quartets[1] = [0, 1, 1, 3] repeats an atom",
        ),
        (
            lambda: tk.compute_dihedrals(GOOD, [0.0, 1, 2, 3]),
            TypeError,
            "quartets must hold integer",
        ),
        (
            lambda: tk.compute_dihedrals("traj.pdb", [0, 1, 2, 3]),
            TypeError,
            "got the path 'traj.pdb': load it first, e.g. mdtraj.load('traj.pdb')",
        ),
    ],
)
def test_bad_input_is_named(call, error, words):
    with pytest.raises(error) as info:
        call()
    assert words in str(info.value)


OUT_CASES = [
    (np.zeros((4, 2)), InputError, "out must have shape (4, 3), got shape (4, 2)"),
    (np.zeros((1, 4, 3)), InputError, "out must have shape (4, 3), got shape (1, 4, 3)"),
    (np.zeros((4, 3), np.float32), InputTypeError, "out must have dtype float64 (the result's)"),
    ([[0.0] * 3] * 4, InputTypeError, "out must be a numpy array, got list"),
    (np.zeros((3, 4)).T, InputError, "out must be C-contiguous"),
]


@pytest.mark.parametrize(("out", "error", "words"), OUT_CASES)
def test_bad_out_is_named(out, error, words):
    with pytest.raises(error) as info:
        tk.rotate_about_axis(GOOD, [0, 0, 0], [0, 0, 1], 1, out=out)
    assert words in str(info.value)


def test_read_only_or_overlapping_out_and_bad_inplace_targets_are_refused():
    xyz = np.arange(24.0).reshape(8, 3)
    locked = np.zeros((8, 3))
    locked.flags.writeable = False
    with pytest.raises(ValueError, match="out is read-only"):
        tk.rotate_about_axis(xyz, [0, 0, 0], [0, 0, 1], 1, out=locked)
    shifted = np.zeros(27)
    shifted[:24] = xyz.reshape(-1)
    with pytest.raises(ValueError, match="out overlaps xyz"):
        tk.rotate_about_axis(
            shifted[:24].reshape(8, 3), [0, 0, 0], [0, 0, 1], 1, out=shifted[3:].reshape(8, 3)
        )
    with pytest.raises(ValueError, match="out and inplace=True were both given"):
        tk.rotate_about_axis(xyz, [0, 0, 0], [0, 0, 1], 1, out=np.zeros((8, 3)), inplace=True)
    with pytest.raises(TypeError, match="xyz must be float32 or float64 to be rotated in place"):
        tk.rotate_about_axis(np.arange(24).reshape(8, 3), [0, 0, 0], [0, 0, 1], 1, inplace=True)
    with pytest.raises(TypeError, match=r"xyz must be a numpy array or an mdtraj\.Trajectory"):
        tk.rotate_about_axis([[0.0, 0.0, 0.0]], [0, 0, 0], [0, 0, 1], 1, inplace=True)
    with pytest.raises(ValueError, match="C-contiguous and writeable"):
        tk.rotate_about_axis(xyz[::2], [0, 0, 0], [0, 0, 1], 1, inplace=True)
    with pytest.raises(ValueError, match=r"xyz must have shape \(n_atoms, 3\)"):
        tk.rotate_about_axis(np.zeros((4, 2)), [0, 0, 0], [0, 0, 1], 1, inplace=True)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("shape", [(6, 3), (3, 6, 3)])
def test_non_finite_coordinates_are_refused_however_the_result_is_written(bad, shape):
    xyz = np.random.default_rng(0).normal(size=shape)
    where = (4, 1) if len(shape) == 2 else (2, 4, 1)
    xyz[where] = bad
    before = xyz.copy()
    message = f"xyz must be finite, got {bad} at index [{', '.join(map(str, where))}]"
    for kwargs in ({}, {"out": np.empty(shape)}, {"inplace": True}, {"atoms": [0, 4]}):
        with pytest.raises(ValueError) as info:
            tk.rotate_about_axis(xyz, [0, 0, 0], [0, 0, 1], 30.0, **kwargs)
        assert message in str(info.value), kwargs
        np.testing.assert_array_equal(xyz, before)  # in place too: nothing changed
    with pytest.raises(ValueError, match="xyz must be finite"):
        tk.rotate_about_axis(xyz.astype(np.float32), [0, 0, 0], [0, 0, 1], 30.0, inplace=True)
    with pytest.raises(ValueError, match="xyz must be finite"):
        tk.rotate_about_axis(xyz, [0, 0, 0], [0, 0, 1], 30.0, out=xyz)


def test_non_finite_trajectory_coordinates_are_named_as_its_xyz():
    import mdtraj as md

    top = md.Topology()
    res = top.add_residue("UNK", top.add_chain())
    for name in "AB":
        top.add_atom(name, md.element.carbon, res)
    traj = md.Trajectory(np.array([[[0, 0, 0], [1, np.nan, 0]]], dtype=np.float32), top)
    for kwargs in ({}, {"inplace": True}):
        with pytest.raises(
            ValueError, match=r"xyz.xyz must be finite, got nan at index \[0, 1, 1\]"
        ):
            tk.rotate_about_axis(traj, [0, 0, 0], [0, 0, 1], 30.0, **kwargs)


def test_non_finite_coordinates_are_refused_by_compute_dihedrals():
    xyz = np.random.default_rng(0).normal(size=(3, 6, 3))
    xyz[2, 4, 1] = np.nan
    with pytest.raises(ValueError, match=r"traj must be finite, got nan at index \[2, 4, 1\]"):
        tk.compute_dihedrals(xyz, [[0, 1, 2, 3], [1, 2, 3, 4]])
    with pytest.raises(ValueError, match="traj must be finite, got inf"):
        tk.compute_dihedrals(np.where(np.isnan(xyz), np.inf, xyz), [[0, 1, 2, 3], [1, 2, 3, 4]])
    # Atoms that no quartet uses cannot change an angle, and are not searched.
    angles = tk.compute_dihedrals(xyz, [[0, 1, 2, 3]])
    assert np.all(np.isfinite(angles))


def test_inputs_are_never_modified():
    xyz = np.arange(12, dtype=np.float32).reshape(4, 3)
    before = xyz.copy()
    tk.rotate_about_axis(xyz, [0, 0, 0], [1, 0, 0], 33.0)
    tk.rotate_about_axis(xyz, [0, 0, 0], [1, 0, 0], 33.0, atoms=[1, 2])
    np.testing.assert_array_equal(xyz, before)


def test_integer_coordinates_become_float64_and_non_contiguous_input_works():
    xyz = np.arange(24).reshape(8, 3)
    out = tk.rotate_about_axis(xyz, [0, 0, 0], [0, 0, 1], 90.0)
    assert out.dtype == np.float64
    strided = np.arange(48, dtype=np.float64).reshape(8, 6)[:, ::2]
    got = tk.rotate_about_axis(strided, [0, 0, 0], [0, 0, 1], 90.0)
    np.testing.assert_allclose(got[:, 0], -strided[:, 1], atol=1e-12)


def test_flags_must_be_true_or_false(tmp_path):
    """A string for a flag is truthy to Python: it is refused, naming the flag."""
    import mdtraj as md

    from conftest import DATA

    traj = md.load(DATA / "dipeptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    phi = mol.named_torsions("phi")
    calls = [
        ("relax", lambda: tk.scan(traj, phi, spacing=90, molecule=mol, relax="no")),
        ("allow_large_grid", lambda: tk.scan(traj, phi, molecule=mol, allow_large_grid=1)),
        ("inplace", lambda: tk.set_dihedral(traj, phi.quartets[0], 60.0, inplace="yes")),
        ("exclude_amides", lambda: mol.rotatable_torsions(exclude_amides="false")),
        ("rotatable", lambda: tk.dihedral_table(DATA / "dipeptide.pdb", rotatable="yes")),
        ("strip_hydrogens", lambda: tk.prep(DATA / "dipeptide.pdb", tmp_path / "p.pdb",
                                            strip_hydrogens=None)),
    ]  # fmt: skip
    before = traj.xyz.copy()
    for name, call in calls:
        with pytest.raises(InputTypeError, match=f"{name} must be True or False, got"):
            call()
    np.testing.assert_array_equal(traj.xyz, before)
    assert not list(tmp_path.iterdir())
    # numpy's bools are flags too.
    assert len(mol.rotatable_torsions(exclude_amides=np.bool_(True))) > 0
