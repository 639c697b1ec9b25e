"""Animations: the GIF decodes to the frames asked for, and what is drawn is where the file says.

Positions are checked by rendering scenes with known trajectories, decoding the GIF with Pillow,
finding a particle's pixels by its colour, and mapping their centroid back to metres through the
axes limits and pixel box that ``animate`` reports (a linear map, computed here, independently
of Matplotlib's transforms).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image
from typer.testing import CliRunner

from particlesim.cli.app import app
from particlesim.colliders import COLLIDER_PARAMS
from particlesim.drawing import to_json
from particlesim.forces import FORCE_PARAMS, BuildContext
from particlesim.output.animation import (
    AnimationError,
    AnimationUsageError,
    EncoderError,
    TrajectoryReader,
    animate,
    parse_size,
    select_frames,
)
from particlesim.output.h5md import TrajectoryWriter, read_trajectory
from tests.conftest import CONFIGS

runner = CliRunner()
C0 = np.array([0x1F, 0x77, 0xB4])  # Matplotlib's first cycle colour: particle 0
C1 = np.array([0xFF, 0x7F, 0x0E])  # particle 1
SOLID = np.array([0xB9, 0xB9, 0xB9])


def write_trajectory(
    path: Path,
    positions: np.ndarray,
    times: np.ndarray | None = None,
    masses: np.ndarray | None = None,
    scene: dict | None = None,
    close: bool = True,
) -> Path:
    """A trajectory file in the layout ``particlesim run`` writes; positions (F, n, d)."""
    frames, n, d = positions.shape
    times = np.arange(frames) * 0.1 if times is None else times
    writer = TrajectoryWriter(
        path,
        n=n,
        d=d,
        masses=np.ones(n) if masses is None else masses,
        energy=lambda y: (0.0, 0.0),
        parameters={"name": "test", "drawables": drawables_of(scene or {}, positions[0])},
    )
    for k in range(frames):
        y = np.zeros((2, d, n))
        y[0] = positions[k].T
        writer.record(k, float(times[k]), y)
    if close:
        writer.close("completed")
    else:
        writer.flush()
        writer.abort()
    return path


def drawables_of(scene: dict, x0: np.ndarray) -> list[dict]:
    """What a run of ``scene``'s forces and colliders stores for ``animate``: each effect's own
    declared drawing, through the registries (x0: initial positions (n, d))."""
    n, d = x0.shape
    ctx = BuildContext(n=n, d=d, m=np.ones(n), x0=x0.T.copy(), v0=np.zeros((d, n)))
    items = []
    for key, registry in (("forces", FORCE_PARAMS), ("colliders", COLLIDER_PARAMS)):
        for entry in scene.get(key, []):
            items += registry[entry["type"]].model_validate(entry).drawing(ctx)
    return to_json(items) + scene.get("extra_drawables", [])


def decode(path: Path) -> list[np.ndarray]:
    """Every frame of a GIF as RGB (H, W, 3)."""
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB")).astype(int))
    return out


def mask_of(rgb: np.ndarray, colour: np.ndarray, tol: float = 40.0) -> np.ndarray:
    return np.linalg.norm(rgb - colour, axis=2) < tol


def centroid_px(rgb: np.ndarray, colour: np.ndarray) -> np.ndarray:
    """(column, row) centroid of the pixels of ``colour``."""
    rows, cols = np.nonzero(mask_of(rgb, colour))
    assert len(rows) > 0, "colour not found in the frame"
    return np.array([cols.mean() + 0.5, rows.mean() + 0.5])


def px_to_data(info, colrow: np.ndarray) -> np.ndarray:
    """Pixel (column, row from top) -> screen coordinates in metres, via the fixed axes."""
    left, top, right, bottom = info.axes_pixels
    (x0, x1), (y0, y1) = info.xlim, info.ylim
    x = x0 + (colrow[0] - left) / (right - left) * (x1 - x0)
    y = y0 + (bottom - colrow[1]) / (bottom - top) * (y1 - y0)
    return np.array([x, y])


def metres_per_px(info) -> float:
    left, _, right, _ = info.axes_pixels
    return (info.xlim[1] - info.xlim[0]) / (right - left)


# -- frame selection --------------------------------------------------------------------------
@given(st.integers(1, 2_000_000), st.integers(2, 600))
def test_frame_budget_is_kept_evenly_with_first_and_last(total, budget):
    idx = select_frames(total, None, budget)
    assert len(idx) <= budget and len(idx) == min(len(idx), total)
    assert idx[0] == 0 and idx[-1] == total - 1
    gaps = np.diff(idx)
    assert np.all(gaps > 0)
    if len(gaps) > 1:
        stride = gaps[0]
        assert np.all(gaps[:-1] == stride) and gaps[-1] <= stride
        # the stride is the smallest whose budget-1 gaps reach the last frame
        assert (budget - 1) * stride >= total - 1
        assert stride == 1 or (budget - 1) * (stride - 1) < total - 1


def test_every_overrides_the_budget():
    assert select_frames(1000, 100).tolist() == [
        0,
        100,
        200,
        300,
        400,
        500,
        600,
        700,
        800,
        900,
        999,
    ]
    assert select_frames(5, 1).tolist() == [0, 1, 2, 3, 4]
    assert len(select_frames(10_000, 1, 300)) == 10_000


# -- what is drawn is where the trajectory says -------------------------------------------------
def test_gif_frames_size_and_particle_position_follow_the_trajectory(tmp_path):
    frames = 40
    t = np.arange(frames) * 0.05
    theta = 2 * np.pi * np.arange(frames) / frames
    pos = np.stack([np.cos(theta), 0.5 + np.sin(theta)], axis=1)[:, None, :]  # (F, 1, 2)
    src = write_trajectory(tmp_path / "circle.h5", pos, t)
    info = animate(src, tmp_path / "circle.gif", size=(320, 240), fps=10)
    images = decode(tmp_path / "circle.gif")
    assert len(images) == info.frames == frames
    assert images[0].shape == (240, 320, 3)
    with Image.open(tmp_path / "circle.gif") as im:
        assert im.size == (320, 240) and im.info["loop"] == 0 and im.info["duration"] == 100
    # the axes contain the whole run
    assert info.xlim[0] < -1 and info.xlim[1] > 1 and info.ylim[0] < -0.5 and info.ylim[1] > 1.5
    px = metres_per_px(info)
    step = np.linalg.norm(pos[1, 0] - pos[0, 0])
    assert step > 10 * px  # consecutive frames are far apart on screen: a wrong frame would fail
    for k, rgb in enumerate(images):
        drawn = px_to_data(info, centroid_px(rgb, C0))
        assert np.linalg.norm(drawn - pos[k, 0]) < 0.5 * px, k


def test_3d_views_project_as_named(tmp_path):
    # a particle moving along +x, then +y, then +z, one unit each
    legs = [np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])]
    pts = [np.zeros(3)]
    for leg in legs:
        for _ in range(10):
            pts.append(pts[-1] + leg / 10)
    pos = np.array(pts)[:, None, :]  # (31, 1, 3)
    src = write_trajectory(tmp_path / "legs.h5", pos)
    for view, (a, b) in {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}.items():
        info = animate(src, tmp_path / f"{view}.gif", size=(300, 300), view=view)
        px = metres_per_px(info)
        for k, rgb in enumerate(decode(info.path)):
            drawn = px_to_data(info, centroid_px(rgb, C0))
            assert np.linalg.norm(drawn - pos[k, 0, [a, b]]) < px, (view, k)
    # isometric: z straight up; x down-left and y down-right, both 30° below the horizontal
    info = animate(src, tmp_path / "iso.gif", size=(300, 300))
    assert info.view == "iso"
    c = [centroid_px(rgb, C0) for rgb in decode(info.path)]
    dx, dy, dz = c[10] - c[0], c[20] - c[10], c[30] - c[20]  # (columns, rows down)
    px = metres_per_px(info)
    s = math.sqrt(2 / 3) / px  # each axis is foreshortened to sqrt(2/3) of its length
    assert np.linalg.norm(dz - [0, -s]) < 1.5, dz
    assert np.linalg.norm(dx - s * np.array([-math.cos(math.pi / 6), 0.5])) < 1.5, dx
    assert np.linalg.norm(dy - s * np.array([math.cos(math.pi / 6), 0.5])) < 1.5, dy


def test_one_dimensional_runs_move_along_x(tmp_path):
    x = np.linspace(-2.0, 3.0, 20)
    src = write_trajectory(tmp_path / "line.h5", x[:, None, None])
    info = animate(src, tmp_path / "line.gif", size=(320, 120))
    px = metres_per_px(info)
    for k, rgb in enumerate(decode(info.path)):
        assert abs(px_to_data(info, centroid_px(rgb, C0))[0] - x[k]) < px


def test_nearer_particles_are_drawn_over_farther_ones_and_size_grows_with_mass(tmp_path):
    pos = np.array([[[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]], [[0.0, 0.0, -1.0], [0.0, 0.0, 0.0]]])
    # two frames: particle 0 above (nearer in the xy view), then below particle 1
    pos = np.concatenate([pos, [[[2.0, 2.0, 0.0], [-2.0, -2.0, 0.0]]]])
    src = write_trajectory(tmp_path / "depth.h5", pos, masses=np.array([1.0, 8.0]))
    info = animate(src, tmp_path / "depth.gif", size=(300, 300), view="xy")
    f0, f1, f2 = decode(info.path)
    centre = np.round(centroid_px(f0, C0)).astype(int)[::-1]  # (row, col)
    assert np.linalg.norm(f0[tuple(centre)] - C0) < 40  # particle 0 on top
    assert np.linalg.norm(f1[tuple(centre)] - C1) < 40  # now particle 1 on top
    # apart: the 8x heavier particle has twice the diameter (m^(1/3)), four times the area
    ratio = mask_of(f2, C1).sum() / mask_of(f2, C0).sum()
    assert ratio == pytest.approx(4.0, rel=0.15)


def test_springs_anchors_and_trails_are_drawn(tmp_path):
    pos = np.zeros((6, 2, 2))
    pos[:, 0, 0] = -1.0 + 0.1 * np.arange(6)
    pos[:, 1, 0] = 1.0
    scene = {"forces": [{"type": "spring", "pairs": [[0, 1]], "k": 1.0}]}
    plain = animate(write_trajectory(tmp_path / "a.h5", pos), tmp_path / "a.gif", size=(300, 200))
    sprung = animate(
        write_trajectory(tmp_path / "b.h5", pos, scene=scene),
        tmp_path / "b.gif",
        size=(300, 200),
        trail=5,
    )
    a, b = decode(plain.path)[-1], decode(sprung.path)[-1]
    # the spring's midpoint, on the line between the particles
    mid = np.round(np.array([(pos[-1, 0, 0] + 1.0) / 2, 0.0]))
    left, top, right, bottom = sprung.axes_pixels
    col = left + (mid[0] - sprung.xlim[0]) / (sprung.xlim[1] - sprung.xlim[0]) * (right - left)
    row = bottom - (0.0 - sprung.ylim[0]) / (sprung.ylim[1] - sprung.ylim[0]) * (bottom - top)
    r, c = int(row), int(col)
    assert b[r - 2 : r + 3, c].min() < 120  # dark grey spring line
    assert a[r - 2 : r + 3, c].min() > 240  # nothing there without the spring
    # the trail: where particle 0 was three frames ago, a faded blue; nothing without a trail
    old = pos[-4, 0]
    col = left + (old[0] - sprung.xlim[0]) / (sprung.xlim[1] - sprung.xlim[0]) * (right - left)
    r, c = int(row), int(col)
    assert np.all(a[r, c - 1 : c + 2] > 240)
    tinted = b[r, c - 1 : c + 2]
    assert np.all(tinted[:, 2] > tinted[:, 0] + 20)  # bluish
    # anchors: the anchor point is marked with a black +
    scene = {"forces": [{"type": "anchor", "point": [0.0, 0.5], "k": 1.0, "particles": [0]}]}
    anc = animate(
        write_trajectory(tmp_path / "c.h5", pos, scene=scene), tmp_path / "c.gif", size=(300, 200)
    )
    rgb = decode(anc.path)[0]
    left, top, right, bottom = anc.axes_pixels
    c = int(left + (0.0 - anc.xlim[0]) / (anc.xlim[1] - anc.xlim[0]) * (right - left))
    r = int(bottom - (0.5 - anc.ylim[0]) / (anc.ylim[1] - anc.ylim[0]) * (bottom - top))
    assert rgb[r - 1 : r + 2, c - 1 : c + 2].min() < 60


def _pixel(info, xy):
    left, top, right, bottom = info.axes_pixels
    c = left + (xy[0] - info.xlim[0]) / (info.xlim[1] - info.xlim[0]) * (right - left)
    r = bottom - (xy[1] - info.ylim[0]) / (info.ylim[1] - info.ylim[0]) * (bottom - top)
    return int(r), int(c)


def test_colliders_are_drawn_as_they_declare(tmp_path):
    # a ball bouncing on the floor y = 0 beside a round obstacle, in a round container
    t = np.linspace(0, 1, 11)
    pos = np.stack([np.linspace(-1, 1, 11), 1.0 + 0.5 * np.abs(np.sin(3 * t))], axis=1)[:, None]
    scene = {
        "forces": [],
        "colliders": [
            {"type": "plane", "point": [0.0, 0.0], "normal": [0.0, 2.0], "restitution": 0.9},
            {"type": "sphere", "center": [0.0, 3.0], "radius": 0.5, "inside": False},
            {"type": "sphere", "center": [0.0, 1.0], "radius": 4.0, "inside": True},
        ],
        # shapes this version does not know, and ones that do not fit the file, are skipped
        "extra_drawables": [
            {"shape": "hexagon", "center": [0.0, 0.0]},
            {"shape": "ball", "center": [0.0, 0.0, 0.0], "radius": 1.0},
            {"shape": "links", "pairs": [[0, 7]]},
        ],
    }
    info = animate(write_trajectory(tmp_path / "c.h5", pos, scene=scene), tmp_path / "c.gif")
    rgb = decode(info.path)[0]
    # the container (radius 4 about (0, 1)) is inside the fixed axes
    assert info.ylim[0] <= -3 and info.ylim[1] >= 5 and info.xlim[0] <= -4 and info.xlim[1] >= 4
    below, above = rgb[_pixel(info, (2.5, -1.0))], rgb[_pixel(info, (2.5, 0.5))]
    assert np.linalg.norm(below - 255) > 40 and np.all(above > 245)  # solid side shaded only
    assert np.linalg.norm(rgb[_pixel(info, (0.0, 3.0))] - 255) > 40  # obstacle filled
    assert np.all(rgb[_pixel(info, (0.0, 4.0))] > 245)  # just outside it: free
    # the container's outline passes through (4, 1)
    r, c = _pixel(info, (4.0, 1.0))
    assert rgb[r, c - 2 : c + 3].min() < 160


def test_3d_plane_collider_is_drawn_in_the_run_box(tmp_path):
    # a particle hopping on the floor z = 0
    pos = np.array([[[0.0, 0.0, 0.0]], [[1.0, 1.0, 1.0]], [[1.0, 0.0, 0.0]], [[0.0, 1.0, 1.0]]])
    scene = {"colliders": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 0, 1]}]}
    floor = write_trajectory(tmp_path / "p.h5", pos, scene=scene)
    bare = write_trajectory(tmp_path / "q.h5", pos)
    # edge-on in the xz view the floor is a line across the run's x range
    with_, without = (animate(f, tmp_path / f"{f.stem}.gif", view="xz") for f in (floor, bare))
    r, c = _pixel(with_, (0.5, 0.0))
    assert decode(with_.path)[0][r - 2 : r + 3, c].min() < 200
    assert decode(without.path)[0][r - 2 : r + 3, c].min() > 240
    # in the isometric view it is a shaded quadrilateral: the middle of the floor is grey
    iso = animate(floor, tmp_path / "iso.gif")
    right, up = (
        np.array([-1.0, 1.0, 0.0]) / math.sqrt(2),
        np.array([-1.0, -1.0, 2.0]) / math.sqrt(6),
    )
    mid = np.array([0.5, 0.5, 0.0])
    rgb = decode(iso.path)[0]
    assert np.linalg.norm(rgb[_pixel(iso, (mid @ right, mid @ up))] - 255) > 30
    assert np.all(
        decode(animate(bare, tmp_path / "b.gif").path)[0][_pixel(iso, (mid @ right, mid @ up))]
        > 245
    )


def test_time_stamp_changes_every_frame_even_when_nothing_moves(tmp_path):
    pos = np.zeros((5, 1, 2))
    info = animate(
        write_trajectory(tmp_path / "rest.h5", pos), tmp_path / "rest.gif", size=(320, 240)
    )
    images = decode(info.path)
    assert len(images) == 5  # Pillow merges identical frames: these differ (the time stamp)
    diff = np.any(images[1] != images[2], axis=2)
    rows, cols = np.nonzero(diff)
    left, top, right, bottom = info.axes_pixels
    assert rows.max() < top + 0.15 * (bottom - top) and cols.max() < left + 0.5 * (right - left)


def test_axes_contain_frames_that_are_not_drawn(tmp_path, monkeypatch):
    pos = np.zeros((1000, 1, 2))
    pos[501, 0] = [7.0, -3.0]  # an excursion between drawn frames
    src = write_trajectory(tmp_path / "spike.h5", pos)
    reads = []
    chunks = TrajectoryReader.chunks

    def counted(self, chunk_bytes=None):
        for block in chunks(self, chunk_bytes):
            reads.append(len(block))
            yield block

    monkeypatch.setattr("particlesim.output.animation.reading._CHUNK_BYTES", 160 * 16)
    monkeypatch.setattr(TrajectoryReader, "chunks", counted)
    info = animate(src, tmp_path / "spike.gif", max_frames=10, size=(200, 200))
    assert len(reads) > 1 and sum(reads) == 1000  # streamed in many chunks, every frame seen
    assert 501 not in info.frame_indices.tolist() and info.frames == 10
    assert info.xlim[1] > 7.0 and info.ylim[0] < -3.0


def test_subsampling_and_every_set_the_gif_frame_count(tmp_path):
    pos = np.zeros((1000, 1, 2))
    pos[:, 0, 0] = np.linspace(0, 1, 1000)
    src = write_trajectory(tmp_path / "long.h5", pos)
    info = animate(src, tmp_path / "a.gif", max_frames=50, size=(160, 120))
    assert info.frames == 49 and len(decode(info.path)) == 49  # stride 21: 0, 21, .., 987, 999
    assert info.frame_indices[0] == 0 and info.frame_indices[-1] == 999
    info = animate(src, tmp_path / "b.gif", every=100, size=(160, 120))
    assert len(decode(info.path)) == 11
    np.testing.assert_allclose(info.times, 0.1 * info.frame_indices)


def test_reader_uses_the_partial_file_and_the_common_frame_count(tmp_path):
    pos = np.zeros((30, 1, 2))
    pos[:, 0, 0] = np.arange(30)
    write_trajectory(tmp_path / "run.h5", pos, close=False)
    assert not (tmp_path / "run.h5").exists()
    with h5py.File(tmp_path / "run.h5.partial", "a") as f:  # as if killed mid-flush
        f["particles/all/position/time"].resize(25, axis=0)
    with TrajectoryReader(tmp_path / "run.h5") as r:
        assert r.partial and r.frames == 25 and r.status == "running"
        assert r.frame(24)[0, 0] == 24
    info = animate(tmp_path / "run.h5", tmp_path / "run.gif", size=(200, 150))
    assert info.frames == 25 and info.source.name == "run.h5.partial"
    assert len(decode(info.path)) == 25


def test_only_committed_frames_are_drawn(tmp_path):
    """A writer killed after appending data but before committing it: the frames past
    ``committed_frames`` are not drawn, exactly as the other readers of the file see it."""
    pos = np.zeros((151, 1, 2))
    pos[:, 0, 0] = np.arange(151)
    src = write_trajectory(tmp_path / "run.h5", pos)
    with h5py.File(src, "a") as f:
        f["parameters/particlesim/committed_frames"][()] = 3
    assert len(read_trajectory(src)["time"]) == 3
    with TrajectoryReader(src) as r:
        assert r.frames == 3
        assert sum(len(b) for b in r.chunks()) == 3
    info = animate(src, tmp_path / "run.gif", size=(200, 150))
    assert info.frames == info.recorded_frames == 3 and len(decode(info.path)) == 3
    assert info.xlim[1] < 10  # the bounds come from the committed frames only


# -- errors -----------------------------------------------------------------------------------
def test_bad_input_is_one_line_and_writes_nothing(tmp_path):
    pos = np.zeros((3, 1, 2))
    src = write_trajectory(tmp_path / "ok.h5", pos)
    (tmp_path / "junk.h5").write_text("not hdf5")
    with h5py.File(tmp_path / "empty.h5", "w") as f:
        f.create_group("particles")
    cases = [
        (["animate", tmp_path / "missing.h5"], 3, "no such file"),
        (["animate", tmp_path / "junk.h5"], 3, "not a readable HDF5 file"),
        (["animate", tmp_path / "empty.h5"], 3, "not a particlesim trajectory"),
        (["animate", src, "--view", "xz"], 2, "needs a 3-D run"),
        (["animate", src, "--size", "big"], 2, "--size must be WxH"),
        (["animate", src, "--size", "10x10"], 2, "64 to 4096"),
        (["animate", src, "--fps", "60"], 2, "too fast for a GIF"),
        (["animate", src, "--out", tmp_path / "x.avi"], 2, "unsupported animation format"),
    ]
    for args, code, text in cases:
        res = runner.invoke(app, [str(a) for a in args])
        assert res.exit_code == code, (args, res.output)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and text in lines[0] and "Traceback" not in res.output, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.h5", "junk.h5", "ok.h5"]


def test_mp4_needs_ffmpeg_named_in_the_error(tmp_path, monkeypatch):
    src = write_trajectory(tmp_path / "ok.h5", np.zeros((3, 1, 2)))
    monkeypatch.setenv("PATH", str(tmp_path / "nothing-here"))
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # no video extra either
    res = runner.invoke(app, ["animate", str(src), "--out", str(tmp_path / "a.mp4")])
    assert res.exit_code == 2 and "ffmpeg" in res.stderr and "not on PATH" in res.stderr
    assert 'pip install "particlesim[video]"' in res.stderr
    assert not (tmp_path / "a.mp4").exists()


def test_mp4_with_the_video_extra_and_no_system_ffmpeg(tmp_path, monkeypatch):
    """`particlesim[video]` (imageio-ffmpeg) writes a real MP4 with no ffmpeg on PATH. The
    test extra installs it (so CI runs this); a checkout without the extra skips it."""
    imageio_ffmpeg = pytest.importorskip(
        "imageio_ffmpeg", reason="the video extra is not installed"
    )

    monkeypatch.setenv("PATH", str(tmp_path / "nothing-here"))
    monkeypatch.delenv("IMAGEIO_FFMPEG_EXE", raising=False)
    src = write_trajectory(tmp_path / "ok.h5", np.zeros((12, 1, 2)))
    out = tmp_path / "movie.mp4"
    res = runner.invoke(app, ["animate", str(src), "--out", str(out), "--size", "100x80", "--json"])
    assert res.exit_code == 0, res.output
    data = out.read_bytes()
    assert data[4:8] == b"ftyp" and len(data) > 1000  # an ISO media file
    info = subprocess.run(
        [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(out)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert "Video: h264" in info.stderr and "100x80" in info.stderr


FAKE_FFMPEG = """#!{python}
import json, sys
args = sys.argv[1:]
data = sys.stdin.buffer.read()
if {fail}:
    sys.stderr.write("Unknown encoder 'libx264'\\n")
    sys.exit(1)
with open(args[-1], "w") as f:
    json.dump({{"args": args, "bytes": len(data)}}, f)
"""


@pytest.mark.parametrize("fail", [False, True])
def test_mp4_frames_are_piped_to_ffmpeg_as_raw_rgba(tmp_path, monkeypatch, fail):
    bindir = tmp_path / "bin"
    bindir.mkdir()
    exe = bindir / "ffmpeg"
    exe.write_text(FAKE_FFMPEG.format(python=sys.executable, fail=fail))
    exe.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bindir}{os.pathsep}{os.environ['PATH']}")
    src = write_trajectory(tmp_path / "ok.h5", np.zeros((12, 1, 2)))
    out = tmp_path / "movie.mp4"
    res = runner.invoke(
        app, ["animate", str(src), "--out", str(out), "--fps", "60", "--size", "100x80"]
    )
    if fail:
        assert res.exit_code == 1 and "ffmpeg failed" in res.stderr and "libx264" in res.stderr
        assert not out.exists() and not list(tmp_path.glob(".movie*"))
        return
    assert res.exit_code == 0, res.output
    got = json.loads(out.read_text())
    args = got["args"]
    assert got["bytes"] == 12 * 100 * 80 * 4
    assert args[args.index("-s") + 1] == "100x80" and args[args.index("-r") + 1] == "60"
    assert args[args.index("-pix_fmt") + 1] == "rgba" and "libx264" in args


def test_cli_json_and_default_output(tmp_path):
    src = write_trajectory(tmp_path / "trajectory.h5", np.zeros((7, 2, 3)))
    res = runner.invoke(app, ["animate", str(src), "--json", "--size", "200x100", "--trail", "3"])
    assert res.exit_code == 0, res.output
    got = json.loads(res.stdout)
    assert got["path"] == str(tmp_path / "animation.gif") and got["frames"] == 7
    assert got["size"] == [200, 100] and got["view"] == "iso" and got["fps"] == 25
    with Image.open(tmp_path / "animation.gif") as im:
        assert im.n_frames == 7 and im.size == (200, 100)


def test_run_animate_writes_animation_gif(tmp_path):
    out = tmp_path / "proj"
    res = subprocess.run(
        [sys.executable, "-m", "particlesim", "run", str(CONFIGS / "projectile.yaml"),
         "--out", str(out), "--no-plots", "--animate", "--json"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    gif = out / "animation.gif"
    assert summary["plots"] == [str(gif)]
    with Image.open(gif) as im:
        assert im.n_frames == summary["frames"] == 201 and im.size == (640, 480)


def test_parse_size():
    assert parse_size("640x480") == (640, 480) and parse_size("64X4096") == (64, 4096)
    with pytest.raises(AnimationUsageError):
        parse_size("640")
    with pytest.raises(AnimationError):
        animate(Path("/nonexistent/x.h5"), Path("/tmp/x.gif"))
    assert issubclass(EncoderError, RuntimeError)


def test_a_two_sided_plane_is_a_line_with_no_solid_side(tmp_path):
    pos = np.stack([np.linspace(-1, 1, 5), np.linspace(1, -1, 5)], axis=1)[:, None]
    infos = {}
    for two_sided in (False, True):
        plane = {"type": "plane", "point": [0.0, 0.0], "normal": [0.0, 1.0]}
        scene = {"colliders": [{**plane, "two_sided": two_sided}]}
        path = write_trajectory(tmp_path / f"p{two_sided}.h5", pos, scene=scene)
        infos[two_sided] = animate(path, tmp_path / f"p{two_sided}.gif")
    for two_sided, info in infos.items():
        rgb = decode(info.path)[0]
        below = rgb[_pixel(info, (0.5, -0.5))]
        assert bool(np.linalg.norm(below - 255) > 40) is (not two_sided)  # shaded only if one-sided
        r, c = _pixel(info, (0.5, 0.0))
        assert rgb[r - 2 : r + 3, c].min() < 160  # the plane's line is drawn either way
