"""Off-screen plots of a convergence sweep, drawn from its results (convergence.json), never
from the engine.

* ``error_per_second.png``: log-log error per simulated second against h, one line per solver
  (fitted points filled, points outside the asymptotic range hollow), dashed slopes h^1 ... h^4,
  the fitted order in the legend;
* ``work_precision.png``: error against the CPU time of the stepping and against derivative
  evaluations ("down and left is better"); CPU time, not wall time, because on a shared
  machine a run longer than a scheduler time slice also counts the time other processes held
  the core (a wall-time cliff that has nothing to do with accuracy); wall time when a line ran
  on several threads (CPU time adds up the threads' time, so it would overstate the cost of a
  threaded run); the axis label says which; the legend names the engine and threads of each
  line (every row of a line ran on the same one);
* ``error_over_time.png``: error against simulated time at one step size per solver.

Each solver variant (``rk4``, ``rk4:compensated=true``) is one line labelled by its ``solver``
label; the variants of one registry solver share a colour and differ in line style and marker.

Each function returns the series it drew (``label``, ``x``, ``y``, and ``solver`` with
``options``, or ``slope``)
so that tests can check the plotted data rather than pixels.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

Series = dict[str, Any]
SUPERSCRIPT = {1: "¹", 2: "²", 3: "³", 4: "⁴"}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    tmp = path.with_name(path.stem + ".partial" + path.suffix)
    fig.savefig(tmp)
    os.replace(tmp, path)


def _measured(data: dict[str, Any]) -> list[dict[str, Any]]:
    return [s for s in data["solvers"] if s["rows"]]


def _finite(xs: list[Any], ys: list[Any]) -> tuple[list[float], list[float], list[int]]:
    keep = [
        i
        for i, (x, y) in enumerate(zip(xs, ys, strict=True))
        if x is not None and y is not None and x > 0 and y > 0 and math.isfinite(y)
    ]
    return [float(xs[i]) for i in keep], [float(ys[i]) for i in keep], keep


def _styles(data: dict[str, Any]) -> dict[str, tuple[str, str, str]]:
    """label -> (colour, line style, marker): one colour per registry solver, so the variants of
    one solver (``rk4``, ``rk4:compensated=true``) share it and differ in line and marker."""
    colours: dict[str, str] = {}
    seen: dict[str, int] = {}
    out = {}
    for s in _measured(data):
        name = s.get("name") or s["solver"]
        colour = colours.setdefault(name, f"C{len(colours) % 10}")
        k = seen.get(name, 0)
        seen[name] = k + 1
        out[s["solver"]] = (colour, ("-", "--", ":", "-.")[k % 4], "osD^"[k % 4])
    return out


def _engine(s: dict[str, Any]) -> str:
    """``compiled, 2 threads`` / ``numpy``: the implementation every row of ``s`` ran on."""
    engine = s.get("engine") or ""
    if engine == "compiled":
        threads = int(s.get("threads") or 1)
        return f"compiled, {threads} thread{'s' if threads != 1 else ''}"
    return engine


def _label(s: dict[str, Any]) -> str:
    obs = s.get("observed_order")
    fitted = f"{obs:.2f}" if obs is not None else "n/a"
    engine = _engine(s)
    return f"{s['solver']} (order {s['order']}, fitted {fitted}{'; ' + engine if engine else ''})"


def _title(data: dict[str, Any]) -> str:
    ref = data["reference"]
    kind = "analytic" if ref.get("analytic") else "numerical"
    return f"{data['scene']} — {kind} reference ({ref['type']})"


def plot_error_per_second(data: dict[str, Any], path: Path) -> list[Series]:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 5.4), dpi=110)
    drawn: list[Series] = []
    all_h: list[float] = []
    all_e: list[float] = []
    styles = _styles(data)
    for s in _measured(data):
        rows = s["rows"]
        h, e, keep = _finite([r["h"] for r in rows], [r["error_per_second"] for r in rows])
        if not h:
            continue
        color, ls, mk = styles[s["solver"]]
        label = _label(s)
        ax.loglog(h, e, ls, color=color, lw=1.2, label=label)
        fit = [i for i, j in enumerate(keep) if rows[j]["role"] == "asymptotic"]
        other = [i for i in range(len(h)) if i not in fit]
        ax.loglog([h[i] for i in fit], [e[i] for i in fit], mk, color=color, ms=5)
        ax.loglog([h[i] for i in other], [e[i] for i in other], mk, mfc="none", color=color, ms=5)
        drawn.append(
            {"solver": s["solver"], "options": s.get("options", {}), "label": label, "x": h, "y": e}
        )
        all_h += h
        all_e += e
    if all_h:
        # guides fan out from the bottom-left corner of the data (clipped to the axes)
        h_hi, h_lo = max(all_h), min(all_h)
        low = min(all_e)
        for p in (1, 2, 3, 4):
            xs = [h_lo, h_hi]
            ys = [low, low * (h_hi / h_lo) ** p]
            ax.loglog(xs, ys, "--", color="0.6", lw=0.8)
            drawn.append({"slope": p, "label": f"h{SUPERSCRIPT[p]}", "x": xs, "y": ys})
        ax.set_xlim(h_lo / 1.3, h_hi * 1.3)
        ax.set_ylim(low / 10, max(all_e) * 10)
        for g in drawn[-4:]:
            # label each guide where it leaves the plot or at its right end
            x_end = min(h_hi, h_lo * (max(all_e) * 10 / low) ** (1 / g["slope"]) / 1.5)
            y_end = low * (x_end / h_lo) ** g["slope"]
            ax.annotate(g["label"], (x_end, y_end), fontsize=9, color="0.35")
    ax.set_xlabel("step size h [s] (adaptive solvers: mean step)")
    ax.set_ylabel("global position error per simulated second [m/s]")
    ax.set_title(
        f"{_title(data)}\nfilled: fitted (asymptotic) points; hollow: excluded", fontsize=9
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return drawn


def plot_work_precision(data: dict[str, Any], path: Path) -> list[Series]:
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11.0, 4.8), dpi=110, sharey=True)
    drawn: list[Series] = []
    styles = _styles(data)
    measured = _measured(data)
    # CPU time where every row has it and ran on one thread (CPU time sums over threads, so on
    # several it would overstate the cost; results written before it was recorded: wall time)
    time_key = (
        "cpu_time_s"
        if all(
            r.get("cpu_time_s") is not None and int(s.get("threads") or 1) == 1
            for s in measured
            for r in s["rows"]
        )
        else "wall_time_s"
    )
    for s in measured:
        rows = s["rows"]
        color, ls, mk = styles[s["solver"]]
        label = _label(s)
        for ax, key in ((ax1, time_key), (ax2, "force_evaluations")):
            x, y, _ = _finite([r[key] for r in rows], [r["error"] for r in rows])
            if not x:
                continue
            ax.loglog(x, y, mk + ls, color=color, ms=4, lw=1.2, label=label)
            drawn.append(
                {
                    "solver": s["solver"],
                    "options": s.get("options", {}),
                    "label": label,
                    "axis": key,
                    "x": x,
                    "y": y,
                }
            )
    ax1.set_xlabel(
        "CPU time of the stepping [s] (median of repeats)"
        if time_key == "cpu_time_s"
        else "wall time [s] (median of repeats)"
    )
    ax2.set_xlabel("derivative evaluations")
    ax1.set_ylabel("global position error [m]")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3, which="both")
    ax1.legend(fontsize=7, loc="best")
    fig.suptitle(f"{_title(data)}: work–precision (down and left is better)", fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return drawn


def plot_error_over_time(data: dict[str, Any], path: Path) -> list[Series]:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.8), dpi=110)
    drawn: list[Series] = []
    styles = _styles(data)
    for s in _measured(data):
        series = s.get("error_over_time")
        if not series:
            continue
        t, e, _ = _finite(
            [ti if ti > 0 else None for ti in series["t"]], series["error"]
        )  # t = 0 has no error
        if not t:
            continue
        label = f"{s['solver']}, h = {series['h']:.3g} s"
        color, ls, _ = styles[s["solver"]]
        ax.semilogy(t, e, ls, color=color, lw=1.2, label=label)
        drawn.append(
            {"solver": s["solver"], "options": s.get("options", {}), "label": label, "x": t, "y": e}
        )
    ax.set_xlabel("simulated time t [s]")
    ax.set_ylabel("position error [m]")
    ax.set_title(f"{_title(data)}: how the error accumulates", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    if drawn:
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return drawn


PLOTS = {
    "error_per_second.png": plot_error_per_second,
    "work_precision.png": plot_work_precision,
    "error_over_time.png": plot_error_over_time,
}


def plot_convergence(data: dict[str, Any], out_dir: Path) -> dict[Path, list[Series]]:
    """Draw every plot into ``out_dir``; returns {path: the series drawn}."""
    return {out_dir / name: fn(data, out_dir / name) for name, fn in PLOTS.items()}
