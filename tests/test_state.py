import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from particlesim.state import State, pack, positions, velocities


@given(st.integers(1, 6), st.integers(1, 3), st.data())
def test_pack_round_trip_and_views(n, d, data):
    x = data.draw(arrays(np.float64, (n, d), elements=st.floats(-1e6, 1e6)))
    v = data.draw(arrays(np.float64, (n, d), elements=st.floats(-1e6, 1e6)))
    y = pack(x, v)
    assert y.shape == (2, d, n) and y.flags.c_contiguous
    np.testing.assert_array_equal(positions(y), x)
    np.testing.assert_array_equal(velocities(y), v)
    s = State.from_arrays(x, v, np.ones(n))
    s.x[0, 0] = 123.0  # x is a view into the packed buffer
    assert s.y[0, 0, 0] == 123.0


def test_mass_shape_checked():
    import pytest

    with pytest.raises(ValueError):
        State.from_arrays(np.zeros((2, 2)), np.zeros((2, 2)), np.ones(3))
