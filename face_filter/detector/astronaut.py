"""Ground truth on a real face: a photograph moved by known affine motions (detector environment).

The photograph is scikit-image's ``astronaut`` (Eileen Collins, NASA, public domain; shipped in
the scikit-image wheel, so no download). Frame t of the sequence is the photograph warped by a
known affine map A_t (``cv2.warpAffine``, bilinear, black outside): a rotation θ_t and a scale
s_t about the face's centre c followed by a shift d_t,

    A_t(p) = s_t · R(θ_t) · (p − c) + c + d_t,

with smooth sinusoids θ_t = 8° · sin(2π t / 150), s_t = 1 + 0.12 · sin(2π t / 110),
d_t = (30 · sin(2π t / 90), 20 · sin(2π t / 130)) px, and, in frames 180–260, an extra shift
along x that carries the face out of the image and back (a raised-cosine ramp up to 420 px at
frames 205–235). The truth of each face-mesh point in frame t is A_t applied to the detector's
point on the unmoved photograph (static mode), so the detector's own error and the filters'
error are both measured against it. It covers in-plane rotation, scale, translation and the face
leaving and re-entering the image; not 3D head rotation, expressions, lighting, blur or
occlusion by objects (the photograph is rigid and planar). ``--degrade`` adds what a camera does:
a turn of the planar face (±15° about the vertical, a homography applied to the truth too),
motion blur, flicker, sensor noise and JPEG compression (issue #23, item 8), at a level of
:data:`DEGRADATIONS`: ``real`` (the default: a low-light webcam, which puts the detector's white
noise inside the range measured on real clips) or ``mild`` (a well-lit camera), or one of
:data:`ABLATIONS` (``real``'s steps without its sensor noise).

``python -m face_filter.detector.astronaut --out FILE.npz [--frames N] [--degrade [LEVEL]]``
writes the :class:`~face_filter.detector.mesh.Detections` of the sequence (tracking mode, as
``face-filter detect`` runs) plus ``truth_px`` (T, 478, 2), ``affine`` (T, 2, 3), ``in_view``
(T,) (every point of the truth at least 2 px inside the image) and ``reference_points``
(478, 3).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FPS = 30.0
DEFAULT_FRAMES = 300
EXIT_START, EXIT_HOLD, EXIT_END = 180, (205, 235), 260
EXIT_SHIFT_PX = 420.0
MARGIN_PX = 2.0


def exit_shift(t: np.ndarray) -> np.ndarray:
    """The extra x shift (px) carrying the face out of view and back: raised-cosine ramps."""
    t = np.asarray(t, dtype=float)
    up = np.clip((t - EXIT_START) / (EXIT_HOLD[0] - EXIT_START), 0, 1)
    down = np.clip((EXIT_END - t) / (EXIT_END - EXIT_HOLD[1]), 0, 1)
    ramp = np.minimum(up, down)
    return EXIT_SHIFT_PX * 0.5 * (1 - np.cos(math.pi * ramp))


def motion(t: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The affine maps A_t (len(t), 2, 3) of the module docstring, pixels."""
    t = np.asarray(t, dtype=float)
    theta = np.radians(8.0) * np.sin(2 * math.pi * t / 150)
    scale = 1 + 0.12 * np.sin(2 * math.pi * t / 110)
    shift = np.stack(
        [30 * np.sin(2 * math.pi * t / 90) + exit_shift(t), 20 * np.sin(2 * math.pi * t / 130)],
        axis=-1,
    )
    cos, sin = scale * np.cos(theta), scale * np.sin(theta)
    linear = np.stack([np.stack([cos, -sin], -1), np.stack([sin, cos], -1)], -2)  # (T, 2, 2)
    offset = centre + shift - linear @ centre
    return np.concatenate([linear, offset[..., None]], axis=-1)


def apply_affine(affine: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(T, N, 2) = A_t applied to (N, 2) points, for each of the (T, 2, 3) maps."""
    return points[None, :, :2] @ np.swapaxes(affine[:, :, :2], 1, 2) + affine[:, None, :, 2]


def turn_homographies(t: np.ndarray, centre: np.ndarray, focal_px: float) -> np.ndarray:
    """``--degrade``'s head turn: H_t = K R_y(φ_t) K⁻¹ (T, 3, 3), the image of the (planar)
    photograph turned by φ_t = 15° · sin(2π t / 170) about the vertical axis through the face's
    centre, seen by a pinhole of focal ``focal_px`` centred there."""
    phi = np.radians(15.0) * np.sin(2 * math.pi * np.asarray(t, dtype=float) / 170)
    K = np.array([[focal_px, 0, centre[0]], [0, focal_px, centre[1]], [0, 0, 1.0]])
    out = np.empty((phi.size, 3, 3))
    for k, p in enumerate(phi):
        R = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
        out[k] = K @ R @ np.linalg.inv(K)
    return out


def apply_homography(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(T, N, 2) = H_t applied to (T, N, 2) points."""
    h = np.concatenate([points, np.ones(points.shape[:-1] + (1,))], axis=-1) @ np.swapaxes(H, 1, 2)
    return h[..., :2] / h[..., 2:]


@dataclass(frozen=True)
class Degradation:
    """What ``--degrade`` does to each frame (:func:`degrade`).

    ``read_noise`` and ``shot_gain`` make the sensor noise σ(I) = √(read_noise² + shot_gain · I)
    grey levels at brightness I (0–255, Poisson–Gaussian: shot noise grows with the light);
    ``exposure`` is the open-shutter fraction of the frame period (the motion blur is a line of
    exposure · |v| px along the face's motion v, px per frame); ``flicker`` the gain's amplitude
    (1 + flicker · sin(2π k / 23), mains light beating against the frame rate); ``jpeg_quality``
    the OpenCV JPEG quality.
    """

    read_noise: float
    shot_gain: float
    exposure: float
    flicker: float
    jpeg_quality: int


DEGRADATIONS = {
    # the first setting (a well-lit camera): 3 grey levels, half-frame shutter, JPEG 70
    "mild": Degradation(
        read_noise=3.0, shot_gain=0.0, exposure=0.5, flicker=0.06, jpeg_quality=70
    ),
    # a webcam in low light: high analogue gain (read noise 8, σ ≈ 14 grey levels at mid grey),
    # the shutter open the whole frame period, streaming-grade JPEG 50
    "real": Degradation(
        read_noise=8.0, shot_gain=1.0, exposure=1.0, flicker=0.06, jpeg_quality=50
    ),
}
DEFAULT_DEGRADATION = "real"
# ``real`` taken apart (bench.real_video.astronaut_sources): the turn alone, + its blur, +
# flicker, + JPEG 50, every step without sensor noise, so the detector's error in them is a
# function of the frames' geometry alone
ABLATIONS = {
    "turn": Degradation(
        read_noise=0.0, shot_gain=0.0, exposure=0.0, flicker=0.0, jpeg_quality=100
    ),
    "turn+blur": Degradation(0.0, 0.0, 1.0, 0.0, 100),
    "turn+blur+flicker": Degradation(0.0, 0.0, 1.0, 0.06, 100),
    "real-noiseless": Degradation(0.0, 0.0, 1.0, 0.06, 50),
}
DEGRADATIONS.update(ABLATIONS)


def degrade(
    frame: np.ndarray, k: int, speed_px: np.ndarray, rng, level: Degradation
) -> np.ndarray:
    """A camera's damage to frame k (:class:`Degradation`): motion blur along the face's motion
    (a line kernel of exposure · |v| px), flicker, sensor noise, then JPEG compression."""
    import cv2

    length = int(round(level.exposure * float(np.hypot(*speed_px))))
    out = frame.astype(np.float32)
    if length >= 2:
        kernel = np.zeros((length, length), np.float32)
        kernel[length // 2, :] = 1.0 / length
        angle = math.degrees(math.atan2(speed_px[1], speed_px[0]))
        rotation = cv2.getRotationMatrix2D(((length - 1) / 2, (length - 1) / 2), angle, 1.0)
        kernel = cv2.warpAffine(kernel, rotation, (length, length))
        out = cv2.filter2D(out, -1, kernel / max(kernel.sum(), 1e-9))
    out = out * (1 + level.flicker * math.sin(2 * math.pi * k / 23))
    sigma = np.sqrt(level.read_noise**2 + level.shot_gain * np.clip(out, 0, 255))
    out = out + sigma * rng.standard_normal(out.shape)
    frame = np.clip(out, 0, 255).astype(np.uint8)
    ok, jpeg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, level.jpeg_quality])
    return cv2.imdecode(jpeg, cv2.IMREAD_UNCHANGED) if ok else frame


def render(
    image: np.ndarray,
    affine: np.ndarray,
    turns: np.ndarray | None = None,
    truth=None,
    level: Degradation | None = None,
    seed: int = 23,
):
    """Yield (stamp ns, frame) of the warped photograph, 30 fps; with ``turns`` (``--degrade``)
    also turned by H_t and degraded at ``level`` (:func:`degrade`, the speed from ``truth``'s
    centroid; ``seed`` the sensor noise's)."""
    import cv2

    height, width = image.shape[:2]
    rng = np.random.default_rng(seed)
    for k, a in enumerate(affine):
        if turns is None:
            frame = cv2.warpAffine(
                image, a, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
            )
        else:
            full = turns[k] @ np.vstack([a, [0.0, 0.0, 1.0]])
            frame = cv2.warpPerspective(image, full, (width, height), flags=cv2.INTER_LINEAR)
            centre = truth[:, :, :].mean(axis=1)
            speed = centre[k] - centre[max(k - 1, 0)]
            frame = degrade(frame, k, speed, rng, level)
        yield round(k * 1e9 / FPS), frame


def build(
    frames: int = DEFAULT_FRAMES, progress=None, degraded: str | None = None, seed: int = 23
) -> dict:
    """Render and detect the sequence; the arrays of the module docstring (``degraded``: a key of
    :data:`DEGRADATIONS`, turned and damaged as a camera would, :func:`turn_homographies`,
    :func:`degrade`; None: neither; ``seed``: the sensor noise's, so that renders of the same
    motion with different noise give the detector's error an ensemble)."""
    import skimage.data

    from face_filter.detector.mesh import FaceMeshDetector, detect_frames

    image = skimage.data.astronaut()
    with FaceMeshDetector(max_faces=1, static=True) as detector:
        found = detector.detect(image)
    if len(found) != 1:
        raise RuntimeError(f"expected one face in the astronaut photograph, found {len(found)}")
    reference = found[0]
    centre = reference[:, :2].mean(axis=0)
    affine = motion(np.arange(frames), centre)
    truth = apply_affine(affine, reference[:, :2])
    height, width = image.shape[:2]
    turns = None
    if degraded:
        turns = turn_homographies(np.arange(frames), centre, float(width))
        truth = apply_homography(turns, truth)
    inside = (truth >= MARGIN_PX) & (truth <= np.array([width, height]) - 1 - MARGIN_PX)
    level = DEGRADATIONS[degraded] if degraded else None
    frames_iter = render(image, affine, turns, truth, level, seed)
    with FaceMeshDetector(max_faces=1) as detector:
        detections = detect_frames(frames_iter, detector, "astronaut", FPS, progress)
    return {
        "truth_px": truth,
        "affine": affine,
        "in_view": inside.all(axis=(1, 2)),
        "reference_points": reference,
        "detections": detections,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m face_filter.detector.astronaut")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--frames", type=int, default=DEFAULT_FRAMES)
    p.add_argument(
        "--degrade",
        nargs="?",
        const=DEFAULT_DEGRADATION,
        choices=sorted(DEGRADATIONS),
        help="turn the face (±15°) and damage the frames as a camera would (blur, flicker, "
        f"noise, JPEG); LEVEL {' or '.join(sorted(DEGRADATIONS))} (default {DEFAULT_DEGRADATION})",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=23,
        help="the sensor noise's seed with --degrade (default 23): other seeds render the same "
        "motion with other noise",
    )
    args = p.parse_args(argv)
    os.environ.setdefault("GLOG_minloglevel", "2")
    from face_filter.detector.mesh import save_detections

    result = build(args.frames, degraded=args.degrade, seed=args.seed)
    extra = {k: v for k, v in result.items() if k != "detections"}
    save_detections(args.out, result["detections"], **extra)
    return 0


if __name__ == "__main__":
    sys.exit(main())
