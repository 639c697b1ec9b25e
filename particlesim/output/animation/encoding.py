"""Turning RGBA frames into a file: GIF through Pillow, MP4 through an ``ffmpeg`` binary on PATH
or else the one the ``imageio-ffmpeg`` package ships (the ``video`` extra), fed raw RGBA frames
through a pipe; the output format and the image size options."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from particlesim.output.animation.errors import AnimationUsageError, EncoderError
from particlesim.output.animation.rendering import BACKGROUND, SOLID, SPRING
from particlesim.state import FloatArray

MIN_SIZE, MAX_SIZE = 64, 4096
MAX_GIF_FPS = 50  # GIF delays are whole hundredths of a second; viewers slow down faster ones
FINAL_HOLD_S = 1.0  # a GIF holds its last frame this long before it loops


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); each side between 64 and 4096 pixels."""
    parts = text.lower().replace("×", "x").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise AnimationUsageError(
            f"--size must be WxH in pixels, e.g. 640x480 (got {text!r})"
        ) from None
    if not (MIN_SIZE <= w <= MAX_SIZE and MIN_SIZE <= h <= MAX_SIZE):
        raise AnimationUsageError(
            f"--size {text}: each side must be {MIN_SIZE} to {MAX_SIZE} pixels"
        )
    return w, h


def output_format(out: Path) -> str:
    suffix = out.suffix.lower()
    if suffix == ".gif":
        return "gif"
    if suffix == ".mp4":
        return "mp4"
    raise AnimationUsageError(
        f"{out}: unsupported animation format {suffix or '(none)'!r}; use .gif or .mp4"
    )


def ffmpeg_path() -> str | None:
    """An ffmpeg program: the one on PATH, else the binary the ``imageio-ffmpeg`` package ships
    (``pip install "particlesim[video]"``), else None."""
    found = shutil.which("ffmpeg")
    if found is not None:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except RuntimeError:  # the package is there but its binary is not (an odd platform)
        return None


def _palette_probe(first: np.ndarray, colors: FloatArray) -> np.ndarray:
    """The first frame (H, W, 3) with swatches of every particle colour blended over the
    background and over the collider grey at 16 opacities (trails fade through those)."""
    from matplotlib.colors import to_rgb

    uniq = np.unique(np.round(colors[:, :3], 3), axis=0)[:64]  # (c, 3)
    alphas = np.linspace(0.0625, 1.0, 16)[:, None, None]
    grounds = np.array([to_rgb(BACKGROUND), to_rgb(SOLID), to_rgb(SPRING)])[None, :, None, :]
    blend = alphas[..., None] * uniq[None, None] + (1 - alphas[..., None]) * grounds
    swatch = np.round(255 * blend.reshape(-1, 3)).astype(np.uint8)  # (16 * 3 * c, 3)
    cell = np.repeat(swatch, 16, axis=0)  # 16 pixels each, so they weigh in the palette
    w = first.shape[1]
    rows = -(-len(cell) // w)
    pad = np.zeros((rows * w - len(cell), 3), dtype=np.uint8) + 255
    strip = np.concatenate([cell, pad]).reshape(rows, w, 3)
    return np.concatenate([first, strip], axis=0)


def _write_gif(
    frames: Iterator[np.ndarray], path: Path, fps: float, count: int, colors: FloatArray
) -> float:
    """Save a looping GIF; returns the playback rate actually stored (100 / delay in 1/100 s).

    One 256-colour palette (median cut of the first frame plus colour swatches, see
    ``_palette_probe``) serves every frame, mapped without dithering: colours stay put from
    frame to frame, and unchanged pixels keep their indices so Pillow stores small delta frames.
    """
    from PIL import Image

    delay_cs = max(2, round(100.0 / fps))
    durations = [delay_cs * 10] * count
    durations[-1] = max(durations[-1], int(FINAL_HOLD_S * 1000))
    palette: list[Image.Image] = []

    def images() -> Iterator[Image.Image]:
        for rgba in frames:
            rgb = Image.fromarray(np.ascontiguousarray(rgba[..., :3]), "RGB")
            if not palette:
                probe = Image.fromarray(_palette_probe(np.asarray(rgb), colors), "RGB")
                palette.append(
                    probe.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
                )
            yield rgb.quantize(palette=palette[0], dither=Image.Dither.NONE)

    it = images()
    first = next(it)
    first.save(
        path,
        format="GIF",
        save_all=True,
        append_images=it,
        duration=durations,
        loop=0,
        optimize=False,
        disposal=1,
    )
    return 100.0 / delay_cs


def _write_mp4(
    frames: Iterator[np.ndarray], path: Path, fps: float, size: tuple[int, int], ffmpeg: str
) -> float:
    """Pipe raw RGBA frames to ffmpeg (H.264, yuv420p, dimensions padded to even)."""
    width, height = size
    cmd = [
        ffmpeg, "-hide_banner", "-loglevel", "error", "-y",
        "-f", "rawvideo", "-pix_fmt", "rgba", "-s", f"{width}x{height}", "-r", f"{fps:g}",
        "-i", "-", "-an", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        "-c:v", "libx264", "-pix_fmt", "yuv420p", "-movflags", "+faststart",
        "-f", "mp4", str(path),
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdin is not None
    broken = False
    try:
        for rgba in frames:
            try:
                proc.stdin.write(np.ascontiguousarray(rgba).tobytes())
            except BrokenPipeError:
                broken = True
                break
    finally:
        try:
            proc.stdin.close()
        except BrokenPipeError:
            broken = True
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        rc = proc.wait()
    if rc != 0 or broken:
        last = err.strip().splitlines()[-1] if err.strip() else f"exit status {rc}"
        raise EncoderError(f"ffmpeg failed writing {path.name}: {last}")
    return float(fps)
