"""The real-face head-pose defaults: one set of values (pipeline.profiles), repeated by
config/real_faces.yaml, each a head_pose_node parameter in its range."""

from __future__ import annotations

from pathlib import Path

import yaml

from face_filter.pipeline.head_pose import head_pose_params, head_pose_settings
from face_filter.pipeline.profiles import profile_values

CONFIG = Path(__file__).resolve().parents[2] / "config" / "real_faces.yaml"


def test_real_faces_head_pose_values_are_pose_parameters_in_range():
    values = profile_values("real_faces", "head_pose")
    rows = {row.name: row for row in head_pose_params()}
    assert set(values) == {
        "pose.pixel_noise_std",
        "pose.acceleration_noise_std",
        "pose.angular_acceleration_noise_std",
    }
    for name, value in values.items():
        row = rows[name]
        assert type(value) is type(row.default) and row.low <= value <= row.high, name
        assert not row.read_only, name  # they change live, as the pose noise does
    config = head_pose_settings({"model": "rigid_head_2d", **values}).config
    assert config.pixel_noise_std == values["pose.pixel_noise_std"]
    assert config.acceleration_noise_std == values["pose.acceleration_noise_std"]
    assert config.angular_acceleration_noise_std == (values["pose.angular_acceleration_noise_std"])
    assert profile_values("paper", "head_pose") == {}  # the reproduction keeps the table's


def test_the_params_file_repeats_the_profile():
    section = yaml.safe_load(CONFIG.read_text())["head_pose_node"]["ros__parameters"]
    assert section == profile_values("real_faces", "head_pose")
