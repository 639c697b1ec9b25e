"""A scene's laws in the form the kernel generator needs: the :class:`Plan`.

From a :class:`~particlesim.system.System`, :func:`make_plan` collects the law record of every
force (``Force.law()``) and post-step effect (``Collider.law()``); the writer
(:mod:`particlesim.fast.lines`) then fills the flat parameter tuple ``prm`` the kernels read
and the lines that bind each law function in the generated module. :class:`Unsupported` says
why the compiled engine cannot run a scene.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from particlesim.laws import ArrayLaw, PairLaw, PointLaw, PostLaw
from particlesim.system import System

BLOCK = 1024  # particles per block of the fused passes (and per unit of work for a thread)


class Unsupported(Exception):
    """The compiled engine cannot run this scene (the reason is the message)."""


# -- the plan ----------------------------------------------------------------------------------
@dataclass
class Plan:
    """A scene's laws, in the form the generator and the kernels need (d, n fixed)."""

    d: int
    n: int
    point: list[tuple[PointLaw, bool]] = field(default_factory=list)  # (law, dissipative)
    array: list[tuple[ArrayLaw, bool]] = field(default_factory=list)
    pair: list[PairLaw] = field(default_factory=list)
    post: list[PostLaw] = field(default_factory=list)
    names: list[str] = field(default_factory=list)  # effect kinds, for messages
    prm: list[Any] = field(default_factory=list)
    lines: dict[str, str] = field(default_factory=dict)  # workspace name -> its prm slot
    functions: list[Callable[..., Any]] = field(default_factory=list)
    bindings: list[str] = field(default_factory=list)  # "F0 = _law(module, name)" lines
    # the post-step effects book the exact change of K + U they make (System.exact_post_books:
    # a potential other than a uniform field, where -m a . dx is only a first-order estimate)
    exact_books: bool = False

    @property
    def local(self) -> bool:
        """True when every force acts on each particle alone (the fused RK pass applies)."""
        return not self.array and not self.pair

    @property
    def nblk(self) -> int:
        return max(1, -(-self.n // BLOCK))

    def slot(self, value: Any) -> str:
        """Add ``value`` to the parameter tuple; its name in the generated code."""
        self.prm.append(value)
        return f"q{len(self.prm) - 1}"

    def bind(self, fn: Callable[..., Any], label: str, inline: bool = False) -> str:
        """Bind law function ``fn`` in the generated module (``inline``: numba inlines it, see
        :func:`particlesim.fast.twins.compiled_law`); its name there."""
        name = f"{label}{len(self.bindings)}"
        self.functions.append(fn)
        flag = ", True" if inline else ""
        self.bindings.append(f"{name} = _law({fn.__module__!r}, {fn.__qualname__!r}{flag})")
        return name

    def args(self) -> tuple[Any, ...]:
        return tuple(self.prm)


def make_plan(system: System, compensated: bool = False) -> Plan:
    """The plan of ``system``'s effects; Unsupported when one of them has no compiled law."""
    plan = Plan(d=system.d, n=system.n)
    if not 1 <= plan.d <= 3:
        raise Unsupported(f"the compiled engine runs 1-, 2- and 3-D scenes, not {plan.d}-D")
    for f in system.forces:
        law = f.law()
        if law is None:
            raise Unsupported(f"force {f.kind!r} has no compiled law")
        plan.names.append(f.kind)
        if isinstance(law, PointLaw):
            plan.point.append((law, f.dissipative))
        elif isinstance(law, ArrayLaw):
            plan.array.append((law, f.dissipative))
        elif isinstance(law, PairLaw):
            plan.pair.append(law)
        else:  # pragma: no cover - a new law kind without a generator
            raise Unsupported(f"force {f.kind!r}: unknown law type {type(law).__name__}")
    for e in system.post_step:
        get = getattr(e, "law", None)
        post = get() if callable(get) else None
        if not isinstance(post, PostLaw):
            kind = getattr(e, "kind", type(e).__name__)
            raise Unsupported(f"post-step effect {kind!r} has no compiled law")
        plan.post.append(post)
        plan.names.append(str(getattr(e, "kind", "post")))
    plan.exact_books = system.exact_post_books
    return plan
