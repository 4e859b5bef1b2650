# Parameters for real faces from MediaPipe (face-filter detect, landmark_detector_node), measured in
# docs/results/REAL_VIDEO.md (the jitter-latency frontier, bench/real_video/frontier.py): the
# landmarks filtered in image coordinates with one depth for the face fused from the measured depths
# and the face's image size, noise estimated from the stream (coordinates: image_depth). This is
# what profile real_faces sets, which 'auto' picks on topics under /humans/faces: the file is for a
# filter whose input is elsewhere (-p profile:=real_faces does the same). The paper's reproduction
# keeps the tables' defaults (profile paper). Use: --ros-args --params-file config/real_faces.yaml,
# or face-filter replay ... --params-file config/real_faces.yaml.
ekf_node:
  ros__parameters:
    model: constant_velocity
    coordinates: image_depth
ukf_node:
  ros__parameters:
    model: constant_velocity
    coordinates: image_depth
filter_node:
  ros__parameters:
    model: constant_velocity
    coordinates: image_depth
