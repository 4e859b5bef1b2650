"""Launch the face_filter pipeline on a native ROS 2 Jazzy install.

    ros2 launch face_filter face_filter.launch.py output_dir:=/tmp/face_filter_eval
    ros2 launch face_filter face_filter.launch.py params_file:=my_params.yaml rate_scale:=0.0

Starts publisher_node, ekf_node and ukf_node (outputs remapped to landmarks/filtered_ekf and
landmarks/filtered_ukf) and evaluator_node, all with the parameters of
``share/face_filter/config/face_filter.yaml`` (or ``params_file``). The publisher waits until the
three measurement subscribers and the evaluator are matched, plays the sequence once and exits;
stop the rest with Ctrl-C (the evaluator then closes its bag and writes summary.json).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = "face_filter"


def generate_launch_description() -> LaunchDescription:
    """publisher → ekf_node, ukf_node → evaluator, with the package's parameter file."""
    default_params = os.path.join(get_package_share_directory(PACKAGE), "config", "face_filter.yaml")
    params_file = LaunchConfiguration("params_file")
    output_dir = LaunchConfiguration("output_dir")
    rate_scale = LaunchConfiguration("rate_scale")
    estimate_topics = ["landmarks/filtered_ekf", "landmarks/filtered_ukf"]
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS parameter YAML for every node"),
        DeclareLaunchArgument("output_dir", default_value="face_filter_eval",
                              description="evaluator output folder (bag/, mse.csv, summary.json); "
                                          "its bag/ must not exist yet"),
        DeclareLaunchArgument("rate_scale", default_value="1.0",
                              description="publisher playback speed: 1 real time, 0 as fast as acknowledged"),
        Node(package=PACKAGE, executable="evaluator_node", name="evaluator_node", output="screen",
             parameters=[params_file, {"output_dir": output_dir, "estimate_topics": estimate_topics}]),
        Node(package=PACKAGE, executable="ekf_node", name="ekf_node", output="screen",
             parameters=[params_file], remappings=[("landmarks/filtered", "landmarks/filtered_ekf")]),
        Node(package=PACKAGE, executable="ukf_node", name="ukf_node", output="screen",
             parameters=[params_file], remappings=[("landmarks/filtered", "landmarks/filtered_ukf")]),
        Node(package=PACKAGE, executable="publisher_node", name="publisher_node", output="screen",
             parameters=[params_file, {"rate_scale": ParameterValue(rate_scale, value_type=float),
                                       "wait_for_subscribers": 1, "wait_for_measured_subscribers": 3}]),
    ])
