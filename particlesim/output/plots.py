"""Off-screen plots of a finished run, drawn from its trajectory file (never from the engine)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

MAX_PATHS = 200


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trajectory(data: dict[str, Any], path: Path, title: str) -> Path:
    """Particle paths, x–y (3-D runs projected to x–y; 1-D runs as x against t)."""
    plt = _pyplot()
    pos = data["position"]  # (frames, n, d)
    t = data["time"]
    frames, n, d = pos.shape
    fig, ax = plt.subplots(figsize=(6.4, 5.2), dpi=110)
    shown = np.linspace(0, n - 1, min(n, MAX_PATHS)).astype(int)
    if d == 1:
        for i in shown:
            ax.plot(t, pos[:, i, 0], lw=1)
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("position x [m]")
    else:
        for i in shown:
            ax.plot(pos[:, i, 0], pos[:, i, 1], lw=0.8 if n > 20 else 1.3)
        ax.scatter(
            pos[-1, shown, 0], pos[-1, shown, 1], s=8, c="k", zorder=3, label="final position"
        )
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="best", fontsize=8)
    note = f" ({len(shown)} of {n} particles)" if len(shown) < n else ""
    proj = " — projected to x–y" if d == 3 else ""
    ax.set_title(f"{title}: trajectories{proj}{note}", fontsize=10)
    ax.grid(alpha=0.3)
    # fixed margins, not tight_layout: measuring every label's extent was most of the plot's
    # time (0.17 s a figure), and a tiny run's end to end is mostly its plots
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.1, top=0.93)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_energy(data: dict[str, Any], path: Path, title: str) -> Path:
    """Kinetic, potential and total energy, and the relative energy error, against time."""
    plt = _pyplot()
    t = data["time"]
    ke, pe, e = data["kinetic_energy"], data["potential_energy"], data["total_energy"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.4, 6.0), dpi=110, sharex=True)
    ax1.plot(t, ke, label="kinetic")
    ax1.plot(t, pe, label="potential")
    ax1.plot(t, e, label="total", color="k", lw=1.6)
    if "dissipated_energy" in data:
        ax1.plot(t, e + data["dissipated_energy"], label="total + dissipated", ls="--", color="C3")
    ax1.set_ylabel("energy [J]")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)
    ax1.set_title(f"{title}: energy", fontsize=10)
    from particlesim.energy import relative_energy_error

    magnitude = float(np.max(np.abs(ke) + np.abs(pe)))

    def rel_error(values: np.ndarray) -> np.ndarray:
        return np.asarray(relative_energy_error(np.abs(values - e[0]), float(e[0]), magnitude))

    series = [("|E − E₀| / |E₀| (mechanical)", rel_error(e), "C3", "-")]
    if "dissipated_energy" in data:
        # With dissipation, E itself falls by design: the solver's error is the balance error.
        series[0] = (series[0][0], series[0][1], "C7", ":")
        balance = rel_error(e + data["dissipated_energy"])
        series.append(("|E + dissipated − E₀| / |E₀| (balance)", balance, "C3", "-"))
    for label, rel, color, ls in series:
        positive = rel > 0
        if positive.any():
            ax2.semilogy(t[positive], rel[positive], color=color, ls=ls, label=label)
        else:
            ax2.plot(t, rel, color=color, ls=ls, label=label)
    if len(series) > 1:
        ax2.legend(loc="best", fontsize=8)
    ax2.set_xlabel("time t [s]")
    ax2.set_ylabel("relative energy error")
    ax2.grid(alpha=0.3, which="both")
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.08, top=0.95, hspace=0.08)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_run(h5_path: Path, out_dir: Path, title: str) -> list[Path]:
    from particlesim.output.h5md import read_trajectory

    data = read_trajectory(h5_path)
    return [
        plot_trajectory(data, out_dir / "trajectory.png", title),
        plot_energy(data, out_dir / "energy.png", title),
    ]
