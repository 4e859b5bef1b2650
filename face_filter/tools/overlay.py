"""overlay.mp4: every input frame with the raw and smoothed landmarks, the head axes and face ids.

Rendered with PyAV (FFmpeg's decoders and libx264, in the main environment) and Pillow's
ImageDraw: decode frame k of the input video, draw on it, encode it as frame k of the output
(H.264 ``ultrafast``, yuv420p, the input's frame rate; one output frame per decoded input frame,
so the overlay has exactly the input's frame count). Without a video (a bag input) the background
is grey, one frame per frame of the recording, at the recording's frame rate.

Drawn per face with a label in the frame: raw landmarks (red rings, where detected), smoothed
landmarks (green dots), the head axes (x red, y green, z blue, ``AXIS_M`` long, from the head
frame's origin; projected with the recording's pinhole intrinsics), and the face id above the
face. A frame of the video beyond the recording's frames (or with no face) is copied with only
the frame number.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

from face_filter.tools.annotate_input import Recording, project

AXIS_M = 0.05
RAW, SMOOTH = (235, 64, 52), (60, 220, 90)
AXES = ((235, 64, 52), (60, 220, 90), (70, 120, 255))
CANVAS_GREY = 96
#: libx264's fastest preset: 4-6x less time a frame than ``veryfast`` here (512 × 512, measured
#: interleaved under load), for a larger file at the same quality (crf).
PRESET = "ultrafast"


def _frame_rate(recording: Recording) -> Fraction:
    if recording.n_frames > 1:
        period_ns = float(np.median(np.diff(recording.stamps_ns)))
        if period_ns > 0:
            return Fraction(1e9 / period_ns).limit_denominator(1001)
    return Fraction(30)


def draw_frame(image, recording: Recording, estimates: dict, frame: int):
    """Draw frame ``frame``'s annotations on the PIL ``image`` (module docstring)."""
    from PIL import ImageDraw

    draw = ImageDraw.Draw(image)
    draw.text((6, 4), f"frame {frame}", fill=(255, 255, 255))
    if frame >= recording.n_frames:
        return image
    r = max(2.0, image.width / 200)
    for face_id, est in estimates.items():
        if not est.labelled[frame]:
            continue
        raw = recording.faces[face_id].z_px[frame]
        smooth = project(est.landmarks_m[frame], recording.intrinsics)
        for u, v in raw[np.isfinite(raw).all(axis=-1)]:
            draw.ellipse((u - r - 1, v - r - 1, u + r + 1, v + r + 1), outline=RAW)
        for u, v in smooth[np.isfinite(smooth).all(axis=-1)]:
            draw.ellipse((u - r, v - r, u + r, v + r), fill=SMOOTH)
        position = est.pose.position_m[frame]
        if np.isfinite(est.pose.quat[frame]).all():
            R = est.pose.rotation[frame]
            ends = position + AXIS_M * R.T  # row i: origin + AXIS_M · (column i of R)
            origin = project(position, recording.intrinsics)
            for end, colour in zip(project(ends, recording.intrinsics), AXES):
                draw.line((*origin, *end), fill=colour, width=max(2, int(r)))
        finite = smooth[np.isfinite(smooth).all(axis=-1)]
        if finite.size:
            u0, v0 = finite[:, 0].min(), finite[:, 1].min()
            draw.text((u0, max(0.0, v0 - 14)), face_id, fill=(255, 255, 0))
    return image


def render_overlay(
    path: Path, recording: Recording, estimates: dict, progress=None, crf: int = 23
) -> int:
    """Write overlay.mp4 to ``path``; returns the number of frames written. ``progress(1)`` is
    called per frame."""
    import av
    from PIL import Image

    output = av.open(str(path), mode="w")
    try:
        if recording.video is not None:
            with av.open(str(recording.video)) as source:
                in_stream = source.streams.video[0]
                in_stream.thread_type = "AUTO"
                rate = in_stream.average_rate or _frame_rate(recording)
                stream = _video_stream(output, rate, in_stream.width, in_stream.height, crf)
                count = 0
                for frame in source.decode(in_stream):
                    # through numpy: 1.0-1.2 against 1.5-2.0 ms of CPU a frame for to_image and
                    # from_image (512 × 512, measured interleaved)
                    image = Image.fromarray(frame.to_ndarray(format="rgb24"))
                    image = draw_frame(image, recording, estimates, count)
                    _encode(output, stream, image, count)
                    count += 1
                    if progress:
                        progress(1)
        else:
            width, height = recording.intrinsics.width, recording.intrinsics.height
            stream = _video_stream(output, _frame_rate(recording), width, height, crf)
            for count in range(recording.n_frames):
                canvas = Image.new("RGB", (width, height), (CANVAS_GREY,) * 3)
                _encode(output, stream, draw_frame(canvas, recording, estimates, count), count)
                if progress:
                    progress(1)
            count = recording.n_frames
        for packet in stream.encode(None):
            output.mux(packet)
    finally:
        output.close()
    return count


def _video_stream(output, rate, width: int, height: int, crf: int):
    stream = output.add_stream("libx264", rate=rate)
    stream.width, stream.height = width - width % 2, height - height % 2  # yuv420p needs even
    stream.pix_fmt = "yuv420p"
    # one encoder thread: 5.1-5.5 against 5.8-6.1 ms of CPU a frame with x264's own threads, and
    # less wall time on a loaded machine (512 × 512, measured interleaved)
    stream.options = {"crf": str(crf), "preset": PRESET, "threads": "1"}
    stream.codec_context.time_base = Fraction(1, 1) / Fraction(rate)
    return stream


def _encode(output, stream, image, index: int) -> None:
    import av

    if image.size != (stream.width, stream.height):
        image = image.crop((0, 0, stream.width, stream.height))
    frame = av.VideoFrame.from_ndarray(np.asarray(image), format="rgb24")
    frame.pts = index
    frame.time_base = stream.codec_context.time_base
    for packet in stream.encode(frame):
        output.mux(packet)


def count_frames(path: Path) -> int:
    """The number of decoded video frames of ``path`` (PyAV)."""
    import av

    with av.open(str(path)) as container:
        return sum(1 for _ in container.decode(video=0))
