"""The three ways an animation can fail: the file, the options, the encoder."""

from __future__ import annotations


class AnimationError(ValueError):
    """The trajectory file cannot be animated (missing, not a trajectory, no frames)."""


class AnimationUsageError(ValueError):
    """The options asked for cannot be met (a view for another dimension, a missing ffmpeg...)."""


class EncoderError(RuntimeError):
    """The video encoder (ffmpeg) failed."""
