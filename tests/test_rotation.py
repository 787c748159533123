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


def test_kernels_rotate_in_place_and_into_an_output():
    rng = np.random.default_rng(1)
    xyz = rng.normal(size=(50, 3))
    rot, trans = kr.axis_rt(np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 2.0]), 0.7)
    ref = xyz @ rot.T + trans
    out = np.empty_like(xyz)
    kr.apply_rt(xyz, rot, trans, out)
    np.testing.assert_allclose(out, ref, atol=1e-14)
    inplace = xyz.copy()
    kr.apply_rt(inplace, rot, trans, inplace)
    np.testing.assert_array_equal(inplace, out)
    frames = np.stack([xyz, 2 * xyz]).astype(np.float32)
    rots = np.stack([rot, rot])
    transes = np.stack([trans, trans])
    kr.apply_rt_frames(frames, rots, transes, frames)
    np.testing.assert_allclose(frames[1], (2 * xyz) @ rot.T + trans, atol=1e-5)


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
