"""Launch the face_filter pipeline on a native ROS 2 Jazzy install.

    ros2 launch face_filter face_filter.launch.py output_dir:=/tmp/face_filter_eval
    ros2 launch face_filter face_filter.launch.py params_file:=my_params.yaml rate_scale:=0.0
    ros2 launch face_filter face_filter.launch.py model:=rigid_head_2d  # head pose from 2D

Starts publisher_node, ekf_node and ukf_node (outputs remapped to landmarks/filtered_ekf and
landmarks/filtered_ukf) and evaluator_node, all with the parameters of
``share/face_filter/config/face_filter.yaml`` (or ``params_file``). The publisher waits until the
three measurement subscribers and the evaluator are matched, plays the sequence once and exits;
stop the rest with Ctrl-C (the evaluator then closes its bag and writes summary.json).

``model`` (default: the parameter file's) sets the landmark filters' model; ``rigid_head_3d`` /
``rigid_head_2d`` start two ``head_pose_node`` instances instead, ``head_pose_ekf`` and
``head_pose_ukf`` (docs/results/POSE.md; the parameter file's ``head_pose_node`` section, with
``filter_type`` and ``model`` set per instance), whose reconstructed landmarks the evaluator
scores like any estimate (``head_pose_ekf``, ``head_pose_ukf`` and their ``/transform``; only
head_pose_ukf broadcasts /tf); with ``rigid_head_2d`` the publisher also emits
``landmarks/measured_2d`` and waits for the two filters there. The per-instance values go in a
generated parameter file keyed by node name, after ``params_file``: rcl prefers a node-name entry
to a ``/**`` one, so a dict (``/**``) could not override the file's node sections.

Every node is a managed node (docs/DESIGN.md › Lifecycle) started with ``autostart`` false as a
launch_ros ``LifecycleNode``: the launch configures each one as it starts and activates it once it
is inactive (``face_filter.launch_actions.managed``), so a node whose parameters are refused stays
unconfigured, says why in one line, and can be configured again from ``ros2 lifecycle set``.
"""

import os
import tempfile

import yaml
from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration

from face_filter.launch_actions import managed as _managed
from launch import LaunchDescription

PACKAGE = "face_filter"


def generate_launch_description() -> LaunchDescription:
    """publisher → ekf_node, ukf_node → evaluator, with the package's parameter file."""
    default_params = os.path.join(
        get_package_share_directory(PACKAGE), "config", "face_filter.yaml"
    )
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "params_file",
                default_value=default_params,
                description="ROS parameter YAML for every node",
            ),
            DeclareLaunchArgument(
                "output_dir",
                default_value="face_filter_eval",
                description="evaluator output folder (bag/, mse.csv, summary.json); "
                "its bag/ must not exist yet",
            ),
            DeclareLaunchArgument(
                "rate_scale",
                default_value="1.0",
                description="publisher playback speed: 1 real time, 0 as fast as acknowledged",
            ),
            DeclareLaunchArgument(
                "model",
                default_value="",
                description="filter nodes' model (static, random_walk, constant_velocity, "
                "rigid_head_3d, rigid_head_2d); empty = the parameter file's",
            ),
            OpaqueFunction(function=_nodes),
        ]
    )


def _node_params_file(entries: dict[str, dict]) -> str:
    """A parameter file with ``{node name: parameters}`` (later on the command line than
    ``params_file``, so these win)."""
    with tempfile.NamedTemporaryFile(
        "w", prefix="face_filter_launch_", suffix=".yaml", delete=False
    ) as handle:
        yaml.safe_dump(
            {name: {"ros__parameters": values} for name, values in entries.items()}, handle
        )
    return handle.name


def _nodes(context) -> list:
    """The four nodes and their lifecycle actions, with the ``model`` argument applied (module
    docstring)."""
    params_file = LaunchConfiguration("params_file")
    output_dir = LaunchConfiguration("output_dir")
    rate_scale = LaunchConfiguration("rate_scale")
    model = LaunchConfiguration("model").perform(context)
    pose = model in ("rigid_head_3d", "rigid_head_2d")
    waits = {"wait_for_subscribers": 1, "wait_for_measured_subscribers": 3}
    if model == "rigid_head_2d":
        waits = {
            "wait_for_subscribers": 1,
            "wait_for_measured_subscribers": 1,
            "publish_2d": True,
            "wait_for_measured_2d_subscribers": 2,
        }
    estimate_topics = ["landmarks/filtered_ekf", "landmarks/filtered_ukf"]
    if pose:
        with open(params_file.perform(context)) as handle:
            head_pose = yaml.safe_load(handle)
        section = head_pose.get("head_pose_node", {}).get("ros__parameters", {})
        overrides = _node_params_file(
            {
                f"head_pose_{kind}": {
                    **section,
                    "model": model,
                    "filter_type": kind,
                    "broadcast_tf": kind == "ukf",  # one /tf source for face_<id>
                }
                for kind in ("ekf", "ukf")
            }
        )
        filters = [
            _managed(
                package=PACKAGE,
                executable="head_pose_node",
                name=f"head_pose_{kind}",
                output="screen",
                parameters=[params_file, overrides],
                remappings=[
                    ("landmarks/filtered", f"landmarks/filtered_{kind}"),
                    ("head_pose", f"head_pose_{kind}"),
                    ("head_pose/transform", f"head_pose_{kind}/transform"),
                ],
            )
            for kind in ("ekf", "ukf")
        ]
    else:
        overrides = _node_params_file(
            {name: {"model": model} for name in ("ekf_node", "ukf_node")} if model else {}
        )
        filters = [
            _managed(
                package=PACKAGE,
                executable=f"{kind}_node",
                name=f"{kind}_node",
                output="screen",
                parameters=[params_file, overrides],
                remappings=[("landmarks/filtered", f"landmarks/filtered_{kind}")],
            )
            for kind in ("ekf", "ukf")
        ]
    return [
        *_managed(
            package=PACKAGE,
            executable="evaluator_node",
            name="evaluator_node",
            output="screen",
            parameters=[
                params_file,
                _node_params_file({"evaluator_node": {"estimate_topics": estimate_topics}}),
                {"output_dir": output_dir},
            ],
        ),
        *(action for actions in filters for action in actions),
        *_managed(
            package=PACKAGE,
            executable="publisher_node",
            name="publisher_node",
            output="screen",
            parameters=[
                params_file,
                _node_params_file(
                    {"publisher_node": {**waits, "rate_scale": float(rate_scale.perform(context))}}
                ),
            ],
        ),
    ]
