"""The real-face head-pose defaults: one set of values (pipeline.profiles), repeated by
config/real_faces.yaml, each a head_pose_node parameter in its range."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from face_filter.data.face_model import mean_face_model
from face_filter.data.sequence import open_database
from face_filter.pipeline.head_pose import head_pose_params, head_pose_settings, load_face_model
from face_filter.pipeline.profiles import profile_values

CONFIG = Path(__file__).resolve().parents[2] / "config" / "real_faces.yaml"


def test_real_faces_head_pose_values_are_pose_parameters_in_range():
    values = profile_values("real_faces", "head_pose")
    rows = {row.name: row for row in head_pose_params()}
    noise = {
        "pose.pixel_noise_std",
        "pose.measurement_noise_std",
        "pose.acceleration_noise_std",
        "pose.angular_acceleration_noise_std",
    }
    assert set(values) == noise | {"face_model.source"}
    for name in noise:
        value, row = values[name], rows[name]
        assert type(value) is type(row.default) and row.low <= value <= row.high, name
        assert not row.read_only, name  # they change live, as the pose noise does
    config = head_pose_settings({"model": "rigid_head_2d", **values}).config
    assert config.pixel_noise_std == values["pose.pixel_noise_std"]
    assert config.measurement_noise_std == values["pose.measurement_noise_std"]
    assert config.acceleration_noise_std == values["pose.acceleration_noise_std"]
    assert config.angular_acceleration_noise_std == (values["pose.angular_acceleration_noise_std"])
    assert profile_values("paper", "head_pose") == {}  # the reproduction keeps the table's


def test_real_faces_face_model_is_the_mean_face_paper_keeps_the_synthetic_user():
    real = head_pose_settings(
        {"model": "rigid_head_2d", **profile_values("real_faces", "head_pose")}
    )
    assert real.face_model.source == "mean"
    np.testing.assert_array_equal(load_face_model(real), mean_face_model() / 1000.0)
    paper = head_pose_settings({"model": "rigid_head_2d"})  # the table: the reproduction's model
    assert paper.face_model.source == "dataset" and paper.face_model.user == 1
    np.testing.assert_allclose(
        load_face_model(paper), open_database("").face_model(1) / 1000.0, rtol=0, atol=0
    )
    assert not np.allclose(load_face_model(paper), load_face_model(real), atol=1e-3)


def test_the_params_file_repeats_the_profile():
    section = yaml.safe_load(CONFIG.read_text())["head_pose_node"]["ros__parameters"]
    assert section == profile_values("real_faces", "head_pose")
