import ast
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


# Python-level code that may still index the packed buffer itself. Compiled kernels (functions
# decorated with a ``*jit*`` or ``*kernel*`` decorator) and generated-kernel text (strings) are
# exempt wherever they are: index arithmetic is what compiled code does.
LAYOUT_EXEMPT = {
    "state.py": "the layout's own module",
}
# Names the code gives a packed state (2, d, n) or a buffer of its shape. A series of states is
# ``ys`` (k, 2, d, n), whose ``ys[0]`` is a state and is not flagged.
STATE_NAMES = re.compile(r"^(y|y\d|y_\w+|out|delta|comp|mid|err|state|states)$")


def _is_compiled(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    def name(d: ast.expr) -> str:
        d = d.func if isinstance(d, ast.Call) else d
        return d.attr if isinstance(d, ast.Attribute) else getattr(d, "id", "")

    return any("jit" in name(d) or "kernel" in name(d) for d in node.decorator_list)


def _layout_index(index: ast.expr) -> bool:
    """``[0]``, ``[1]``, ``[0, ...]``, ``[:, 1]``, ``[..., 0, :, :]``: the first index that is
    not a full slice or ``...`` picks positions or velocities."""
    parts = index.elts if isinstance(index, ast.Tuple) else [index]
    for part in parts:
        if isinstance(part, ast.Slice) and part.lower is part.upper is part.step is None:
            continue
        if isinstance(part, ast.Constant) and part.value is Ellipsis:
            continue
        return isinstance(part, ast.Constant) and part.value in (0, 1) and part.value is not False
    return False


def layout_slicing(source: str) -> list[tuple[int, str]]:
    """``(line, text)`` of every subscript that picks positions or velocities out of a packed
    state by hand, outside compiled kernels."""
    found: list[tuple[int, str]] = []

    class Visit(ast.NodeVisitor):
        def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
            if not _is_compiled(node):
                self.generic_visit(node)

        visit_AsyncFunctionDef = visit_FunctionDef  # type: ignore[assignment]

        def visit_Subscript(self, node: ast.Subscript) -> None:
            target = node.value
            name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
            if STATE_NAMES.match(name) and _layout_index(node.slice):
                found.append((node.lineno, ast.unparse(node)))
            self.generic_visit(node)

    Visit().visit(ast.parse(source))
    return found


def test_the_layout_check_sees_hand_slicing():
    bad = (
        "def f(y, out, self):\n"
        "    a = y[0]\n    b = self.y[1]\n    out[:, 0] = 1\n    c = y_new[..., 1, :, :]\n"
        "    d = y[0, 2, 3]\n"
        "    ok = (ys[0], y[2], y[i], power[0], s.x[0], y[-1], {'k': 0}['k'])\n"
        "    t = 'y[0] in generated text'\n"
        "@njit(cache=True)\ndef kernel(y):\n    return y[0, 0, 0]\n"
    )
    assert [line for line, _ in layout_slicing(bad)] == [2, 3, 4, 5, 6]


def test_the_packed_layout_is_sliced_only_in_state_py():
    root = Path(particlesim.__file__).parent
    found = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        if rel in LAYOUT_EXEMPT:
            continue
        found += [f"{rel}:{n}: {text}" for n, text in layout_slicing(path.read_text("utf-8"))]
    assert not found, (
        "take positions / velocities with particlesim.state's accessors (position_rows, "
        "velocity_rows, split_rows, positions, velocities, pack, pack_rows):\n" + "\n".join(found)
    )
