"""Drawing one frame: a Matplotlib figure on an Agg canvas, reused for every frame.

The static parts (axes, colliders, title) are drawn once; each frame restores that background and
draws only the moving artists (particles, trails, springs, anchor lines, the time stamp); the
canvas's RGBA buffer is the frame handed to the encoder.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from particlesim.output.animation.geometry import (
    Plane,
    SceneGeometry,
    _half_plane_in_rect,
    _plane_in_box,
)
from particlesim.state import FloatArray

ANCHOR_LINES_MAX = 200  # anchored particles per anchor joined to it by a line
_DPI = 100

BACKGROUND = "#ffffff"
SOLID = "#b9b9b9"  # colliders
SPRING = "#555555"
ANCHOR = "#000000"


def marker_diameters(mass: FloatArray, size_px: tuple[int, int]) -> FloatArray:
    """Marker diameters in pixels, (n,): ∝ m^(1/3), the heaviest one largest.

    The largest diameter is 5 % of the shorter image side for up to 4 particles and shrinks
    like n^(-1/4) beyond (so a crowd does not become a blot), but not below 3 px; no marker is
    drawn smaller than a quarter of the largest or 2 px.
    """
    n = len(mass)
    top = max(3.0, 0.05 * min(size_px) * min(1.0, 4.0 / max(n, 1)) ** 0.25)
    m = np.where(np.isfinite(mass) & (mass > 0), mass, 0.0)
    mmax = float(m.max()) if n and m.max() > 0 else 1.0
    diam = top * np.cbrt(m / mmax)
    return np.maximum(diam, max(2.0, 0.25 * top))


def particle_colors(mass: FloatArray) -> FloatArray:
    """RGBA per particle, (n, 4): Matplotlib's C0..C9 cycle for up to 10 particles; beyond that
    one colour (C0), or viridis by mass when the masses differ."""
    from matplotlib import colormaps
    from matplotlib.colors import to_rgba_array

    n = len(mass)
    if n <= 10:
        return to_rgba_array([f"C{i}" for i in range(n)])
    lo, hi = float(np.min(mass)), float(np.max(mass))
    if hi > lo:
        out: FloatArray = colormaps["viridis"]((mass - lo) / (hi - lo))
        return out
    return np.tile(to_rgba_array(["C0"]), (n, 1))


# -- drawing ----------------------------------------------------------------------------------
@dataclass
class Frame:
    """What ``Renderer.render`` produced: an RGBA image (H, W, 4) of uint8."""

    rgba: np.ndarray


class Renderer:
    """One Matplotlib figure on an Agg canvas, reused for every frame.

    ``lo``/``hi`` are the projected bounds (2,) of the whole run; the axes limits are set once
    (equal scale on both screen axes, except for 1-D runs) and never change.
    """

    def __init__(
        self,
        *,
        size: tuple[int, int],
        P: FloatArray,
        toward_viewer: FloatArray | None,
        lo: FloatArray,
        hi: FloatArray,
        raw_lo: FloatArray,
        raw_hi: FloatArray,
        mass: FloatArray,
        geometry: SceneGeometry,
        view: str,
        title: str,
        trail: int,
        time_digits: int,
    ):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure

        self.width, self.height = size
        self.P = P
        self.toward = toward_viewer
        self.d = P.shape[1]
        self.geometry = geometry
        self.trail = trail
        self.time_digits = time_digits
        self.n = len(mass)
        scale = min(self.width, self.height) / 480.0
        font = float(np.clip(9.0 * scale, 6.5, 18.0))

        fig = Figure(
            figsize=(self.width / _DPI, self.height / _DPI), dpi=_DPI, facecolor=BACKGROUND
        )
        self.fig = fig
        self.canvas = FigureCanvasAgg(fig)
        ticks = view in ("xy", "xz", "yz", "x")
        ax = fig.add_subplot()
        self.ax = ax
        ax.set_facecolor(BACKGROUND)
        ax.set_title(title, fontsize=font)
        ax.tick_params(labelsize=font * 0.9)
        if ticks:
            names = {"xy": ("x", "y"), "xz": ("x", "z"), "yz": ("y", "z"), "x": ("x", "")}[view]
            ax.set_xlabel(f"{names[0]} [m]", fontsize=font)
            if names[1]:
                ax.set_ylabel(f"{names[1]} [m]", fontsize=font)
        else:
            ax.set_xticks([])
            ax.set_yticks([])
        if view == "x":
            ax.set_yticks([])
            ax.axhline(0.0, color="#dddddd", lw=0.8, zorder=0)

        self.diam = marker_diameters(mass, size)
        # the margins fit the labels of these limits, and the limits fit the box the margins
        # leave: settle the two by alternating
        for _ in range(3):
            self._set_limits(lo, hi, float(self.diam.max()))
            fig.tight_layout(pad=0.4)
        self._set_limits(lo, hi, float(self.diam.max()))
        self._draw_colliders(raw_lo, raw_hi)
        if view == "iso":
            self._draw_triad(font)

        lw = float(np.clip(1.2 * scale, 0.6, 3.0))
        self.colors = particle_colors(mass)
        self.trail_lines: Any = LineCollection([], linewidths=lw, zorder=3, capstyle="round")
        self.spring_lines: Any = LineCollection([], colors=SPRING, linewidths=lw, zorder=2)
        self.anchor_lines: Any = LineCollection(
            [], colors=SPRING, linewidths=0.6 * lw, linestyles="dashed", zorder=2
        )
        for coll in (self.trail_lines, self.spring_lines, self.anchor_lines):
            ax.add_collection(coll, autolim=False)
        sizes = (self.diam * 72.0 / _DPI) ** 2  # marker area in points²
        self.sizes = sizes
        self.scatter: Any = ax.scatter(
            np.zeros(self.n),
            np.zeros(self.n),
            s=sizes,
            c=self.colors,
            # two line widths (both 0) keep Matplotlib off its one-marker fast path, which stamps
            # markers at whole pixels: positions stay sub-pixel, slow particles glide
            linewidths=[0.0, 0.0],
            zorder=4,
            snap=False,
        )
        anchor_pts = np.array([P @ a for a, _ in geometry.anchors]).reshape(-1, 2)
        self.anchor_marks = ax.scatter(
            anchor_pts[:, 0], anchor_pts[:, 1], s=(0.03 * min(size) * 72 / _DPI) ** 2,
            marker="+", c=ANCHOR, linewidths=lw, zorder=5,
        )  # fmt: skip
        self.anchor_pts = anchor_pts
        self.stamp = ax.text(
            0.015, 0.985, "", transform=ax.transAxes, ha="left", va="top", zorder=6,
            fontsize=font, family="monospace",
            bbox={"boxstyle": "round,pad=0.25", "fc": "white", "ec": "none", "alpha": 0.8},
        )  # fmt: skip
        self.moving = [  # drawn in this order: particles pass over the time stamp
            self.stamp,
            self.trail_lines,
            self.spring_lines,
            self.anchor_lines,
            self.scatter,
            self.anchor_marks,
        ]
        for a in self.moving:
            a.set_animated(True)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(fig.bbox)
        self._history: list[FloatArray] = []  # projected positions of previous drawn frames

    def _set_limits(self, lo: FloatArray, hi: FloatArray, diam_px: float) -> None:
        ax = self.ax
        bbox = ax.get_window_extent()
        aw, ah = float(bbox.width), float(bbox.height)
        center = (lo + hi) / 2
        span = hi - lo
        if self.d == 1:
            sx = span[0] if span[0] > 0 else max(1.0, abs(center[0]))
            # pad by 5 % and by a marker radius (in data units) on each side
            half = sx / 2 * 1.05 / max(1e-9, 1 - (diam_px + 4) / aw)
            ax.set_xlim(center[0] - half, center[0] + half)
            ax.set_ylim(-1.0 if self.trail else -0.5, 0.25 if self.trail else 0.5)
            return
        scale = max(span[0] / aw, span[1] / ah)  # m per pixel
        if scale <= 0 or not np.isfinite(scale):
            scale = max(1.0, float(np.abs(center).max())) / min(aw, ah)
        scale = scale * 1.05 / max(1e-9, 1 - (diam_px + 4) / min(aw, ah))
        ax.set_xlim(center[0] - scale * aw / 2, center[0] + scale * aw / 2)
        ax.set_ylim(center[1] - scale * ah / 2, center[1] + scale * ah / 2)

    def _draw_colliders(self, raw_lo: FloatArray, raw_hi: FloatArray) -> None:
        from matplotlib.patches import Circle, Polygon

        ax = self.ax
        x0, x1 = ax.get_xlim()
        y0, y1 = ax.get_ylim()
        for c in self.geometry.colliders:
            if isinstance(c, Plane):
                if self.d == 1:
                    p = float(c.point[0])
                    far = (x1 - x0) * 10
                    solid = (p - far, p) if c.normal[0] > 0 else (p, p + far)
                    if c.solid:
                        ax.axvspan(*solid, color=SOLID, alpha=0.6, lw=0, zorder=1)
                    ax.axvline(p, color="#666666", lw=1.2, zorder=1)
                elif self.d == 2:
                    poly = _half_plane_in_rect(c.point, c.normal, (x0, x1, y0, y1))
                    if c.solid and len(poly) >= 3:
                        ax.add_patch(
                            Polygon(poly, closed=True, fc=SOLID, ec="none", alpha=0.6, zorder=1)
                        )
                    t = np.array([-c.normal[1], c.normal[0]])
                    ax.axline(tuple(c.point), tuple(c.point + t), color="#666666", lw=1.2, zorder=1)
                else:
                    pad = 0.05 * np.maximum(raw_hi - raw_lo, 1e-9)
                    poly3 = _plane_in_box(c.point, c.normal, raw_lo - pad, raw_hi + pad)
                    if len(poly3) >= 3:
                        ax.add_patch(
                            Polygon(poly3 @ self.P.T, closed=True, fc=SOLID, ec="#666666",
                                    alpha=0.45, lw=1.0, zorder=1)
                        )  # fmt: skip
            else:
                if self.d == 1:
                    a, b = float(c.center[0] - c.radius), float(c.center[0] + c.radius)
                    if c.inside:
                        far = (x1 - x0) * 10
                        ax.axvspan(a - far, a, color=SOLID, alpha=0.6, lw=0, zorder=1)
                        ax.axvspan(b, b + far, color=SOLID, alpha=0.6, lw=0, zorder=1)
                    else:
                        ax.axvspan(a, b, color=SOLID, alpha=0.6, lw=0, zorder=1)
                    continue
                center = tuple(self.P @ c.center)
                if c.inside:
                    ax.add_patch(
                        Circle(center, c.radius, fc="none", ec="#666666", lw=1.6, zorder=1)
                    )
                else:
                    ax.add_patch(
                        Circle(
                            center, c.radius, fc=SOLID, ec="#666666", alpha=0.6, lw=1.0, zorder=1
                        )
                    )

    def _draw_triad(self, font: float) -> None:
        """Directions of x, y, z in the corner of an isometric view."""
        ax = self.ax
        origin = np.array([0.08, 0.1])
        for k, name in enumerate("xyz"):
            v = self.P[:, k] * 0.06
            ax.annotate(
                "", xy=tuple(origin + v), xytext=tuple(origin), xycoords="axes fraction",
                arrowprops={"arrowstyle": "->", "color": "#444444", "lw": 1.0},
            )  # fmt: skip
            lx, ly = origin + v * 1.45
            ax.text(float(lx), float(ly), name, transform=ax.transAxes, fontsize=font * 0.85,
                    ha="center", va="center", color="#444444")  # fmt: skip

    def data_to_pixel(self, xy: FloatArray) -> FloatArray:
        """Projected data coordinates (k, 2) -> image pixel coordinates (column, row from top)."""
        disp = self.ax.transData.transform(np.asarray(xy, dtype=float).reshape(-1, 2))
        return np.column_stack([disp[:, 0], self.height - disp[:, 1]])

    def pixel_to_data(self, colrow: FloatArray) -> FloatArray:
        """Image pixel coordinates (k, 2) (column, row from top) -> projected data coordinates."""
        cr = np.asarray(colrow, dtype=float).reshape(-1, 2)
        disp = np.column_stack([cr[:, 0], self.height - cr[:, 1]])
        out: FloatArray = self.ax.transData.inverted().transform(disp)
        return out

    def render(self, x: FloatArray, t: float) -> Frame:
        """Draw positions ``x`` (n, d) at time ``t`` [s]; returns the RGBA image."""
        pts = x @ self.P.T  # (n, 2)
        g = self.geometry
        if self.trail > 0:
            hist = self._history
            hist.append(pts)
            if len(hist) > self.trail + 1:
                hist.pop(0)
            if len(hist) >= 2:
                stack = np.stack(hist)  # (k, n, 2), oldest first
                k = len(hist) - 1
                if self.d == 1:  # a 1-D trail flows downward with age: x(t) as a seismogram
                    stack = stack.copy()
                    stack[..., 1] -= (np.arange(k, -1, -1) / self.trail)[:, None] * 0.9
                segs = np.stack([stack[:-1], stack[1:]], axis=2).reshape(-1, 2, 2)  # (k n, 2, 2)
                # segment j (0 oldest) fades in linearly toward the particle
                alpha = np.repeat((np.arange(k) + 1 + (self.trail - k)) / (self.trail + 1), self.n)
                rgba = np.tile(self.colors, (k, 1))
                rgba[:, 3] *= 0.8 * alpha
                self.trail_lines.set_segments(segs)
                self.trail_lines.set_color(rgba)
            else:
                self.trail_lines.set_segments(np.zeros((0, 2, 2)))
        if len(g.pairs):
            self.spring_lines.set_segments(
                np.stack([pts[g.pairs[:, 0]], pts[g.pairs[:, 1]]], axis=1)
            )
        if g.anchors:
            segs_a = [
                np.stack([np.broadcast_to(self.anchor_pts[a], (len(idx[:ANCHOR_LINES_MAX]), 2)),
                          pts[idx[:ANCHOR_LINES_MAX]]], axis=1)
                for a, (_, idx) in enumerate(g.anchors)
            ]  # fmt: skip
            self.anchor_lines.set_segments(np.concatenate(segs_a))
        if self.toward is not None:
            order = np.argsort(x @ self.toward, kind="stable")  # far to near
            self.scatter.set_offsets(pts[order])
            self.scatter.set_sizes(self.sizes[order])
            self.scatter.set_facecolor(self.colors[order])
        else:
            self.scatter.set_offsets(pts)
        self.stamp.set_text(f"t = {t:.{self.time_digits}f} s")
        self.canvas.restore_region(self.background)
        for a in self.moving:
            self.ax.draw_artist(a)
        rgba = np.asarray(self.canvas.buffer_rgba())
        return Frame(rgba)

    def close(self) -> None:
        self.fig.clear()
