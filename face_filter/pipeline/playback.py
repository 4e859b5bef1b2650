"""The publisher's step: a sequence's parameters → :class:`Playback` → each frame's messages as CDR
bytes (:class:`~face_filter.pipeline.step.Output`), the offline experiment's streams exactly.

Frame k of loop i: ``landmarks/ground_truth`` (the truth x_k, m) and ``landmarks/measured``
(z_k = x_k + σ_m·ε_k, ε from ``data.noise.gaussian_measurements(..., seed, user, video,
realization=i)``); with ``publish_2d`` also ``landmarks/measured_2d``, the pinhole projections
π(x_k) by the dataset's camera plus pixel noise (``data.noise.pixel_measurements``), FLOAT32
``u``, ``v`` (px). All stamped ``core.tracker.frame_stamps_ns(...)[i·T + k]`` from the playback
start, frame ``frame_id``. The node (``nodes/publisher.py``) waits, paces and publishes.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from face_filter.core.pose.models import project
from face_filter.core.tracker import frame_stamps_ns
from face_filter.data.noise import gaussian_measurements, pixel_measurements
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.data.upna import DatasetError
from face_filter.io.pointcloud_cdr import float32_cloud_cdr, pointcloud2_cdr
from face_filter.pipeline.step import Output

TRUTH_TOPIC = "landmarks/ground_truth"
MEASURED_TOPIC = "landmarks/measured"
MEASURED_2D_TOPIC = "landmarks/measured_2d"
PIXEL_FIELDS = ("u", "v")


class Playback:
    """One sequence of ``values`` (the publisher's parameters: ``dataset``, ``face_model_path``,
    ``user``, ``video``, ``publish_2d``, ``noise_std``, ``pixel_noise_std``, ``seed``, ``fps``,
    ``frame_id``); ValueError, one line naming them, if it cannot be read."""

    def __init__(self, values: Mapping[str, Any]) -> None:
        self.values = dict(values)
        p = self.values
        try:
            db = open_database(p["dataset"], p["face_model_path"] or None)
            self.truth_m = ground_truth_m(db, p["user"], p["video"])
            camera = db.camera() if p["publish_2d"] else None
        except (DatasetError, OSError) as err:
            raise ValueError(
                f"cannot play dataset={p['dataset']!r} user={p['user']} "
                f"video={p['video']} face_model_path={p['face_model_path']!r}: {err}"
            ) from None
        self.root = db.root
        self.truth_px = (
            None
            if camera is None
            else project(self.truth_m, camera.focal_length, camera.principal_point)
        )

    @property
    def n_frames(self) -> int:
        return self.truth_m.shape[0]

    def topics(self) -> tuple[str, ...]:
        """The output topics, in publication order."""
        extra = (MEASURED_2D_TOPIC,) if self.truth_px is not None else ()
        return (TRUTH_TOPIC, MEASURED_TOPIC, *extra)

    def loop(self, loop_index: int, start_ns: int) -> Iterator[tuple[int, tuple[Output, ...]]]:
        """(stamp ns, the frame's outputs) for every frame of loop ``loop_index`` of a playback
        started at ``start_ns`` (module docstring)."""
        p = self.values
        key = (p["seed"], p["user"], p["video"], [loop_index])
        measured_m = gaussian_measurements(self.truth_m, p["noise_std"], *key)[0]
        measured_px = (
            None
            if self.truth_px is None
            else pixel_measurements(self.truth_px, p["pixel_noise_std"], *key)[0]
        )
        n = self.n_frames
        stamps_ns = frame_stamps_ns((loop_index + 1) * n, p["fps"], start_ns)[loop_index * n :]
        frame_id = p["frame_id"]
        for k, stamp_ns in enumerate(int(s) for s in stamps_ns):
            sec, nanosec = divmod(stamp_ns, 1_000_000_000)
            outputs = [
                Output(
                    TRUTH_TOPIC, pointcloud2_cdr(self.truth_m[k], sec, nanosec, frame_id), stamp_ns
                ),
                Output(
                    MEASURED_TOPIC,
                    pointcloud2_cdr(measured_m[k], sec, nanosec, frame_id),
                    stamp_ns,
                ),
            ]
            if measured_px is not None:
                pixels = np.asarray(measured_px[k], dtype="<f4")
                cdr = float32_cloud_cdr(pixels, PIXEL_FIELDS, sec, nanosec, frame_id)
                outputs.append(Output(MEASURED_2D_TOPIC, cdr, stamp_ns))
            yield stamp_ns, tuple(outputs)
