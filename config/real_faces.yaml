# Parameters for real faces from MediaPipe (face-filter detect, landmark_detector_node), measured in
# docs/results/REAL_VIDEO.md (the jitter-latency frontier, bench/real_video/frontier.py): the
# landmarks filtered in image coordinates with one depth for the face fused from the measured depths
# and the face's image size, noise estimated from the stream (coordinates: image_depth), the image
# coordinates as a rigid head plus slow per-landmark offsets (image_model: rigid_offsets). This is
# what profile real_faces sets, which 'auto' picks on topics under /humans/faces: the file is for a
# filter whose input is elsewhere (-p profile:=real_faces does the same). The paper's reproduction
# keeps the tables' defaults (profile paper). Use: --ros-args --params-file config/real_faces.yaml,
# or face-filter replay ... --params-file config/real_faces.yaml.
ekf_node:
  ros__parameters:
    model: constant_velocity
    coordinates: image_depth
    image_depth.image_model: rigid_offsets
    image_depth.image_acceleration_std: 0.8
    image_depth.depth_acceleration_std: 0.4
ukf_node:
  ros__parameters:
    model: constant_velocity
    coordinates: image_depth
    image_depth.image_model: rigid_offsets
    image_depth.image_acceleration_std: 0.8
    image_depth.depth_acceleration_std: 0.4
filter_node:
  ros__parameters:
    model: constant_velocity
    coordinates: image_depth
    image_depth.image_model: rigid_offsets
    image_depth.image_acceleration_std: 0.8
    image_depth.depth_acceleration_std: 0.4
# head_pose_node: PROFILES['real_faces']['head_pose'] (face_filter/pipeline/profiles.py, the one
# place these values live; this section repeats them for a params file): the layout's mean face;
# R follows the face's size (noise_scale face_size): 2D sigma^2 = 0.5^2 + (0.08 s)^2 px^2, s the
# landmarks' RMS radius (the rigid mean face misses a real face by ~8 % of its size), 3D sigma_m
# 5 mm per point plus a common depth error of 0.04 x depth (m) relative; the process noise is the
# least lag at rotation jitter <= 0.25 x the per-frame fit's with NIS/dof in [0.7, 1.4]
# (docs/results/REAL_VIDEO.md, "Head pose on real faces").
head_pose_node:
  ros__parameters:
    face_model.source: mean
    pose.noise_scale: face_size
    pose.relative_noise_std: 0.08
    pose.pixel_noise_std: 0.5
    pose.depth_noise_per_m: 0.04
    pose.measurement_noise_std: 0.005
    pose.acceleration_noise_std: 1.0
    pose.angular_acceleration_noise_std: 4.0
