"""The compiled post-step pass: every collider of a scene, generated once per combination.

A scene's colliders (``System.post_step``) each give their compiled form,
:meth:`particlesim.colliders.base.Collider.law` (a :class:`particlesim.laws.PostLaw`: the
shape's ``candidate`` and ``respond``, plain Python, and their parameters). This module writes
the source of the pass that applies them all, in ``System.post_step`` order, per particle:

* ``post_flag(a0, a1, a2, b0, b1, b2, p, args) -> bool``: cheap, branch-free: does any collider
  see particle p's step (start a, end b positions) as a candidate (end behind, or a segment
  through an obstacle)? Meant for the vectorized pass of a fused step kernel.
* ``post_fix(y0, y1, p, h, m, hits, diss, args)``: for a particle ``post_flag`` chose, every
  collider in order, each testing its candidate on the end state as the colliders before it
  left it (exactly what the numpy reference does collider after collider), then ``respond``;
  corrects ``y1[:, :, p]`` in place and adds each collider's impacts and dissipated energy
  into ``hits[k]`` / ``diss[k]``.
* ``post_apply(y0, y1, h, m, hits, diss, args) -> bool``: the whole pass over all particles
  (True when any particle was a candidate: the stepper must then drop what it cached about
  y1, the PostStep contract of :mod:`particlesim.system`).

``y0``, ``y1`` are the step's start and end states (2, d, n), ``m`` the masses (n,), ``args``
the tuple :attr:`PostProgram.args` (each collider's parameters, arrays full length n read at
the particle, and a uint8 mask (n,) for a collider with ``particles:``). The text is
:attr:`PostProgram.source`, for a generated step kernel to include; :func:`post_kernel` writes
it into a module of its own (cached under a hash of its text and of every source file the laws
come from, compiled with ``cache=True``) for steppers that run the pass after their own step.

Nothing here imports numba at module level: the generated module does.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
import types
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from particlesim.laws import PostLaw
from particlesim.state import FloatArray

_LOADED: dict[str, Any] = {}


class NoLaw(Exception):
    """A post-step effect without a compiled form (the numpy engine must run the scene)."""


# -- compiled twins: a law and every particlesim function it reaches, compiled -----------------
def _reached(fn: types.FunctionType, seen: dict[types.FunctionType, None]) -> None:
    """Every particlesim-defined plain function ``fn`` names as a global, transitively."""
    if fn in seen:
        return
    seen[fn] = None
    for name in fn.__code__.co_names:
        obj = fn.__globals__.get(name)
        if isinstance(obj, types.FunctionType) and obj.__module__.startswith("particlesim."):
            _reached(obj, seen)


def compiled_twin(fn: Callable[..., Any], memo: dict[Any, Any] | None = None) -> Any:
    """``numba.njit`` of ``fn`` with the particlesim functions it names
    (called or passed on) rebound to their own compiled twins: the law's code, compiled as
    written; the Python original is untouched (still the debugging path)."""
    from numba import njit

    memo = {} if memo is None else memo
    if fn in memo:
        return memo[fn]
    assert isinstance(fn, types.FunctionType)
    glb = dict(fn.__globals__)
    twin = types.FunctionType(fn.__code__, glb, fn.__name__, fn.__defaults__, fn.__closure__)
    compiled = njit(error_model="numpy")(twin)
    memo[fn] = compiled
    for name in fn.__code__.co_names:
        obj = glb.get(name)
        if isinstance(obj, types.FunctionType) and obj.__module__.startswith("particlesim."):
            glb[name] = compiled_twin(obj, memo)
    return compiled


def source_files(laws: Sequence[PostLaw]) -> list[Path]:
    """The files of every function the laws reach (their text goes into the cache key)."""
    seen: dict[types.FunctionType, None] = {}
    for law in laws:
        for fn in (law.candidate, law.respond):
            assert isinstance(fn, types.FunctionType)
            _reached(fn, seen)
    files = {Path(inspect.getsourcefile(fn) or "") for fn in seen}
    return sorted(files)


# -- the program: what the generated pass reads ------------------------------------------------
@dataclass
class PostProgram:
    """The post-step pass of one scene: source text, its arguments, and whose tallies.

    ``laws`` (K,) in System.post_step order; ``args`` the tuple the generated functions take;
    ``source`` the text of ``post_flag``, ``post_fix`` and ``post_apply`` (with the imports of
    the laws and their compiled twins, names prefixed ``_post``), for dimension ``d``.
    """

    laws: list[PostLaw]
    d: int
    args: tuple[Any, ...]
    source: str

    @property
    def count(self) -> int:
        return len(self.laws)


def _param_kinds(law: PostLaw, n: int) -> list[bool]:
    """Per parameter: True for an (n,) array read at the particle, False for a float."""
    kinds = []
    for value in law.params:
        if isinstance(value, np.ndarray):
            if value.shape != (n,):
                raise ValueError(f"a law's array parameter must have shape ({n},)")
            kinds.append(True)
        else:
            kinds.append(False)
    return kinds


def post_program(laws: Sequence[PostLaw], d: int, n: int) -> PostProgram:
    """The pass for ``laws`` (in order) in a d-dimensional scene of n particles."""
    laws = list(laws)
    args: list[Any] = []
    names: list[list[str]] = []  # per law: the expressions of its parameters at particle p
    masks: list[str | None] = []
    imports: list[str] = []
    for k, law in enumerate(laws):
        exprs = []
        for i, (value, is_array) in enumerate(zip(law.params, _param_kinds(law, n), strict=True)):
            name = f"c{k}_{i}"
            args.append(np.ascontiguousarray(value, np.float64) if is_array else float(value))
            exprs.append(f"{name}[p]" if is_array else name)
        if law.particles is not None:
            mask = np.zeros(n, dtype=np.uint8)
            mask[np.asarray(law.particles, dtype=np.int64)] = 1
            args.append(mask)
            masks.append(f"c{k}_mask")
        else:
            masks.append(None)
        names.append(exprs)
        for role, fn in (("cand", law.candidate), ("resp", law.respond)):
            imports.append(f"from {fn.__module__} import {fn.__name__} as _post_{role}{k}_py")
    # the order of ``args``: each law's parameters then its mask, law after law
    order: list[str] = []
    for k, law in enumerate(laws):
        order += [f"c{k}_{i}" for i in range(len(law.params))]
        if masks[k] is not None:
            order.append(f"c{k}_mask")
    unpack = f"    {', '.join(order)}{',' if len(order) == 1 else ''} = args"

    def load(var: str, arr: str, part: int) -> list[str]:
        """var0..var2 = arr[part, c, p], 0.0 for the components a d < 3 scene lacks."""
        return [
            f"    {var}{c} = " + (f"{arr}[{part}, {c}, p]" if c < d else "0.0") for c in range(3)
        ]

    o = ["# generated by particlesim.fast.colliders from the colliders' laws: do not edit"]
    o += imports
    o += ["_post_memo = {}"]
    for k in range(len(laws)):
        o += [
            f"_post_cand{k} = compiled_twin(_post_cand{k}_py, _post_memo)",
            f"_post_resp{k} = compiled_twin(_post_resp{k}_py, _post_memo)",
        ]
    o += ["", ""]
    # post_flag: branch-free OR of every collider's candidate
    o += [
        '@njit(inline="always", error_model="numpy")',
        "def post_flag(a0, a1, a2, b0, b1, b2, p, args):",
        unpack,
        "    flag = False",
    ]
    for k in range(len(laws)):
        call = f"_post_cand{k}(a0, a1, a2, b0, b1, b2{''.join(', ' + e for e in names[k])})"
        if masks[k] is not None:
            call = f"(({masks[k]}[p] != 0) & {call})"
        o += [f"    flag = flag | {call}"]
    o += ["    return flag", "", ""]
    # post_fix: the colliders in order on one particle
    o += [
        '@njit(inline="always", error_model="numpy")',
        "def post_fix(y0, y1, p, h, m, hits, diss, args):",
        unpack,
        "    mp = m[p]",
    ]
    o += load("a", "y0", 0) + load("u", "y0", 1) + load("b", "y1", 0) + load("w", "y1", 1)
    for k in range(len(laws)):
        extra = "".join(", " + e for e in names[k])
        test = f"_post_cand{k}(a0, a1, a2, b0, b1, b2{extra})"
        if masks[k] is not None:
            test = f"{masks[k]}[p] != 0 and {test}"
        o += [
            f"    if {test}:",
            f"        b0, b1, b2, w0, w1, w2, hit, de = _post_resp{k}(",
            f"            a0, a1, a2, u0, u1, u2, b0, b1, b2, w0, w1, w2, h, mp{extra}",
            "        )",
            f"        hits[{k}] += hit",
            f"        diss[{k}] += de",
        ]
    for c in range(d):
        o += [f"    y1[0, {c}, p] = b{c}", f"    y1[1, {c}, p] = w{c}"]
    o += ["", ""]
    # post_apply: the whole pass
    o += [
        '@njit(cache=True, error_model="numpy")',
        "def post_apply(y0, y1, h, m, hits, diss, args):",
        '    """Every collider on every particle; True when any particle was a candidate."""',
        "    changed = False",
        "    for p in range(y1.shape[2]):",
    ]
    o += ["    " + line for line in load("a", "y0", 0) + load("b", "y1", 0)]
    o += [
        "        if post_flag(a0, a1, a2, b0, b1, b2, p, args):",
        "            changed = True",
        "            post_fix(y0, y1, p, h, m, hits, diss, args)",
        "    return changed",
        "",
    ]
    return PostProgram(laws, d, tuple(args), "\n".join(o))


def module_text(program: PostProgram) -> str:
    """The program's source as a module of its own."""
    head = [
        "import numpy as np",
        "from numba import njit",
        "from particlesim.fast.colliders import compiled_twin",
        "",
    ]
    return "\n".join(head) + program.source


def cache_dir() -> Path:
    env = os.environ.get("PARTICLESIM_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "particlesim"


def post_kernel(program: PostProgram) -> Callable[..., bool]:
    """The compiled ``post_apply`` of ``program``, from a module written to the cache folder
    under a hash of its text and of the text of every file its laws come from (so editing a
    collider, or a helper it calls, never loads a stale kernel); a folder that cannot be
    written is replaced by a temporary one for this process."""
    text = module_text(program)
    digest = hashlib.sha256(text.encode())
    here = Path(__file__)
    for path in [here, *source_files(program.laws)]:
        digest.update(path.read_bytes())
    key = digest.hexdigest()[:20]
    if key in _LOADED:
        fn: Callable[..., bool] = _LOADED[key]
        return fn
    path = _write(f"post_{key}.py", text)
    name = f"particlesim_generated_post_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's cache finds the module by name when it reloads
    spec.loader.exec_module(module)
    _LOADED[key] = module.post_apply
    return module.post_apply


_TEMP: list[Path] = []


def _write(filename: str, text: str) -> Path:
    """Write ``text`` atomically to the cache folder (or a temporary one) and return its path."""
    for folder in [cache_dir(), *_TEMP]:
        path = folder / filename
        try:
            if path.exists() and path.read_text() == text:
                return path
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile("w", dir=folder, suffix=".tmp", delete=False) as f:
                f.write(text)
            os.replace(f.name, path)  # atomic: a concurrent run never reads half a file
            return path
        except OSError:
            continue
    _TEMP.append(Path(tempfile.mkdtemp(prefix="particlesim-")))
    return _write(filename, text)


class CompiledPostStep:
    """The post-step effects of a system as one compiled pass, with the numpy effects' tallies.

    ``apply(y_old, y_new, h) -> bool`` keeps the PostStep contract of :mod:`particlesim.system`
    for all of ``System.post_step`` at once: it corrects ``y_new`` in place, adds each
    collider's impacts and dissipated energy to that collider's ``collisions`` / ``dissipated``,
    and returns True when any particle was a candidate.
    """

    def __init__(self, effects: Sequence[Any], m: FloatArray, d: int):
        laws = []
        for effect in effects:
            law = getattr(effect, "law", None)
            compiled = law() if law is not None else None
            if compiled is None:
                raise NoLaw(f"the post-step effect {type(effect).__name__} has no compiled law")
            laws.append(compiled)
        self.effects = list(effects)
        self.m = np.ascontiguousarray(m, dtype=np.float64)
        self.program = post_program(laws, d, len(self.m))
        self.kernel = post_kernel(self.program)
        self.hits = np.zeros(len(laws), dtype=np.int64)
        self.diss = np.zeros(len(laws))

    def apply(self, y_old: FloatArray, y_new: FloatArray, h: float) -> bool:
        self.hits[:] = 0
        self.diss[:] = 0.0
        changed = bool(
            self.kernel(y_old, y_new, float(h), self.m, self.hits, self.diss, self.program.args)
        )
        if changed:
            self.tally(self.hits, self.diss)
        return changed

    def tally(self, hits: np.ndarray, diss: np.ndarray) -> None:
        """Add per-collider impacts (K,) and dissipated energies (K,) to the colliders."""
        for effect, k, e in zip(self.effects, hits, diss, strict=True):
            effect.collisions += int(k)
            effect.dissipated += float(e)
