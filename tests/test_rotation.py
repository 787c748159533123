"""Murray's rotation kernels against the seven-step reference, and its invariants."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import torsionkit as tk
from torsionkit.kernels import rotation as kr

from reference import rotate, seven_step_matrix
from strategies import angles, directions, point_clouds, points

RTOL = 1e-12


def scale_of(*arrays) -> float:
    """The magnitude the 1e-12 tolerance is relative to."""
    return max(1.0, *(float(np.max(np.abs(a))) for a in arrays))


@given(points, directions, angles)
def test_matrix_matches_seven_step_product(point, direction, angle):
    m = tk.rotation_matrix(point, direction, angle)
    ref = seven_step_matrix(point, direction, np.deg2rad(angle))
    np.testing.assert_allclose(m[:3, :3], ref[:3, :3], rtol=0, atol=RTOL)
    np.testing.assert_allclose(m[:3, 3], ref[:3, 3], rtol=0, atol=RTOL * scale_of(point))
    np.testing.assert_array_equal(m[3], [0, 0, 0, 1])


@given(points, points, directions, angles)
def test_closed_form_matches_reference(x, point, direction, angle):
    got = tk.rotate_point(x, point, direction, angle)
    ref = rotate(x, point, direction, np.deg2rad(angle))
    np.testing.assert_allclose(got, ref, rtol=0, atol=RTOL * scale_of(x, point))


@given(point_clouds(), points, directions, angles)
def test_rotate_about_axis_matches_reference(xyz, point, direction, angle):
    got = tk.rotate_about_axis(xyz, point, direction, angle)
    ref = rotate(xyz, point, direction, np.deg2rad(angle))
    assert got.shape == xyz.shape and got.dtype == np.float64
    np.testing.assert_allclose(got, ref, rtol=0, atol=RTOL * scale_of(xyz, point))


@given(point_clouds(), points, directions, angles, st.data())
def test_indexed_moves_only_the_chosen_atoms(xyz, point, direction, angle, data):
    n = len(xyz)
    atoms = np.array(sorted(data.draw(st.sets(st.integers(0, n - 1)))), dtype=np.int64)
    got = tk.rotate_about_axis(xyz, point, direction, angle, atoms=atoms)
    fixed = np.setdiff1d(np.arange(n), atoms)
    np.testing.assert_array_equal(got[fixed], xyz[fixed])
    ref = rotate(xyz[atoms], point, direction, np.deg2rad(angle))
    np.testing.assert_allclose(got[atoms], ref, rtol=0, atol=RTOL * scale_of(xyz, point))


@given(st.integers(1, 5), point_clouds(12), points, directions, st.data())
def test_frames_each_get_their_own_angle(n_frames, xyz, point, direction, data):
    frames = np.stack([xyz + f for f in range(n_frames)])
    per_frame = np.array(data.draw(st.lists(angles, min_size=n_frames, max_size=n_frames)))
    got = tk.rotate_about_axis(frames, point, direction, per_frame)
    for f in range(n_frames):
        ref = rotate(frames[f], point, direction, np.deg2rad(per_frame[f]))
        np.testing.assert_allclose(got[f], ref, rtol=0, atol=RTOL * scale_of(frames, point))


@given(point_clouds(), points, directions, angles)
def test_float32_is_rotated_in_float64_and_rounded_once(xyz, point, direction, angle):
    xyz32 = xyz.astype(np.float32)
    got = tk.rotate_about_axis(xyz32, point, direction, angle)
    assert got.dtype == np.float32
    ref = rotate(xyz32.astype(np.float64), point, direction, np.deg2rad(angle))
    # One rounding to float32 of a float64 result: within half an ulp of the value.
    half_ulp = 0.5 * np.spacing(np.abs(ref).astype(np.float32)).astype(np.float64)
    assert np.all(np.abs(got - ref) <= half_ulp + 1e-12 * scale_of(ref, point))


@given(points, directions, angles)
def test_rotation_part_is_orthonormal_with_unit_determinant(point, direction, angle):
    r = tk.rotation_matrix(point, direction, angle)[:3, :3]
    np.testing.assert_allclose(r @ r.T, np.eye(3), rtol=0, atol=1e-13)
    assert abs(np.linalg.det(r) - 1.0) < 1e-13


@given(points, directions, angles, st.floats(-50, 50))
def test_points_on_the_axis_do_not_move(point, direction, angle, s):
    on_axis = point + s * direction / np.linalg.norm(direction)
    got = tk.rotate_point(on_axis, point, direction, angle)
    np.testing.assert_allclose(got, on_axis, rtol=0, atol=RTOL * scale_of(on_axis, point) * 10)


@given(point_clouds(), points, directions, angles)
def test_pairwise_distances_are_preserved(xyz, point, direction, angle):
    got = tk.rotate_about_axis(xyz, point, direction, angle)
    before = np.linalg.norm(xyz[:, None] - xyz[None], axis=-1)
    after = np.linalg.norm(got[:, None] - got[None], axis=-1)
    np.testing.assert_allclose(after, before, rtol=0, atol=1e-11 * scale_of(xyz, point))


@given(point_clouds(), points, directions, angles)
def test_angle_then_its_negative_is_the_identity(xyz, point, direction, angle):
    there = tk.rotate_about_axis(xyz, point, direction, angle)
    back = tk.rotate_about_axis(there, point, direction, -angle)
    np.testing.assert_allclose(back, xyz, rtol=0, atol=1e-11 * scale_of(xyz, point))


@given(point_clouds(), points, directions)
def test_full_turn_is_the_identity(xyz, point, direction):
    got = tk.rotate_about_axis(xyz, point, direction, 360.0)
    np.testing.assert_allclose(got, xyz, rtol=0, atol=1e-11 * scale_of(xyz, point))


@given(point_clouds(), points, directions, angles, angles)
def test_successive_angles_add(xyz, point, direction, a1, a2):
    twice = tk.rotate_about_axis(
        tk.rotate_about_axis(xyz, point, direction, a1), point, direction, a2
    )
    once = tk.rotate_about_axis(xyz, point, direction, a1 + a2)
    np.testing.assert_allclose(twice, once, rtol=0, atol=1e-11 * scale_of(xyz, point))


@given(point_clouds(), points, directions, angles)
def test_reversed_direction_is_negated_angle(xyz, point, direction, angle):
    reversed_axis = tk.rotate_about_axis(xyz, point, -direction, angle)
    negated = tk.rotate_about_axis(xyz, point, direction, -angle)
    np.testing.assert_allclose(reversed_axis, negated, rtol=0, atol=1e-11 * scale_of(xyz, point))


@pytest.mark.parametrize(
    ("direction", "start", "expected"),
    [
        ([1, 0, 0], [0, 1, 0], [0, 0, 1]),
        ([0, 1, 0], [0, 0, 1], [1, 0, 0]),
        ([0, 0, 1], [1, 0, 0], [0, 1, 0]),
        ([0, 0, 5], [1, 0, 0], [0, 1, 0]),
    ],
)
def test_right_hand_rule_about_each_axis(direction, start, expected):
    got = tk.rotate_point(start, [0, 0, 0], direction, 90.0)
    np.testing.assert_allclose(got, expected, atol=1e-15)


@given(point_clouds(), points, directions, angles, st.sampled_from([np.float32, np.float64]))
def test_flat_kernels_match_reference_and_the_indexed_kernel_bit_for_bit(
    xyz, point, direction, angle, dtype
):
    xyz = xyz.astype(dtype)
    rt = kr.axis_rts(point, direction / np.linalg.norm(direction), np.deg2rad([angle]))[0]
    rot, trans = rt[:9].reshape(3, 3), rt[9:]
    # the scalar kernel through an index: what the flat, vectorised ones must equal
    indexed = xyz.copy()
    kr.apply_rt_indexed(xyz, np.arange(len(xyz)), rot, trans, indexed)
    out = np.empty_like(xyz)
    assert kr.rotate_flat(xyz.reshape(-1), rt, out.reshape(-1))
    np.testing.assert_array_equal(out, indexed)
    inplace = xyz.copy()
    assert kr.rotate_flat_inplace(inplace.reshape(-1), rt)
    np.testing.assert_array_equal(inplace, indexed)
    runs = xyz.copy()
    kr.rotate_runs(runs.reshape(-1), np.array([[0, len(xyz)]]), rt)
    np.testing.assert_array_equal(runs, indexed)
    ref = rotate(xyz.astype(np.float64), point, direction, np.deg2rad(angle))
    tol = RTOL * scale_of(xyz, point) if dtype == np.float64 else 1e-6 * scale_of(ref, point)
    np.testing.assert_allclose(out, ref, rtol=0, atol=tol)


@given(point_clouds(), st.data())
def test_runs_turn_exactly_the_atoms_of_their_slices(xyz, data):
    n = len(xyz)
    atoms = np.array(sorted(data.draw(st.sets(st.integers(0, n - 1)))), dtype=np.int64)
    ts = tk.TorsionSet([[0, 0, 0, 0]], atoms, [0, atoms.size], [1.0])
    assert np.array_equal(np.concatenate([np.arange(a, b) for a, b in ts.runs] or [[]]), atoms)
    assert np.all(ts.runs[1:, 0] > ts.runs[:-1, 1])  # maximal: runs never touch
    rt = kr.axis_rts(np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.6, 0.8]), np.array([0.7]))[0]
    expected = xyz.copy()
    kr.apply_rt_indexed(xyz, atoms, rt[:9].reshape(3, 3), rt[9:], expected)
    got = xyz.copy()
    kr.rotate_runs(got.reshape(-1), ts.runs, rt)
    np.testing.assert_array_equal(got, expected)


def test_frame_kernels_report_non_finite_input_and_in_place_ones_change_nothing():
    rng = np.random.default_rng(1)
    xyz = rng.normal(size=(3, 50, 3))
    rts = kr.axis_rts(np.array([0.1, 0.2, 0.3]), np.array([0.6, 0.0, 0.8]), np.array([0.7, 1, 2]))
    out = np.empty_like(xyz)
    assert kr.rotate_frames(xyz.reshape(3, -1), rts, out.reshape(3, -1))
    for f in range(3):
        np.testing.assert_allclose(out[f], xyz[f] @ rts[f, :9].reshape(3, 3).T + rts[f, 9:])
    inplace = xyz.copy()
    assert kr.rotate_frames_inplace(inplace.reshape(3, -1), rts)
    np.testing.assert_array_equal(inplace, out)
    for bad in (np.nan, np.inf, -np.inf):
        broken = xyz.copy()
        broken[2, 17, 1] = bad
        before = broken.copy()
        assert not kr.rotate_frames(broken.reshape(3, -1), rts, out.reshape(3, -1))
        assert not kr.rotate_flat(broken[2].reshape(-1), rts[2], out[2].reshape(-1))
        assert not kr.rotate_frames_inplace(broken.reshape(3, -1), rts)
        assert not kr.rotate_flat_inplace(broken[2].reshape(-1), rts[2])
        np.testing.assert_array_equal(broken, before)  # not a bit changed
    huge = np.full((1, 4, 3), 1e308)  # finite, though R x + t may overflow
    assert kr.rotate_frames(huge.reshape(1, -1), rts[:1], np.empty((1, 12)))


# ------------------------------------------------------- out= and inplace=True


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("shape", [(7, 3), (1, 7, 3), (4, 7, 3)])
def test_out_and_inplace_give_the_bits_of_a_new_array(dtype, shape):
    rng = np.random.default_rng(2)
    xyz = rng.normal(size=shape).astype(dtype)
    angle = 33.0 if len(shape) == 2 else rng.uniform(-180, 180, shape[0])
    args = ([0.1, -0.2, 0.3], [1.0, 2.0, -0.5], angle)
    new = tk.rotate_about_axis(xyz, *args)
    out = np.full_like(xyz, np.nan)
    assert tk.rotate_about_axis(xyz, *args, out=out) is out
    np.testing.assert_array_equal(out, new)
    work = xyz.copy()
    assert tk.rotate_about_axis(work, *args, inplace=True) is work
    np.testing.assert_array_equal(work, new)
    alias = xyz.copy()
    assert tk.rotate_about_axis(alias, *args, out=alias) is alias  # out is xyz: in place
    np.testing.assert_array_equal(alias, new)
    view = xyz.copy()
    flat_view = view.reshape(-1, 3)  # another view of the same memory
    tk.rotate_about_axis(view, *args, out=flat_view.reshape(view.shape))
    np.testing.assert_array_equal(view, new)
    atoms = [5, 1, 1, 3]  # unsorted, repeated: each atom is turned once
    picked = tk.rotate_about_axis(xyz, *args, atoms=atoms)
    work = xyz.copy()
    tk.rotate_about_axis(work, *args, atoms=atoms, inplace=True)
    np.testing.assert_array_equal(work, picked)
    out = np.full_like(xyz, np.nan)
    tk.rotate_about_axis(xyz, *args, atoms=atoms, out=out)
    np.testing.assert_array_equal(out, picked)


def test_inplace_on_a_trajectory_and_out_for_one():
    import mdtraj as md

    top = md.Topology()
    res = top.add_residue("UNK", top.add_chain())
    for name in "ABC":
        top.add_atom(name, md.element.carbon, res)
    traj = md.Trajectory(np.eye(3, dtype=np.float32)[None].repeat(2, 0), top)
    expected = tk.rotate_about_axis(traj, [0, 0, 0], [0, 0, 1], 90.0).xyz
    out = np.empty((2, 3, 3), dtype=np.float32)
    assert tk.rotate_about_axis(traj, [0, 0, 0], [0, 0, 1], 90.0, out=out) is out
    np.testing.assert_array_equal(out, expected)
    xyz = traj.xyz
    assert tk.rotate_about_axis(traj, [0, 0, 0], [0, 0, 1], 90.0, inplace=True) is traj
    assert traj.xyz is xyz
    np.testing.assert_array_equal(traj.xyz, expected)


def test_trajectory_in_trajectory_out():
    import mdtraj as md

    top = md.Topology()
    chain = top.add_chain()
    res = top.add_residue("UNK", chain)
    for name in "ABC":
        top.add_atom(name, md.element.carbon, res)
    traj = md.Trajectory(np.eye(3, dtype=np.float32)[None].repeat(2, 0), top, time=[1.0, 2.0])
    out = tk.rotate_about_axis(traj, [0, 0, 0], [0, 0, 1], 90.0)
    assert isinstance(out, md.Trajectory) and out is not traj
    np.testing.assert_array_equal(out.time, [1.0, 2.0])
    np.testing.assert_allclose(out.xyz[0, 0], [0, 1, 0], atol=1e-7)
    np.testing.assert_array_equal(traj.xyz[0], np.eye(3))
