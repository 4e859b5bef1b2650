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
        "pose.relative_noise_std",
        "pose.depth_noise_per_m",
        "pose.acceleration_noise_std",
        "pose.angular_acceleration_noise_std",
    }
    assert set(values) == noise | {"face_model.source", "pose.noise_scale"}
    for name in noise:
        value, row = values[name], rows[name]
        assert type(value) is type(row.default) and row.low <= value <= row.high, name
        assert not row.read_only, name  # they change live, as the pose noise does
    config = head_pose_settings({"model": "rigid_head_2d", **values}).config
    assert config.pixel_noise_std == values["pose.pixel_noise_std"]
    assert config.measurement_noise_std == values["pose.measurement_noise_std"]
    assert config.acceleration_noise_std == values["pose.acceleration_noise_std"]
    assert config.angular_acceleration_noise_std == (values["pose.angular_acceleration_noise_std"])
    assert config.noise_scale == "face_size"  # R from the face's measured size (REAL_VIDEO.md)
    assert config.relative_noise_std == values["pose.relative_noise_std"]
    assert config.depth_noise_per_m == values["pose.depth_noise_per_m"]
    assert head_pose_settings({}).config.noise_scale == "fixed"  # the paper's constant R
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


def test_replay_of_a_detect_bag_without_params_file_runs_the_face_size_noise():
    """``face-filter replay BAG --filter ekf -p model:=rigid_head_2d`` on a detect bag's face
    topic (no params file) builds the real_faces profile's R from the face's size; the synthetic
    publisher's topic keeps the paper's fixed R."""
    from face_filter.tools.replay import replay_settings

    detect = replay_settings(
        "ekf",
        {"model": "rigid_head_2d"},
        "head_pose_node",
        measured_topic="/humans/faces/f00000/landmarks/measured_2d",
    )
    config, values = detect.settings.config, profile_values("real_faces", "head_pose")
    assert detect.profile.name == "real_faces"
    assert (config.noise_scale, config.relative_noise_std, config.pixel_noise_std) == (
        "face_size",
        values["pose.relative_noise_std"],
        values["pose.pixel_noise_std"],
    )
    assert config.angular_acceleration_noise_std == values["pose.angular_acceleration_noise_std"]
    paper = replay_settings("ekf", {"model": "rigid_head_2d"}, "head_pose_node")
    assert paper.profile.name == "paper" and paper.settings.config.noise_scale == "fixed"
    assert paper.settings.config.pixel_noise_std == 1.0
