"""Regular lattices of particles (a chain, a cloth) and the springs that join them.

A scene's ``lattice:`` particle entry (see :class:`particlesim.config.scene.LatticeSpec`) places
``shape = [n0]`` or ``[n0, n1]`` particles on a regular grid; lattice index ``(a, b)`` is particle
``first + a * n1 + b`` (row-major, the last axis fastest). A ``spring`` force with
``topology: {lattice: NAME, links: [...]}`` joins them with the classic mass-spring cloth links
(Provot, "Deformation constraints in a mass-spring model to describe rigid cloth behavior",
Graphics Interface 1995):

* ``structural``: each particle to its next neighbour along every axis (stretch);
* ``shear``: each grid cell's two diagonals (2-D lattices only);
* ``bending``: each particle to its next-but-one neighbour along every axis (resists folding).

This module only does index arithmetic (numpy, no Python loop over particles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LINK_KINDS = ("structural", "shear", "bending")


@dataclass(frozen=True)
class Lattice:
    """A built lattice: its particle indices laid out on the grid, shape ``shape``."""

    name: str
    index: np.ndarray  # (n0,) or (n0, n1) int64: the particle index at each lattice site

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(int(s) for s in self.index.shape)

    def links(self, kind: str) -> np.ndarray:
        """The particle pairs of one link kind, shape (P, 2) int64 (may be empty)."""
        g = self.index if self.index.ndim == 2 else self.index[:, None]
        if kind == "structural":
            parts = [(g[:-1, :], g[1:, :]), (g[:, :-1], g[:, 1:])]
        elif kind == "bending":
            parts = [(g[:-2, :], g[2:, :]), (g[:, :-2], g[:, 2:])]
        elif kind == "shear":
            if self.index.ndim != 2:
                raise ValueError("shear links need a 2-D lattice (shape [n0, n1])")
            parts = [(g[:-1, :-1], g[1:, 1:]), (g[1:, :-1], g[:-1, 1:])]
        else:
            raise ValueError(f"unknown link kind {kind!r} (known: {', '.join(LINK_KINDS)})")
        pairs = [np.stack([a.ravel(), b.ravel()], axis=1) for a, b in parts]
        return np.concatenate(pairs).astype(np.int64).reshape(-1, 2)


def sites(shape: tuple[int, ...]) -> np.ndarray:
    """Lattice coordinates of every site in particle order, shape (count, len(shape)), float."""
    grids = np.meshgrid(*[np.arange(s, dtype=np.float64) for s in shape], indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def positions(shape: tuple[int, ...], origin: np.ndarray, span: np.ndarray) -> np.ndarray:
    """Positions (count, d) of a lattice: ``origin`` (d,) plus ``span[k]`` (d,) times the
    fraction a_k / (n_k - 1) along each axis k (an axis of one particle adds nothing)."""
    frac = sites(shape) / np.maximum(np.asarray(shape, dtype=np.float64) - 1.0, 1.0)
    out: np.ndarray = origin[None, :] + frac @ span
    return out


def flat_index(shape: tuple[int, ...], site: tuple[int, ...]) -> int:
    """Offset within the lattice of lattice index ``site`` (negative entries count from the
    end, as in Python); ValueError when it is outside ``shape``."""
    if len(site) != len(shape):
        raise ValueError(f"expected {len(shape)} lattice indices, got {len(site)}")
    norm = []
    for a, n in zip(site, shape, strict=True):
        if not -n <= a < n:
            raise ValueError(f"lattice index {list(site)} is outside the shape {list(shape)}")
        norm.append(a % n)
    return int(np.ravel_multi_index(tuple(norm), shape))
