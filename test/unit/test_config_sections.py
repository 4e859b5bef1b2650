"""config/face_filter.yaml has one section per node, and each holds exactly that node's
parameters (with /** for what every node shares): no stray or missing names."""

from pathlib import Path

import pytest
import yaml

from face_filter.nodes.evaluator import EVALUATOR_SPECS
from face_filter.nodes.publisher import PUBLISHER_SPECS
from face_filter.pipeline.head_pose import head_pose_params
from face_filter.pipeline.landmarks import landmark_params

CONFIG = Path(__file__).resolve().parents[2] / "config" / "face_filter.yaml"
NODES = {
    "publisher_node": (PUBLISHER_SPECS, set()),
    "ekf_node": (landmark_params("ekf"), set()),
    "ukf_node": (landmark_params("ukf"), set()),
    "filter_node": (landmark_params(None), {"filter_type"}),  # given with -p (comment there)
    "head_pose_node": (head_pose_params(), set()),
    "evaluator_node": (EVALUATOR_SPECS, {"output_dir"}),  # required, no default
}


def _flat(mapping: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in mapping.items():
        if isinstance(value, dict):
            out |= _flat(value, f"{prefix}{key}.")
        else:
            out[f"{prefix}{key}"] = value
    return out


@pytest.mark.parametrize("node", NODES)
def test_each_section_is_its_node_s_parameters_with_their_defaults(node):
    sections = yaml.safe_load(CONFIG.read_text())
    assert set(sections) == {"/**", *NODES}
    shared = _flat(sections["/**"]["ros__parameters"])
    own = _flat(sections[node]["ros__parameters"])
    rows, left_out = NODES[node]
    declared = {row.name: row.default for row in rows}
    assert not set(shared) & set(own)
    assert set(shared) | set(own) == set(declared) - left_out
    for name, value in (shared | own).items():
        assert value == declared[name] and type(value) is type(declared[name]), name


@pytest.mark.parametrize(
    "node, kind", [("ekf_node", "ekf"), ("ukf_node", "ukf"), ("filter_node", "ekf")]
)
def test_the_real_faces_preset_starts_each_landmark_node_without_warnings(node, kind):
    from face_filter.tools.replay import read_params_file, replay_settings

    warnings = []
    values = read_params_file(CONFIG.with_name("real_faces.yaml"), node)
    settings = replay_settings(kind, values, node, warn=warnings.append).settings
    assert warnings == []
    assert settings.config.model == "constant_velocity"
    assert settings.image_depth is not None  # coordinates image_depth, as profile real_faces
