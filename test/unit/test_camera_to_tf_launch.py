"""launch/camera_to_tf.launch.py with stand-ins for launch and launch_ros (not installable in the
venv): the nodes and parameters of each face source, each a managed node the launch configures
and activates, the camera_info beside the image topic, and one publisher of /humans/faces/tracked
per variant (the detector, or hri_face_detect)."""

from __future__ import annotations

import pytest
from launch_stubs import load_launch_file, managed_nodes


@pytest.fixture
def launch_module(monkeypatch):
    return load_launch_file(monkeypatch, "camera_to_tf.launch.py")


def _context(**values) -> dict:
    return {"params_file": "x.yaml", "image_topic": "/camera/image_raw", **values}


def test_the_detector_variant_reads_the_camera_beside_its_images(launch_module):
    description = launch_module.generate_launch_description()
    defaults = {a.args[0]: a.kwargs.get("default_value") for a in description.args[0][:-1]}
    assert defaults["image_topic"] == "/camera/image_raw"
    assert defaults["params_file"] == "/share/face_filter/config/real_faces.yaml"
    nodes = managed_nodes(
        launch_module._nodes(
            _context(image_topic="/head/color/image_raw", face_source="landmark_detector")
        )
    )
    detector, pose = (n.kwargs for n in nodes)
    assert detector["executable"] == "landmark_detector_node"
    assert detector["parameters"] == [
        {"source": "topic", "image_topic": "/head/color/image_raw"},
        {"autostart": False},
    ]
    assert pose["executable"] == "head_pose_node"
    values = pose["parameters"][1]
    assert values == {
        "model": "rigid_head_2d",
        "camera.info_topic": "/head/color/camera_info",
        "face_id_source": "namespace",
    }
    assert not any(k.startswith("hri.") for k in values)  # the detector lists the faces


def test_the_hri_variant_follows_hri_face_detect(launch_module):
    nodes = managed_nodes(launch_module._nodes(_context(face_source="hri_face_detect")))
    assert [n.kwargs["executable"] for n in nodes] == ["head_pose_node"]
    values = nodes[0].kwargs["parameters"][1]
    assert values["hri.input"] is True and values["hri.frame_prefix"] == "filtered_"
    assert values["camera.info_topic"] == "/camera/camera_info"
    assert "hri.publish_tracked" not in values  # hri_face_detect publishes the tracked list


@pytest.mark.parametrize(
    ("image", "info"),
    [("/camera/image_raw", "/camera/camera_info"), ("image", "camera_info")],
)
def test_the_launch_file_names_camera_info_as_the_detector_does(launch_module, image, info):
    from face_filter.nodes.detector_support import camera_info_topic_of

    assert launch_module.camera_info_topic(image) == camera_info_topic_of(image) == info
