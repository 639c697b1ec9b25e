"""One generated kernel module per combination of effects: the scene's laws, fused.

From a :class:`~particlesim.system.System` this module builds a :class:`Plan`: the law record of
every force (``Force.law()``) and post-step effect (``Collider.law()``), and the flat parameter
tuple ``prm`` the kernels read. From the plan it writes the Python source of one module:

* each law function bound as a compiled twin (:func:`compiled_law`: ``numba.njit`` of the very
  function in the effect's file, its helpers compiled the same way; the pair laws' rows
  inlined by numba, the others called);
* ``accel(x, v, m, inv_m, prm, out) -> power``: one evaluation of F/m into out (d, n): every
  point law fused into one pass over the particles (blocks of :data:`BLOCK`, split over threads),
  then the array laws, then the pair laws (receivers over threads, each receiver's sum a SIMD
  loop over the sources in order), then the division by m;
* ``post_pass`` (the post-step laws, per particle, in order), ``nc_power``, ``energies``;
* for scenes of point laws only and an explicit tableau, ``rk_fused``: the whole step of one
  particle in registers (straight-line code from the tableau's nonzero coefficients), the
  post-step candidates flagged in the same pass and answered in a second pass over the block
  while it is in cache;
* the generic loops of :mod:`particlesim.fast.loops` (its text, appended).

The module is written to the cache folder under the SHA-256 of its own text plus the full text
of every source file it is built from (each law's module, this file, loops.py), then imported;
its functions are compiled with ``cache=True``, so a later run loads them. Editing any effect
changes the hash: a stale kernel is never loaded. Two variants exist per plan: serial and
``parallel=True`` (prange); per-block partial sums are added in block order, so both give
bit-identical results for any thread count.

Nothing in this file imports numba at import time; :func:`load` does.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import os
import re
import sys
import tempfile
import types
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from particlesim.laws import ArrayLaw, PairLaw, PointLaw, PostLaw
from particlesim.system import System

BLOCK = 1024  # particles per block of the fused passes (and per unit of work for a thread)
VERSION = "1"


# the adaptive loop's step-size controller (solvers/step_control.py), bound compiled in every module
CONTROL = "particlesim.solvers.step_control"
CONTROL_FUNCTIONS = (
    "accepted_factor",
    "lands_on_end",
    "rejected_factor",
    "remembered_error",
    "step_floor",
)


class Unsupported(Exception):
    """The compiled engine cannot run this scene (the reason is the message)."""


# -- compiling a law and its helpers ---------------------------------------------------------
_COMPILED: dict[tuple[str, str, bool], Any] = {}


def compiled_law(module: str, name: str, inline: bool = False) -> Any:
    """``numba.njit`` of the plain function ``module.name``, whose globals are rebound so that
    every plain Python function it calls is compiled the same way. ``inline``: numba's
    IR-level ``inline="always"``, for the pair laws' rows: LLVM does not inline a law across
    numba's module boundary, and a call per receiver row doubles the cost of a small n-body
    scene (3 bodies, rk4: 1.11 against 0.60 us a step); the other laws are called once per
    particle and stage, where a call costs nothing measurable, and inlining them (the
    colliders' responses at every site) multiplied a scene's first compile by up to 6."""
    key = (module, name, inline)
    if key in _COMPILED:
        return _COMPILED[key]
    fn = getattr(importlib.import_module(module), name)
    out = _jit(fn, {}, inline)
    _COMPILED[key] = out
    return out


def _jit(fn: types.FunctionType, seen: dict[int, Any], inline: bool) -> Any:
    from numba import njit

    if id(fn) in seen:
        return seen[id(fn)]
    glb = dict(fn.__globals__)
    for name in _referenced(fn):
        obj = glb.get(name)
        if isinstance(obj, types.FunctionType):
            glb[name] = _jit(obj, seen, inline)
    clone = types.FunctionType(fn.__code__, glb, fn.__name__, fn.__defaults__, fn.__closure__)
    clone.__qualname__ = fn.__qualname__
    clone.__module__ = fn.__module__
    options: dict[str, Any] = {"inline": "always"} if inline else {}
    out = njit(error_model="numpy", **options)(clone)
    seen[id(fn)] = out
    return out


def _referenced(fn: types.FunctionType) -> set[str]:
    names: set[str] = set()
    stack = [fn.__code__]
    while stack:
        code = stack.pop()
        names.update(code.co_names)
        stack.extend(c for c in code.co_consts if isinstance(c, types.CodeType))
    return names


def law_sources(functions: list[Callable[..., Any]]) -> list[str]:
    """The source files of the given law functions and of every plain function they reach."""
    files: set[str] = set()
    seen: set[int] = set()
    stack = list(functions)
    while stack:
        fn = stack.pop()
        if id(fn) in seen or not isinstance(fn, types.FunctionType):
            continue
        seen.add(id(fn))
        src = inspect.getsourcefile(fn)
        if src:
            files.add(src)
        for name in _referenced(fn):
            obj = fn.__globals__.get(name)
            if isinstance(obj, types.FunctionType):
                stack.append(obj)
    return sorted(files)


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
        :func:`compiled_law`); its name there."""
        name = f"{label}{len(self.bindings)}"
        self.functions.append(fn)
        flag = ", True" if inline else ""
        self.bindings.append(f"{name} = _law({fn.__module__!r}, {fn.__qualname__!r}{flag})")
        return name

    def args(self) -> tuple[Any, ...]:
        return tuple(self.prm)


def _mask(n: int, idx: np.ndarray | None) -> np.ndarray | None:
    if idx is None:
        return None
    mk = np.zeros(n, dtype=np.uint8)
    mk[np.asarray(idx, dtype=np.int64)] = 1
    return mk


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
    return plan


# -- source generation ------------------------------------------------------------------------
_ROW = re.compile(r"\b([A-Za-z_]\w*)\[((?:\d+, )*)p\]")


def _vec(prefix: str, d: int) -> list[str]:
    """Names of a 3-vector's components: real variables below d, the literal 0.0 above."""
    return [f"{prefix}{c}" if c < d else "0.0" for c in range(3)]


class _Writer:
    """The text of one generated module for one plan."""

    def __init__(self, plan: Plan, parallel: bool, compensated: bool, tableau: Any):
        self.plan = plan
        self.parallel = parallel
        self.compensated = compensated
        self.tableau = tableau
        self.out: list[str] = []
        self._point_calls: list[tuple[str, str | None, list[str], bool, str | None, list[str]]] = []
        self._post_calls: list[tuple[str, str, str | None, list[str]]] = []
        self._build_params()

    # -- parameters ------------------------------------------------------------------------
    def _param_exprs(self, values: tuple[Any, ...]) -> list[str]:
        exprs = []
        for v in values:
            if isinstance(v, np.ndarray):
                name = self.plan.slot(np.ascontiguousarray(v, dtype=np.float64))
                exprs.append(f"{name}[p]")
            else:
                exprs.append(self.plan.slot(float(v)))
        return exprs

    def _build_params(self) -> None:
        plan = self.plan
        n = plan.n
        for law, diss in plan.point:
            f = plan.bind(law.force, "F")
            u = plan.bind(law.potential, "U") if law.potential is not None else None
            mk = _mask(n, law.particles)
            mname = plan.slot(mk) if mk is not None else None
            self._point_calls.append((f, mname, self._param_exprs(law.params), diss, u, []))
        self._array_calls: list[tuple[str, str | None, list[str], bool]] = []
        for arr_law, diss in plan.array:
            f = plan.bind(arr_law.force, "A")
            u = plan.bind(arr_law.potential, "AU") if arr_law.potential is not None else None
            names = [plan.slot(v) for v in arr_law.params]
            self._array_calls.append((f, u, names, diss))
        self._pair_calls: list[dict[str, Any]] = []
        for pair_law in plan.pair:
            law_p = pair_law
            info: dict[str, Any] = {"row": plan.bind(law_p.row, "PR", inline=True)}
            if law_p.potential_row is not None:
                info["prow"] = plan.bind(law_p.potential_row, "PP", inline=True)
            s = np.ascontiguousarray(law_p.s, np.float64)
            recv = law_p.receivers
            src = law_p.sources
            info["c"] = plan.slot(float(law_p.c))
            info["eps2"] = plan.slot(float(law_p.eps2))
            info["s"] = plan.slot(s)
            n_src = n if src is None else len(src)
            col = np.full(n, -1, dtype=np.int64)
            col[np.arange(n) if src is None else np.asarray(src, np.int64)] = np.arange(n_src)
            rows = np.arange(n) if recv is None else np.asarray(recv, np.int64)
            info["recv"] = None if recv is None else plan.slot(rows)
            info["col"] = plan.slot(np.ascontiguousarray(col[rows]))
            if src is None:
                info["src"] = None
                info["ss"] = info["s"]
                info["nsrc"] = "n"  # sizes are read from the arrays, never written into the text
            else:
                info["src"] = plan.slot(np.asarray(src, np.int64))
                info["ss"] = plan.slot(np.ascontiguousarray(s[np.asarray(src, np.int64)]))
                info["nsrc"] = f"{info['src']}.shape[0]"
            info["sx"] = plan.slot(np.zeros((3, max(n_src, 1))))
            info["phi"] = plan.slot(np.zeros(n))
            in_src = np.zeros(n, dtype=bool)
            in_src[slice(None) if src is None else np.asarray(src, np.int64)] = True
            in_recv = np.zeros(n, dtype=bool)
            in_recv[rows] = True
            # receivers that are also sources count their pairs with other receivers twice
            info["nested"] = bool(np.all(in_recv[in_src]))  # sources within receivers
            info["half"] = plan.slot(np.where(in_src[rows], 0.5, 1.0))
            src_idx = np.arange(n) if src is None else np.asarray(src, np.int64)
            info["wsrc"] = plan.slot(np.where(in_recv[src_idx], 0.5, 1.0))
            info["insrc"] = plan.slot(in_src[rows].astype(np.uint8))
            info["ones"] = plan.slot(np.ones(max(n_src, 1)))
            self._pair_calls.append(info)
        for post_law in plan.post:
            c = plan.bind(post_law.candidate, "C")
            r = plan.bind(post_law.respond, "R")
            mk = _mask(n, post_law.particles)
            mname = plan.slot(mk) if mk is not None else None
            self._post_calls.append((c, r, mname, self._param_exprs(post_law.params)))
        nblk = plan.nblk
        npost = max(1, len(plan.post))
        plan.lines = {
            "wpw": plan.slot(np.zeros(nblk)),
            "wz": plan.slot(np.zeros(nblk)),
            "wcnt": plan.slot(np.zeros(nblk, np.int64)),
            "whits": plan.slot(np.zeros((nblk, npost), np.int64)),
            "wdiss": plan.slot(np.zeros((nblk, npost))),
            "hits": plan.slot(np.zeros(npost, np.int64)),
            "diss": plan.slot(np.zeros(npost)),
            "flags": plan.slot(np.zeros(max(plan.n, 1), np.uint8)),
            "zrow": plan.slot(np.zeros(max(plan.n, 1))),
            "wek": plan.slot(np.zeros(nblk)),
            "wep": plan.slot(np.zeros(nblk)),
        }

    # -- text helpers ----------------------------------------------------------------------
    def localize(self, start: int) -> None:
        """Rewrite every ``for p in range(lo, hi):`` loop emitted since line ``start`` to run
        over contiguous 1-D views of the block (``name[..., p]`` -> ``name_..[p]``, the views
        made before the loop): LLVM vectorizes that form, not the offset one."""
        o = self.out
        i = start
        while i < len(o):
            line = o[i]
            if line.strip() != "for p in range(lo, hi):":
                i += 1
                continue
            indent = len(line) - len(line.lstrip())
            j = i + 1
            while j < len(o) and (not o[j].strip() or len(o[j]) - len(o[j].lstrip()) > indent):
                j += 1
            views: dict[str, str] = {}

            def view(m: re.Match[str], views: dict[str, str] = views) -> str:
                name, lead = m.group(1), m.group(2)
                key = f"{name}_{lead.replace(', ', '_')}" if lead else f"{name}_"
                views[key] = f"{name}[{lead}lo:hi]"
                return f"{key}[p]"

            body = [_ROW.sub(view, b) for b in o[i + 1 : j]]
            pad = " " * indent
            head = [f"{pad}{k} = {v}" for k, v in views.items()]
            o[i:j] = [*head, f"{pad}for p in range(hi - lo):", *body]
            i += len(head) + 1 + len(body)

    def emit(self, text: str, indent: int = 0) -> None:
        pad = " " * indent
        for line in text.splitlines():
            self.out.append(pad + line if line.strip() else "")

    def unpack(self, indent: int) -> None:
        pad = " " * indent
        for i in range(len(self.plan.prm)):
            self.out.append(f"{pad}q{i} = prm[{i}]")

    def point_forces(self, X: list[str], V: list[str], indent: int, power: bool) -> None:
        """Lines summing every point law's force at particle p into f0..f{d-1} (and pw)."""
        d = self.plan.d
        pad = " " * indent
        o = self.out
        for c in range(d):
            o.append(f"{pad}f{c} = 0.0")
        if power:
            o.append(f"{pad}pw = 0.0")
        for e, (f, mk, args, diss, _u, _x) in enumerate(self._point_calls):
            call = f"{f}({', '.join(X)}, {', '.join(V)}, mp{''.join(', ' + a for a in args)})"
            o.append(f"{pad}t{e}_0, t{e}_1, t{e}_2, t{e}_3 = {call}")
            for c in range(d):
                if mk is None:
                    o.append(f"{pad}f{c} += t{e}_{c}")
                else:
                    o.append(f"{pad}f{c} = (f{c} + t{e}_{c}) if {mk}[p] != 0 else f{c}")
            if power and diss:
                if mk is None:
                    o.append(f"{pad}pw += t{e}_3")
                else:
                    o.append(f"{pad}pw = (pw + t{e}_3) if {mk}[p] != 0 else pw")

    def candidates(self, A: list[str], B: list[str], indent: int) -> None:
        """Line setting ``flag`` (0/1): some post law may act on particle p."""
        pad = " " * indent
        terms = []
        for c, _r, mk, args in self._post_calls:
            call = f"{c}({', '.join(A)}, {', '.join(B)}{''.join(', ' + a for a in args)})"
            terms.append(f"(({mk}[p] != 0) & {call})" if mk is not None else f"({call})")
        self.out.append(f"{pad}flag = {' | '.join(terms) if terms else 'False'}")

    def energy_terms(self, X: list[str], V: list[str], indent: int, sign: str) -> None:
        """Lines adding (sign "+") or removing ("-") particle p's kinetic and point-law
        potential energy to/from the block sums ek, ep."""
        d = self.plan.d
        pad = " " * indent
        o = self.out
        o.append(f"{pad}ek {sign}= 0.5 * mp * ({' + '.join(f'{V[c]} * {V[c]}' for c in range(d))})")
        for _f, mk, args, _diss, u, _x in self._point_calls:
            if u is None:
                continue
            call = f"{u}({', '.join(X)}, mp{''.join(', ' + a for a in args)})"
            if mk is None:
                o.append(f"{pad}ep {sign}= {call}")
            else:
                o.append(f"{pad}ep {sign}= {call} if {mk}[p] != 0 else 0.0")

    def respond_block(self, y0: str, y1: str, indent: int, energy: bool = False) -> None:
        """Lines answering the flagged particles lo .. hi-1 of block b (scalar, in order);
        ``energy``: keep the block's energy sums ek, ep up to date (when ``track``)."""
        d = self.plan.d
        L = self.plan.lines
        o = self.out
        pad = " " * indent
        o.append(f"{pad}for p in range(lo, hi):")
        o.append(f"{pad}    if {L['flags']}[p] != 0:")
        p2 = pad + "        "
        for c in range(d):
            o.append(f"{p2}a{c} = {y0}[0, {c}, p]")
            o.append(f"{p2}av{c} = {y0}[1, {c}, p]")
            o.append(f"{p2}b{c} = {y1}[0, {c}, p]")
            o.append(f"{p2}bv{c} = {y1}[1, {c}, p]")
        o.append(f"{p2}mp = m[p]")
        A, AV, B, BV = _vec("a", d), _vec("av", d), _vec("b", d), _vec("bv", d)
        if energy:
            o.append(f"{p2}if track:")
            self.energy_terms(B, BV, len(p2) + 4, "-")
        for k, (cand, resp, mk, args) in enumerate(self._post_calls):
            extra = "".join(", " + a for a in args)
            test = f"{cand}({', '.join(A)}, {', '.join(B)}{extra})"
            if mk is not None:
                test = f"{mk}[p] != 0 and {test}"
            o.append(f"{p2}if {test}:")
            outs = [f"b{c}" if c < d else f"_b{c}" for c in range(3)]
            outs += [f"bv{c}" if c < d else f"_bv{c}" for c in range(3)]
            o.append(
                f"{p2}    {', '.join(outs)}, hh, dd = {resp}({', '.join(A)}, {', '.join(AV)}, "
                f"{', '.join(B)}, {', '.join(BV)}, hk, mp{extra})"
            )
            o.append(f"{p2}    {L['whits']}[b, {k}] += hh")
            o.append(f"{p2}    {L['wdiss']}[b, {k}] += dd")
        if energy:
            o.append(f"{p2}if track:")
            self.energy_terms(B, BV, len(p2) + 4, "+")
        for c in range(d):
            o.append(f"{p2}{y1}[0, {c}, p] = b{c}")
            o.append(f"{p2}{y1}[1, {c}, p] = bv{c}")
        o.append(f"{p2}if comp.shape[2] == n:")
        for c in range(d):
            o.append(f"{p2}    comp[0, {c}, p] = 0.0")
            o.append(f"{p2}    comp[1, {c}, p] = 0.0")

    def post_totals(self, indent: int) -> None:
        """Lines adding the per-block collider tallies into the totals, in block order."""
        L = self.plan.lines
        pad = " " * indent
        self.emit(
            f"""for b in range(nblk):
    if {L["wcnt"]}[b] != 0:
        moved = True
        for k in range({len(self._post_calls)}):
            {L["hits"]}[k] += {L["whits"]}[b, k]
            {L["diss"]}[k] += {L["wdiss"]}[b, k]
            {L["whits"]}[b, k] = 0
            {L["wdiss"]}[b, k] = 0.0""",
            indent,
        )
        del pad

    # -- the module ------------------------------------------------------------------------
    def module(self) -> str:
        plan = self.plan
        o = self.out
        o += [
            "# generated by particlesim.fast.generate: do not edit",
            f"# effects: {', '.join(plan.names) or 'none'}; d = {plan.d}; "
            f"parallel = {self.parallel}",
            "import math",
            "",
            "import numpy as np",
            "from numba import njit, prange",
            "",
            "from particlesim.fast.generate import compiled_law as _law",
            "",
            f"PARALLEL = {self.parallel}",
            f"BLOCK = {BLOCK}",
            'kernel = njit(cache=True, error_model="numpy")',
            'kernel_fm = njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract"})',
            'pkernel = njit(cache=True, error_model="numpy", parallel=PARALLEL)',
            'pkernel_fm = njit(cache=True, error_model="numpy", parallel=PARALLEL, '
            'fastmath={"reassoc", "contract"})',
            "# accel, serial: inlined into the loop that calls it (a call would copy the parameter",
            "# tuple per evaluation, most of a small scene's step); threaded: called (inlining",
            "# would serialize its prange)",
            'akernel_fm = njit(cache=True, error_model="numpy", parallel=PARALLEL, '
            'fastmath={"reassoc", "contract"}, inline="never" if PARALLEL else "always")',
            "",
        ]
        o += plan.bindings
        o += [f"{name} = _law({CONTROL!r}, {name!r})" for name in CONTROL_FUNCTIONS]
        o.append("")
        self.accel()
        self.nc_power()
        self.post_pass()
        self.post_dissipated()
        self.energies()
        if self.tableau is not None and plan.local:
            self.rk_fused()
        o.append("")
        o.append(_template())
        return _serial_without_prange("\n".join(o) + "\n")

    def accel(self) -> None:
        plan = self.plan
        d = plan.d
        o = self.out
        L = plan.lines
        alone = plan.local
        o += [
            "",
            "@akernel_fm",
            "def accel(x, v, m, inv_m, prm, out):  # pragma: no cover - compiled",
            '    """F/m of every effect into out (d, n); returns the non-conservative power."""',
            "    n = x.shape[1]",
            "    nblk = (n + BLOCK - 1) // BLOCK",
        ]
        self.unpack(4)
        power = any(diss for _, _, _, diss, _, _ in self._point_calls)
        mark = len(o)
        o += [
            "    for b in prange(nblk):",
            "        lo = b * BLOCK",
            "        hi = min(n, lo + BLOCK)",
            "        bp = 0.0",
            "        for p in range(lo, hi):",
        ]
        for c in range(d):
            o.append(f"            X{c} = x[{c}, p]")
            o.append(f"            V{c} = v[{c}, p]")
        o.append("            mp = m[p]")
        self.point_forces(_vec("X", d), _vec("V", d), 12, power)
        for c in range(d):
            o.append(
                f"            out[{c}, p] = f{c} * inv_m[p]"
                if alone
                else f"            out[{c}, p] = f{c}"
            )
        if power:
            o.append("            bp += pw")
        o.append(f"        {L['wpw']}[b] = bp")
        self.localize(mark)
        o += [
            "    power = 0.0",
            "    for b in range(nblk):",
            f"        power += {L['wpw']}[b]",
        ]
        for f, _u, names, diss in self._array_calls:
            call = f"{f}(x, v, out{''.join(', ' + a for a in names)})"
            o.append(f"    power += {call}" if diss else f"    {call}")
        for info in self._pair_calls:
            self.pair_pass(info, 4, force=True)
        if not alone:
            mark = len(o)
            o += [
                "    for b in prange(nblk):",
                "        lo = b * BLOCK",
                "        hi = min(n, lo + BLOCK)",
                "        for p in range(lo, hi):",
                "            im = inv_m[p]",
            ]
            for c in range(d):
                o.append(f"            out[{c}, p] *= im")
            self.localize(mark)
        o.append("    return power")

    def pair_pass(self, info: dict[str, Any], indent: int, force: bool) -> None:
        """Lines of one pair law: gather the sources, then each receiver's row (prange)."""
        d = self.plan.d
        L = self.plan.lines
        pad = " " * indent
        o = self.out
        sx = info["sx"]
        if info["src"] is None:
            rows = [f"x[{c}]" if c < d else L["zrow"] for c in range(3)]
        else:
            o.append(f"{pad}for jj in range({info['nsrc']}):")
            o.append(f"{pad}    js = {info['src']}[jj]")
            for c in range(d):
                o.append(f"{pad}    {sx}[{c}, jj] = x[{c}, js]")
            rows = [f"{sx}[{c}]" for c in range(3)]
        o.append(f"{pad}S0 = {rows[0]}")
        o.append(f"{pad}S1 = {rows[1]}")
        o.append(f"{pad}S2 = {rows[2]}")
        nrecv = "n" if info["recv"] is None else f"{info['recv']}.shape[0]"
        o.append(f"{pad}for r in prange({nrecv}):")
        p2 = pad + "    "
        o.append(f"{p2}i = r" if info["recv"] is None else f"{p2}i = {info['recv']}[r]")
        o.append(f"{p2}col = {info['col']}[r]")
        xi = [f"x[{c}, i]" if c < d else "0.0" for c in range(3)]
        o.append(f"{p2}xi0 = {xi[0]}")
        o.append(f"{p2}xi1 = {xi[1]}")
        o.append(f"{p2}xi2 = {xi[2]}")
        row, eps2, ss, ns = info["row"], info["eps2"], info["ss"], info["nsrc"]
        args = "xi0, xi1, xi2, S0, S1, S2, " + ss
        o += [
            f"{p2}if col < 0:",
            f"{p2}    a0, a1, a2, ph = {row}({args}, 0, {ns}, {eps2})",
            f"{p2}else:",
            f"{p2}    a0, a1, a2, ph = {row}({args}, 0, col, {eps2})",
            f"{p2}    b0, b1, b2, ph2 = {row}({args}, col + 1, {ns}, {eps2})",
            f"{p2}    a0 += b0",
            f"{p2}    a1 += b1",
            f"{p2}    a2 += b2",
            f"{p2}    ph += ph2",
            f"{p2}{info['phi']}[i] = ph",
        ]
        if force:
            o.append(f"{p2}cs = {info['c']} * {info['s']}[i]")
            for c in range(d):
                o.append(f"{p2}out[{c}, i] += cs * a{c}")

    def nc_power(self) -> None:
        """nc_power(x, v, m, prm): power of the dissipative laws alone (W)."""
        plan = self.plan
        d = plan.d
        o = self.out
        o += [
            "",
            "@kernel_fm",
            "def nc_power(x, v, m, prm):  # pragma: no cover - compiled",
            "    n = x.shape[1]",
        ]
        self.unpack(4)
        o.append("    power = 0.0")
        if any(diss for _, _, _, diss, _, _ in self._point_calls):
            o.append("    for p in range(n):")
            for c in range(d):
                o.append(f"        X{c} = x[{c}, p]")
                o.append(f"        V{c} = v[{c}, p]")
            o.append("        mp = m[p]")
            self.point_forces(_vec("X", d), _vec("V", d), 8, True)
            o.append("        power += pw")
        if any(diss for *_, diss in self._array_calls):
            o.append("    scr = np.zeros((x.shape[0], n))")
            for f, _u, names, diss in self._array_calls:
                if diss:
                    o.append(f"    power += {f}(x, v, scr{''.join(', ' + a for a in names)})")
        o.append("    return power")

    def post_pass(self) -> None:
        """post_pass(y0, y1, hk, m, prm, comp) -> changed: the post-step laws after a step."""
        plan = self.plan
        d = plan.d
        o = self.out
        L = plan.lines
        o += [
            "",
            "@pkernel",
            "def post_pass(y0, y1, hk, m, prm, comp):  # pragma: no cover - compiled",
        ]
        if not self._post_calls:
            o.append("    return False")
            return
        o += ["    n = y0.shape[2]", "    nblk = (n + BLOCK - 1) // BLOCK"]
        self.unpack(4)
        mark = len(o)
        o += [
            "    for b in prange(nblk):",
            "        lo = b * BLOCK",
            "        hi = min(n, lo + BLOCK)",
            "        cnt = 0",
            "        for p in range(lo, hi):",
        ]
        for c in range(d):
            o.append(f"            a{c} = y0[0, {c}, p]")
            o.append(f"            b{c} = y1[0, {c}, p]")
        self.candidates(_vec("a", d), _vec("b", d), 12)
        o += [
            f"            {L['flags']}[p] = flag",
            "            cnt += flag",
            f"        {L['wcnt']}[b] = cnt",
        ]
        self.localize(mark)
        o.append("        if cnt != 0:")
        self.respond_block("y0", "y1", 12)
        o.append("    moved = False")
        self.post_totals(4)
        o.append("    return moved")

    def post_dissipated(self) -> None:
        """post_dissipated(prm): energy the post-step effects removed in this call (J)."""
        o = self.out
        o += [
            "",
            "@kernel",
            "def post_dissipated(prm):  # pragma: no cover - compiled",
            f"    tot = prm[{int(self.plan.lines['diss'][1:])}]",
            "    z = 0.0",
            "    for k in range(tot.shape[0]):",
            "        z += tot[k]",
            "    return z",
        ]

    def energies(self) -> None:
        """energies(y, m, prm, fresh) -> (kinetic, potential): the pair potentials from a pair
        pass when ``fresh``, else from the phi of the last evaluation (at these positions)."""
        plan = self.plan
        d = plan.d
        o = self.out
        o += [
            "",
            "@pkernel_fm",
            "def energies(y, m, prm, fresh):  # pragma: no cover - compiled",
            "    x = y[0]",
            "    v = y[1]",
            "    n = x.shape[1]",
        ]
        self.unpack(4)
        o += ["    kin = 0.0", "    pot = 0.0", "    for p in range(n):", "        mp = m[p]"]
        for c in range(d):
            o.append(f"        X{c} = x[{c}, p]")
            o.append(f"        V{c} = v[{c}, p]")
        o.append(f"        kin += 0.5 * mp * ({' + '.join(f'V{c} * V{c}' for c in range(d))})")
        X = _vec("X", d)
        for _f, mk, args, _diss, u, _x in self._point_calls:
            if u is None:
                continue
            call = f"{u}({', '.join(X)}, mp{''.join(', ' + a for a in args)})"
            if mk is None:
                o.append(f"        pot += {call}")
            else:
                o.append(f"        if {mk}[p] != 0:")
                o.append(f"            pot += {call}")
        for _f, u, names, _diss in self._array_calls:
            if u is not None:
                o.append(f"    pot += {u}(x{''.join(', ' + a for a in names)})")
        for info in self._pair_calls:
            nrecv = "n" if info["recv"] is None else f"{info['recv']}.shape[0]"
            if info["nested"]:
                o.append("    if fresh:")
                self.pair_pass(info, 8, force=False)
                o += [
                    "    up = 0.0",
                    f"    for r in range({nrecv}):",
                    "        i = r" if info["recv"] is None else f"        i = {info['recv']}[r]",
                    f"        up += {info['half']}[r] * {info['s']}[i] * {info['phi']}[i]",
                    f"    pot -= {info['c']} * up",
                ]
            else:  # receivers that are sources weigh their pairs with other receivers by 1/2
                rows = self._gather_rows(info, 4)
                ones = info["ones"]
                o += [
                    "    up = 0.0",
                    f"    for r in range({nrecv}):",
                    "        i = r" if info["recv"] is None else f"        i = {info['recv']}[r]",
                    f"        col = {info['col']}[r]",
                    f"        w = {info['wsrc']} if {info['insrc']}[r] != 0 else {ones}",
                ]
                xis = [f"x[{c}, i]" if c < d else "0.0" for c in range(3)]
                pargs = f"{', '.join(xis)}, {', '.join(rows)}, {info['ss']}, w"
                pp, eps2, ns = info["prow"], info["eps2"], info["nsrc"]
                o += [
                    "        if col < 0:",
                    f"            ph = {pp}({pargs}, 0, {ns}, {eps2})",
                    "        else:",
                    f"            ph = {pp}({pargs}, 0, col, {eps2}) + {pp}({pargs}, col + 1, {ns}, {eps2})",
                    f"        up += {info['s']}[i] * ph",
                    f"    pot -= {info['c']} * up",
                ]
        o.append("    return kin, pot")

    def _gather_rows(self, info: dict[str, Any], indent: int) -> list[str]:
        d = self.plan.d
        L = self.plan.lines
        pad = " " * indent
        if info["src"] is None:
            return [f"x[{c}]" if c < d else L["zrow"] for c in range(3)]
        sx = info["sx"]
        self.out.append(f"{pad}for jj in range({info['nsrc']}):")
        self.out.append(f"{pad}    js = {info['src']}[jj]")
        for c in range(d):
            self.out.append(f"{pad}    {sx}[{c}, jj] = x[{c}, js]")
        return [f"{sx}[{c}]" for c in range(3)]

    def rk_fused(self) -> None:
        """rk_fused(y, out, h, h_last, k0, k1, n_steps, m, inv_m, prm, comp): explicit RK steps
        of a point-law scene, one particle's whole step in registers."""
        plan = self.plan
        d = plan.d
        o = self.out
        L = plan.lines
        a = [[float(x) for x in row] for row in self.tableau.a]
        bw = [float(x) for x in self.tableau.b]
        s = len(bw)
        power = any(diss for _, _, _, diss, _, _ in self._point_calls)
        deco = "@pkernel" if self.compensated else "@pkernel_fm"
        o += [
            "",
            deco,
            "def rk_fused(y, out, h, h_last, k0, k1, n_steps, m, inv_m, prm, comp, et):"
            "  # pragma: no cover - compiled",
            '    """Steps k0 .. k1-1; returns (steps taken, failed, work, changed)."""',
            "    n = y.shape[2]",
            "    nblk = (n + BLOCK - 1) // BLOCK",
            "    done = 0",
            "    work = 0.0",
            "    changed = False",
            "    track = et[0] != 0.0",
        ]
        self.unpack(4)
        o += ["    for k in range(k0, k1):", "        hk = h_last if k == n_steps - 1 else h"]
        o += [
            f"        c{i}_{j} = hk * {a[i][j]!r}"
            for i in range(s)
            for j in range(i)
            if a[i][j] != 0
        ]
        o += [f"        w{j} = hk * {bw[j]!r}" for j in range(s) if bw[j] != 0]
        mark = len(o)
        o += [
            "        for b in prange(nblk):",
            "            lo = b * BLOCK",
            "            hi = min(n, lo + BLOCK)",
            "            bp = 0.0",
            "            z = 0.0",
            "            cnt = 0",
            "            ek = 0.0",
            "            ep = 0.0",
            "            for p in range(lo, hi):",
        ]
        p3 = " " * 16
        for c in range(d):
            o.append(f"{p3}x{c} = y[0, {c}, p]")
            o.append(f"{p3}v{c} = y[1, {c}, p]")
        o.append(f"{p3}mp = m[p]")
        o.append(f"{p3}im = inv_m[p]")
        for i in range(s):
            for c in range(d):
                xs = f"x{c}" + "".join(f" + c{i}_{j} * KX{j}_{c}" for j in range(i) if a[i][j] != 0)
                vs = f"v{c}" + "".join(f" + c{i}_{j} * KV{j}_{c}" for j in range(i) if a[i][j] != 0)
                o.append(f"{p3}X{c} = {xs}")
                o.append(f"{p3}KX{i}_{c} = {vs}")
            self.point_forces(_vec("X", d), _vec(f"KX{i}_", d), 16, power)
            for c in range(d):
                o.append(f"{p3}KV{i}_{c} = f{c} * im")
            if power:
                o.append(f"{p3}P{i} = pw")
        for c in range(d):
            for part, K, yv in ((0, "KX", "x"), (1, "KV", "v")):
                terms = [f"w{j} * {K}{j}_{c}" for j in range(s) if bw[j] != 0]
                o.append(f"{p3}dl = {' + '.join(terms) if terms else '0.0'}")
                if self.compensated:
                    o += [
                        f"{p3}yk = dl + comp[{part}, {c}, p]",
                        f"{p3}tt = {yv}{c} + yk",
                        f"{p3}comp[{part}, {c}, p] = ({yv}{c} - tt) + yk",
                        f"{p3}n{yv}{c} = tt",
                    ]
                else:
                    o.append(f"{p3}n{yv}{c} = {yv}{c} + dl")
                o.append(f"{p3}out[{part}, {c}, p] = n{yv}{c}")
        o.append(f"{p3}z += " + " + ".join(f"n{q}{c} * 0.0" for q in "xv" for c in range(d)))
        if power:
            terms = [f"{bw[j]!r} * P{j}" for j in range(s) if bw[j] != 0]
            o.append(f"{p3}bp += {' + '.join(terms)}")
        o.append(f"{p3}if track:")
        self.energy_terms(_vec("nx", d), _vec("nv", d), 20, "+")
        if self._post_calls:
            self.candidates(_vec("x", d), _vec("nx", d), 16)
            o.append(f"{p3}{L['flags']}[p] = flag")
            o.append(f"{p3}cnt += flag")
        self.localize(mark)
        o += [
            f"            {L['wpw']}[b] = bp",
            f"            {L['wcnt']}[b] = cnt",
        ]
        if self._post_calls:
            o.append("            if cnt != 0:")
            self.respond_block("y", "out", 16, energy=True)
            o += [
                "                z = 0.0",
                "                for p in range(lo, hi):",
            ]
            for c in range(d):
                o.append(f"                    z += out[0, {c}, p] * 0.0 + out[1, {c}, p] * 0.0")
        o += [
            f"            {L['wz']}[b] = z",
            f"            {L['wek']}[b] = ek",
            f"            {L['wep']}[b] = ep",
        ]
        o += [
            "        bad = False",
            "        q = 0.0",
            "        ke = 0.0",
            "        pe = 0.0",
            "        for b in range(nblk):",
            f"            if not ({L['wz']}[b] == 0.0):",
            "                bad = True",
            f"            q += {L['wpw']}[b]",
            f"            ke += {L['wek']}[b]",
            f"            pe += {L['wep']}[b]",
        ]
        if self._post_calls:
            o.append("        moved = False")
            self.post_totals(8)
            o.append("        if moved:")
            o.append("            changed = True")
        o += [
            "        if bad:",
            "            return done, True, work, changed",
            "        work -= hk * q",
            "        if track:",
            "            note_energy(et, ke, pe, et[7] + work + post_dissipated(prm))",
            "        y, out = out, y",
            "        done += 1",
            "    return done, False, work, changed",
        ]


def _serial_without_prange(text: str) -> str:
    """``@pkernel`` / ``@pkernel_fm`` become ``@kernel`` / ``@kernel_fm`` on the functions whose
    body has no ``prange`` (for this combination of effects): numba's parallel pipeline only
    costs compile time there and warns that it found nothing to run in parallel."""
    lines = text.split("\n")
    for i, line in enumerate(lines):
        if line not in ("@pkernel", "@pkernel_fm"):
            continue
        j = i + 2  # past the def line: the body runs to the next unindented line
        while j < len(lines) and (not lines[j] or lines[j][0] in " #)"):
            if "prange(" in lines[j]:
                break
            j += 1
        else:
            lines[i] = "@" + line[2:]
    return "\n".join(lines)


_FILES: dict[str, tuple[tuple[int, int], bytes]] = {}


def _file_bytes(path: str) -> bytes:
    """The bytes of a source file, read again only when its size or mtime changed (creating a
    stepper hashes every source its kernels are built from)."""
    st = os.stat(path)
    stamp = (st.st_mtime_ns, st.st_size)
    hit = _FILES.get(path)
    if hit is None or hit[0] != stamp:
        hit = (stamp, Path(path).read_bytes())
        _FILES[path] = hit
    return hit[1]


def _template() -> str:
    text = _file_bytes(str(Path(__file__).with_name("loops.py"))).decode()
    marker = "# TEMPLATE: everything below is copied into the generated modules."
    return text.split(marker, 1)[1]


def module_source(plan: Plan, parallel: bool, compensated: bool, tableau: Any) -> str:
    """The generated module's text (fills ``plan.prm``: call once per plan)."""
    plan.prm.clear()
    plan.bindings.clear()
    plan.functions.clear()
    return _Writer(plan, parallel, compensated, tableau).module()


# -- cache and loading ------------------------------------------------------------------------
_LOADED: dict[str, types.ModuleType] = {}
_TEMP: list[Path] = []


def cache_dir() -> Path:
    """The folder for generated kernels: fast/cache.py's when present, else
    ``$PARTICLESIM_CACHE_DIR`` or ``~/.cache/particlesim``; a temporary folder for this process
    when that cannot be written."""
    try:
        from particlesim.fast.cache import cache_dir as shared_dir

        folder = Path(shared_dir())
    except (ImportError, AttributeError):
        env = os.environ.get("PARTICLESIM_CACHE_DIR")
        folder = Path(env) if env else Path.home() / ".cache" / "particlesim"
    folder = folder / "kernels"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        return folder
    except OSError:
        if not _TEMP:
            _TEMP.append(Path(tempfile.mkdtemp(prefix="particlesim-kernels-")))
        return _TEMP[0]


def source_key(text: str, functions: list[Callable[..., Any]]) -> str:
    """SHA-256 of the module text, this generator, the loop templates, the step-size
    controller and every law source."""
    h = hashlib.sha256()
    h.update(VERSION.encode())
    h.update(text.encode())
    here = Path(__file__)
    control = str(Path(importlib.import_module(CONTROL).__file__ or ""))
    for path in [str(here), str(here.with_name("loops.py")), control, *law_sources(functions)]:
        h.update(path.encode())
        h.update(_file_bytes(path))
    return h.hexdigest()[:20]


def load(text: str, key: str) -> types.ModuleType:
    """Import the generated module ``text`` stored under ``key`` (writing it if needed)."""
    if key in _LOADED:
        return _LOADED[key]
    folder = cache_dir()
    path = folder / f"k_{key}.py"
    if not path.exists() or path.read_text() != text:
        with tempfile.NamedTemporaryFile("w", dir=folder, suffix=".tmp", delete=False) as f:
            f.write(text)
        os.replace(f.name, path)  # atomic: a concurrent run never reads half a file
    name = f"particlesim_kernels_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:  # pragma: no cover
        raise Unsupported(f"cannot load the generated kernels from {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's cache finds the module by name when it reloads
    spec.loader.exec_module(module)
    _LOADED[key] = module
    return module
