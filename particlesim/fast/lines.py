"""The generated module's building blocks: the plan's parameters laid out as slots of the
parameter tuple, and the lines every kernel shares (one particle's point forces, the post-step
candidates and responses, energy terms, contiguous views of a block).

:class:`LineWriter` holds the text being written; :class:`particlesim.fast.writer.ModuleWriter`
writes the kernels from these pieces.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from particlesim.fast.plan import Plan


def _mask(n: int, idx: np.ndarray | None) -> np.ndarray | None:
    if idx is None:
        return None
    mk = np.zeros(n, dtype=np.uint8)
    mk[np.asarray(idx, dtype=np.int64)] = 1
    return mk


SYMMETRIC_MIN_N = 16  # all-pairs laws from this many particles visit each pair once
# the row blocks a symmetric pass may have (numbers that divide evenly among 1, 2, 3, 4, 6 threads)
SYMMETRIC_BLOCKS = (1, 2, 4, 6, 12, 24)
SYMMETRIC_MEMORY = 1 << 26  # bytes at most for the blocks' accumulators (4 sums per particle)


def symmetric_bounds(n: int) -> np.ndarray:
    """Row bounds of the blocks of a symmetric all-pairs pass over n particles: row i visits
    the pairs (i, j > i), and each block gets an equal share of the n (n - 1) / 2 pairs. The
    number of blocks depends on n alone, never on the thread count, so the sums' order, and
    the results' bits, are the same on any number of threads."""
    pairs = n * (n - 1) // 2
    cap = max(1, SYMMETRIC_MEMORY // (32 * max(n, 1)))
    want = min(pairs // 16384, cap)  # blocks of 16k pairs or more: zeroing and summing the
    # accumulators (4 n per block) stays a few per cent of the pairs
    nb = max([b for b in SYMMETRIC_BLOCKS if b <= max(want, 1)])
    i = np.arange(n + 1, dtype=np.int64)
    before = i * (n - 1) - i * (i - 1) // 2  # pairs of rows 0 .. i-1
    cuts = np.searchsorted(before, [k * pairs / nb for k in range(1, nb)])
    return np.unique(np.concatenate(([0], cuts, [n]))).astype(np.int64)


_ROW = re.compile(r"\b([A-Za-z_]\w*)\[((?:\d+, )*)p\]")


def vec(prefix: str, d: int) -> list[str]:
    """Names of a 3-vector's components: real variables below d, the literal 0.0 above."""
    return [f"{prefix}{c}" if c < d else "0.0" for c in range(3)]


class LineWriter:
    """The text of one generated module for one plan, and the lines its kernels share."""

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
            info["sym"] = None
            if src is None and recv is None and law_p.sym_row is not None and n >= SYMMETRIC_MIN_N:
                bounds = symmetric_bounds(n)
                info["sym"] = plan.bind(law_p.sym_row, "PS", inline=True)
                info["bounds"] = plan.slot(bounds)
                info["acc"] = plan.slot(np.zeros((len(bounds) - 1, 4, n)))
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

    def candidates(self, A: list[str], B: list[str], indent: int, only: int | None = None) -> None:
        """Line setting ``flag`` (0/1): some post law (or law ``only``) may act on particle
        p."""
        pad = " " * indent
        terms = []
        for k, (c, _r, mk, args) in enumerate(self._post_calls):
            if only is not None and k != only:
                continue
            call = f"{c}({', '.join(A)}, {', '.join(B)}{''.join(', ' + a for a in args)})"
            terms.append(f"(({mk}[p] != 0) & {call})" if mk is not None else f"({call})")
        self.out.append(f"{pad}flag = {' | '.join(terms) if terms else 'False'}")

    def energy_terms(
        self, X: list[str], V: list[str], indent: int, sign: str, ek: str = "ek", ep: str = "ep"
    ) -> None:
        """Lines adding (sign "+") or removing ("-") particle p's kinetic and point-law
        potential energy to/from the sums ``ek``, ``ep`` (the block's, by default)."""
        d = self.plan.d
        pad = " " * indent
        o = self.out
        o.append(
            f"{pad}{ek} {sign}= 0.5 * mp * ({' + '.join(f'{V[c]} * {V[c]}' for c in range(d))})"
        )
        for _f, mk, args, _diss, u, _x in self._point_calls:
            if u is None:
                continue
            call = f"{u}({', '.join(X)}, mp{''.join(', ' + a for a in args)})"
            if mk is None:
                o.append(f"{pad}{ep} {sign}= {call}")
            else:
                o.append(f"{pad}{ep} {sign}= {call} if {mk}[p] != 0 else 0.0")

    @property
    def books_globally(self) -> bool:
        """The post-step effects' exact books need the whole K + U (forces between
        particles have potentials): :meth:`particlesim.fast.writer.ModuleWriter.post_pass`
        brackets each effect with two energy evaluations. Otherwise, when exact, each
        particle's own K + U before and after its response is exact (point laws only)."""
        potentials = any(u is not None for _f, u, _n, _d in self._array_calls)
        potentials = potentials or any("prow" in info for info in self._pair_calls)
        return self.plan.exact_books and potentials

    def respond_block(
        self, y0: str, y1: str, indent: int, energy: bool = False, only: int | None = None
    ) -> None:
        """Lines answering the flagged particles lo .. hi-1 of block b (scalar, in order);
        ``energy``: keep the block's energy sums ek, ep up to date (when ``track``); ``only``:
        post law ``only`` alone. With exact books (``plan.exact_books``) and point laws alone,
        each response books the particle's K + U before it minus after it."""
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
        A, AV, B, BV = vec("a", d), vec("av", d), vec("b", d), vec("bv", d)
        if energy:
            o.append(f"{p2}if track:")
            self.energy_terms(B, BV, len(p2) + 4, "-")
        local = self.plan.exact_books and not self.books_globally
        for k, (cand, resp, mk, args) in enumerate(self._post_calls):
            if only is not None and k != only:
                continue
            extra = "".join(", " + a for a in args)
            test = f"{cand}({', '.join(A)}, {', '.join(B)}{extra})"
            if mk is not None:
                test = f"{mk}[p] != 0 and {test}"
            o.append(f"{p2}if {test}:")
            if local:  # dd: the particle's K + U before the response minus after it
                o.append(f"{p2}    dd_k = 0.0")
                o.append(f"{p2}    dd_u = 0.0")
                self.energy_terms(B, BV, len(p2) + 4, "+", "dd_k", "dd_u")
            outs = [f"b{c}" if c < d else f"_b{c}" for c in range(3)]
            outs += [f"bv{c}" if c < d else f"_bv{c}" for c in range(3)]
            o.append(
                f"{p2}    {', '.join(outs)}, hh, dd = {resp}({', '.join(A)}, {', '.join(AV)}, "
                f"{', '.join(B)}, {', '.join(BV)}, hk, mp{extra})"
            )
            if local:
                self.energy_terms(B, BV, len(p2) + 4, "-", "dd_k", "dd_u")
                o.append(f"{p2}    dd = dd_k + dd_u")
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
