"""What every picture shares: the headless backend, the allowed file types and one way to save a figure atomically."""

from __future__ import annotations

import shutil
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.io import atomic_path

IMAGE_SUFFIXES = (".png",)
ANIMATION_SUFFIXES = (".gif", ".mp4")
MP4_CODEC = "libx264"
MP4_OPTIONS = ("-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2")
"""ffmpeg's output options for every .mp4 beside its codec: H.264 that players open (yuv420p needs even sizes, hence
the pad)."""


def check_picture_path(path: Path, suffixes: Sequence[str]) -> Path:
    """``path`` if its suffix is one of ``suffixes`` (and, for .mp4, ffmpeg exists); else a ComocavsError."""
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise ComocavsError(
            f"cannot write {path.name}: unknown picture type {path.suffix or '(none)'!r}; allowed: "
            f"{', '.join(suffixes)}"
        )
    if path.suffix.lower() == ".mp4":
        ffmpeg_path()
    return path


def ffmpeg_path() -> str:
    """ffmpeg from PATH, else the one bundled with imageio-ffmpeg; a clear error when neither exists."""
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg  # optional (the `video` extra): only .mp4 needs it
    except ImportError:
        raise ComocavsError(
            "writing .mp4 needs ffmpeg: install it (or `pip install imageio-ffmpeg==0.8.1`), or write a .gif instead"
        ) from None
    return imageio_ffmpeg.get_ffmpeg_exe()


@contextmanager
def closing(fig: Figure) -> Iterator[Figure]:
    """Close ``fig`` however the block ends (pyplot keeps every open figure alive)."""
    try:
        yield fig
    finally:
        plt.close(fig)


@contextmanager
def png_figure(out: Path, *, bbox_inches: str | None = None, **subplots: Any) -> Iterator[tuple[Figure, Any]]:
    """``plt.subplots(**subplots)`` for the block to draw on; saved as PNG to ``out`` atomically when it succeeds,
    closed always."""
    fig, axes = plt.subplots(**subplots)
    with closing(fig):
        yield fig, axes
        with atomic_path(out) as tmp:
            fig.savefig(tmp, format="png", bbox_inches=bbox_inches)
