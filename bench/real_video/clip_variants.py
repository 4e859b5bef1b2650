"""Variants of a real clip that a camera could have given instead: faster motion, another frame
rate, more sensor noise, a smaller image. A setting chosen on a few clips must hold on clips it
has not seen; these stress what changes the jitter–lag trade (how fast the face accelerates per
frame, the noise per frame, the face's size in pixels) without new footage.

    .venv/bin/python -m bench.real_video.clip_variants CLIP.mp4 [CLIP.mp4 ...] --out DIR

writes, per clip, DIR/<stem>_<variant>.mp4 (H.264, PyAV):

- ``fast2x``: every second frame at the original rate (the motion twice as fast);
- ``15fps``: every second frame at half the rate (a 15 fps camera);
- ``60fps``: each pair of frames with their average between them at twice the rate;
- ``noisy``: Gaussian sensor noise, σ 6 of 255 per channel (seeded);
- ``small``: scaled to half its width and height (faces of half the size).

Detect and score them as any clip (`face-filter detect`, then replay, or the frontier bench).
"""

from __future__ import annotations

import argparse
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
from PIL import Image

NOISE_STD = 6.0  # of 255


def read_frames(path: Path) -> tuple[list[np.ndarray], Fraction]:
    """The clip's frames (rgb24 arrays) and its average frame rate."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        rate = Fraction(stream.average_rate or 30)
        return [frame.to_ndarray(format="rgb24") for frame in container.decode(stream)], rate


def write_frames(path: Path, frames: list[np.ndarray], rate: Fraction) -> None:
    """H.264 (yuv420p) at ``rate``; written to a temporary name and renamed (whole or not)."""
    tmp = path.with_suffix(".part.mp4")
    height, width = frames[0].shape[:2]
    with av.open(str(tmp), "w") as container:
        stream = container.add_stream("libx264", rate=rate.limit_denominator(1001))
        stream.width, stream.height, stream.pix_fmt = (
            width - width % 2,
            height - height % 2,
            "yuv420p",
        )
        for frame in frames:
            image = frame[: stream.height, : stream.width]
            container.mux(stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")))
        container.mux(stream.encode())
    tmp.replace(path)


def variants(frames: list[np.ndarray], rate: Fraction, seed: int = 0):
    """(name, frames, rate) of every variant of the module docstring."""
    rng = np.random.default_rng(seed)
    yield "fast2x", frames[::2], rate
    yield "15fps", frames[::2], rate / 2
    between = [
        ((a.astype(np.uint16) + b) // 2).astype(np.uint8) for a, b in zip(frames, frames[1:])
    ]
    yield "60fps", [f for pair in zip(frames, between) for f in pair], rate * 2
    noisy = [
        np.clip(f + rng.normal(0.0, NOISE_STD, f.shape), 0, 255).astype(np.uint8) for f in frames
    ]
    yield "noisy", noisy, rate
    half = [
        np.asarray(Image.fromarray(f).resize((f.shape[1] // 2, f.shape[0] // 2))) for f in frames
    ]
    yield "small", half, rate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("clips", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for clip in args.clips:
        frames, rate = read_frames(clip)
        for name, variant, variant_rate in variants(frames, rate):
            path = args.out / f"{clip.stem}_{name}.mp4"
            write_frames(path, variant, variant_rate)
            print(f"wrote {path} ({len(variant)} frames at {float(variant_rate):.2f} fps)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
