# Parameters for real faces from MediaPipe (face-filter detect, landmark_detector_node), measured in
# docs/results/REAL_VIDEO.md (jitter against lag): the constant-velocity model beat the default
# random walk on every clip (less jitter at less lag), and sigma_a = 0.1 m/s^2, tuned on one clip,
# cut the jitter to 0.12-0.13 x raw at 20-25 ms lag on the other two. The nodes' defaults stay the
# paper's random walk. Use: --ros-args --params-file config/real_faces.yaml, or
# face-filter replay ... --params-file config/real_faces.yaml.
# head_pose_node: PROFILES['real_faces']['head_pose'] (face_filter/pipeline/profiles.py, the one
# place these values live; this section repeats them for a params file): R carries the rigid mean
# face's misfit on real faces (6-8.5 px RMS; the landmarks' white noise is 0.3-1.2 px), which
# brings head_pose's mean NIS per degree of freedom to 0.95-1.18 on the shared clips
# (docs/results/REAL_VIDEO.md, "Head pose on real faces").
ekf_node:
  ros__parameters:
    model: constant_velocity
    acceleration_noise_std: 0.1
ukf_node:
  ros__parameters:
    model: constant_velocity
    acceleration_noise_std: 0.1
filter_node:
  ros__parameters:
    model: constant_velocity
    acceleration_noise_std: 0.1
head_pose_node:
  ros__parameters:
    pose.pixel_noise_std: 8.0
    pose.acceleration_noise_std: 0.1
    pose.angular_acceleration_noise_std: 0.3
