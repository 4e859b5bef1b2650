"""face_filter: EKF/UKF tracking of 3D facial landmarks (Thieu & Melnik) as a ROS 2 package.

Layers (imports only point down): cli -> nodes -> io / experiments -> data -> core.
``core`` and ``data`` are pure numpy and never import rclpy.
"""

__version__ = "0.1.0"
