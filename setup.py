"""ament_python set-up of face_filter: pip (`pip install -e .`) and colcon both build from this."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "face_filter"

# Executables `ros2 run face_filter <name>` finds under <prefix>/lib/face_filter (see setup.cfg).
NODE_SCRIPTS = [
    "publisher_node = face_filter.nodes.publisher:main",
    "filter_node = face_filter.nodes.filter_node:main",
    "ekf_node = face_filter.nodes.filter_node:main_ekf",
    "ukf_node = face_filter.nodes.filter_node:main_ukf",
    "head_pose_node = face_filter.nodes.head_pose_node:main",
    "evaluator_node = face_filter.nodes.evaluator:main",
    "landmark_detector_node = face_filter.nodes.landmark_detector_node:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*"]),
    # the pose kernels built ahead of time by `make venv` (core/pose/kernel_aot.py), when built
    package_data={"face_filter.core.pose": ["_pose_kernel_aot*.so", "_pose_kernel_aot.sha256"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="face_filter maintainers",
    maintainer_email="face-filter@example.com",
    description="EKF/UKF tracking of 3D facial landmarks and head pose for ROS 2 Jazzy.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": ["face-filter = face_filter.cli:main"] + NODE_SCRIPTS,
    },
)
