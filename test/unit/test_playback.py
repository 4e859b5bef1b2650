"""pipeline.playback.Playback: the publisher's step gives, frame by frame, the messages
landmarks_to_cloud / pixels_to_cloud build from the offline experiment's own streams."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2

from face_filter.core.pose.models import project
from face_filter.core.tracker import frame_stamps_ns
from face_filter.data.noise import gaussian_measurements, pixel_measurements
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.io.pointcloud import landmarks_to_cloud, pixels_to_cloud
from face_filter.pipeline.playback import Playback

VALUES = {
    "dataset": "",
    "face_model_path": "",
    "user": 1,
    "video": 2,
    "publish_2d": True,
    "noise_std": 0.001,
    "pixel_noise_std": 1.5,
    "seed": 7,
    "fps": 30.0,
    "frame_id": "camera_optical_frame",
}


def test_each_frame_is_the_experiment_s_truth_and_noise_as_the_messages_of_before():
    playback = Playback(VALUES)
    db = open_database()
    truth = ground_truth_m(db, 1, 2)
    camera = db.camera()
    loop = 1  # realization 1: the second loop
    measured = gaussian_measurements(truth, 0.001, 7, 1, 2, [loop])[0]
    pixels = project(truth, camera.focal_length, camera.principal_point)
    measured_px = pixel_measurements(pixels, 1.5, 7, 1, 2, [loop])[0]
    start_ns = 1_700_000_000_000_000_000
    stamps = frame_stamps_ns(2 * len(truth), 30.0, start_ns)[len(truth) :]
    frames = list(playback.loop(loop, start_ns))
    assert len(frames) == playback.n_frames == len(truth)
    assert playback.topics() == (
        "landmarks/ground_truth",
        "landmarks/measured",
        "landmarks/measured_2d",
    )
    for k in (0, 1, len(truth) - 1):
        stamp_ns, outputs = frames[k]
        assert stamp_ns == int(stamps[k]) and all(o.stamp_ns == stamp_ns for o in outputs)
        expected = (
            landmarks_to_cloud(truth[k], stamp_ns, "camera_optical_frame"),
            landmarks_to_cloud(measured[k], stamp_ns, "camera_optical_frame"),
            pixels_to_cloud(measured_px[k], stamp_ns, "camera_optical_frame"),
        )
        assert [o.topic for o in outputs] == list(playback.topics())
        assert [deserialize_message(o.payload, PointCloud2) for o in outputs] == list(expected)


def test_a_sequence_that_cannot_be_read_is_one_line_naming_the_parameters(tmp_path):
    with pytest.raises(ValueError, match=r"cannot play dataset='.*' user=1 video=2"):
        Playback({**VALUES, "dataset": str(tmp_path / "nowhere")})
    assert Playback({**VALUES, "publish_2d": False}).topics()[-1] == "landmarks/measured"
    assert np.isfinite(Playback({**VALUES, "publish_2d": False}).truth_m).all()
