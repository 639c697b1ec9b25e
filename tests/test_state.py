import re
from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import particlesim
from particlesim.state import (
    State,
    pack,
    pack_rows,
    position_rows,
    positions,
    velocities,
    velocity_rows,
)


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


@given(st.integers(1, 4), st.integers(1, 5), st.integers(1, 3), st.data())
def test_accessors_take_batches_of_states(k, n, d, data):
    """A series (k, 2, d, n) of states: each accessor gives what it gives one state, stacked."""
    ys = data.draw(arrays(np.float64, (k, 2, d, n), elements=st.floats(-1e6, 1e6)))
    for accessor in (positions, velocities, position_rows, velocity_rows):
        np.testing.assert_array_equal(accessor(ys), np.stack([accessor(y) for y in ys]))
    y = ys[0]
    np.testing.assert_array_equal(pack_rows(position_rows(y), velocity_rows(y)), y)
    np.testing.assert_array_equal(pack(positions(y), velocities(y)), y)


# Modules that still index the packed buffer themselves: the numerical internals (being
# rewritten as compiled kernels in this round). Everything else goes through state.py.
LAYOUT_INTERNALS = ("state.py", "system.py", "fast/", "solvers/", "forces/", "colliders/")
_SLICING = re.compile(r"\b(y|y0|ys|\w+\.y)\[(0|1)\]|\[\.\.\., ?[01], ?:, ?:\]|\[:, ?[01]\]\.T")


def test_the_packed_layout_is_sliced_only_in_state_py():
    root = Path(particlesim.__file__).parent
    found = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        if rel.startswith(LAYOUT_INTERNALS):
            continue
        for lineno, line in enumerate(path.read_text().splitlines(), 1):
            if _SLICING.search(line.split("#")[0]):
                found.append(f"{rel}:{lineno}: {line.strip()}")
    assert not found, "slice the state through particlesim.state:\n" + "\n".join(found)
