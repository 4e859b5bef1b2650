"""From a camera to REP-155 frames on /tf (README, "From a camera to /tf").

    ros2 launch face_filter camera_to_tf.launch.py                          # /camera/image_raw
    ros2 launch face_filter camera_to_tf.launch.py image_topic:=/head_camera/color/image_raw
    ros2 launch face_filter camera_to_tf.launch.py face_source:=hri_face_detect

The camera is named by its image topic; its CameraInfo is the sibling ``camera_info`` topic
(image_transport's convention), which both nodes read: no intrinsics to give.

- ``face_source:=landmark_detector`` (default): ``landmark_detector_node`` (``source:=topic``:
  MediaPipe's face mesh on the camera's images, best-effort subscription, newest frame wins) →
  ``/humans/faces/<id>/landmarks/measured_2d`` and ``/humans/faces/tracked`` →
  ``head_pose_node`` (``rigid_head_2d``, ``face_id_source:=namespace``) → ``face_<id>``,
  ``gaze_<id>`` on /tf. The detector alone publishes ``/humans/faces/tracked``.
- ``face_source:=hri_face_detect``: only ``head_pose_node``, following ROS4HRI's hri_face_detect
  (start it yourself, remapped onto the same camera; it publishes ``/humans/faces/tracked`` and
  its own ``face_<id>``, so face_filter's frames are ``filtered_face_<id>``).

Both nodes are managed nodes started with ``autostart`` false as launch_ros ``LifecycleNode``s,
configured by the launch as they start and activated once inactive
(``face_filter.launch_actions.managed``; docs/DESIGN.md › Lifecycle), as in face_filter.launch.py.

head_pose_node reads the real-face values of ``config/real_faces.yaml`` (its ``head_pose_node``
section: ``PROFILES['real_faces']['head_pose']``).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration

from face_filter.launch_actions import managed
from face_filter.nodes.detector_support import camera_info_topic_of as camera_info_topic
from launch import LaunchDescription

PACKAGE = "face_filter"
FACE_SOURCES = ("landmark_detector", "hri_face_detect")


def generate_launch_description() -> LaunchDescription:
    real_faces = os.path.join(get_package_share_directory(PACKAGE), "config", "real_faces.yaml")
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "image_topic",
                default_value="/camera/image_raw",
                description="the camera's sensor_msgs/Image topic; its camera_info is beside it",
            ),
            DeclareLaunchArgument(
                "face_source",
                default_value="landmark_detector",
                choices=list(FACE_SOURCES),
                description="who finds the faces: face_filter's landmark_detector_node or "
                "ROS4HRI's hri_face_detect (started separately)",
            ),
            DeclareLaunchArgument(
                "params_file",
                default_value=real_faces,
                description="head_pose_node's parameters (its head_pose_node section)",
            ),
            OpaqueFunction(function=_nodes),
        ]
    )


def _nodes(context) -> list:
    image_topic = LaunchConfiguration("image_topic").perform(context)
    face_source = LaunchConfiguration("face_source").perform(context)
    params_file = LaunchConfiguration("params_file")
    pose = {"model": "rigid_head_2d", "camera.info_topic": camera_info_topic(image_topic)}
    if face_source == "hri_face_detect":
        pose.update({"hri.input": True, "hri.frame_prefix": "filtered_", "hri.rep155_pose": True})
        return _head_pose(params_file, pose)
    pose["face_id_source"] = "namespace"
    detector = managed(
        package=PACKAGE,
        executable="landmark_detector_node",
        name="landmark_detector_node",
        output="screen",
        parameters=[{"source": "topic", "image_topic": image_topic}],
    )
    return [*detector, *_head_pose(params_file, pose)]


def _head_pose(params_file, values: dict) -> list:
    return managed(
        package=PACKAGE,
        executable="head_pose_node",
        name="head_pose_node",
        output="screen",
        parameters=[params_file, values],
    )
