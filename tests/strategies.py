"""Hypothesis strategies for points, axes and angles."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

__all__ = ["angles", "directions", "point_clouds", "points"]

coordinate = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
points = arrays(np.float64, 3, elements=coordinate)
angles = st.floats(-720.0, 720.0, allow_nan=False, allow_infinity=False)


@st.composite
def _near_axis(draw):
    """A direction along x, y or z, exactly or tilted off it by a tiny amount."""
    axis = np.zeros(3)
    axis[draw(st.integers(0, 2))] = draw(st.sampled_from([1.0, -1.0]))
    tilt = draw(st.sampled_from([0.0, 1e-12, 1e-8, 1e-4]))
    noise = draw(arrays(np.float64, 3, elements=st.floats(-1, 1)))
    return axis + tilt * noise


_general = arrays(np.float64, 3, elements=st.floats(-10, 10)).filter(
    lambda v: np.linalg.norm(v) > 1e-3
)
directions = st.one_of(_general, _near_axis())


def point_clouds(max_atoms: int = 40):
    return st.integers(1, max_atoms).flatmap(
        lambda n: arrays(np.float64, (n, 3), elements=coordinate)
    )
