# face_filter: ROS 2 parameters of every node, one section per node name (as robot_localization's
# params/ekf.yaml). SI units: m, s; pixels px. Generated from the nodes' parameter tables
# (face_filter/pipeline, face_filter/nodes); values shown are the defaults.
#
#   ros2 run face_filter ukf_node --ros-args --params-file config/face_filter.yaml
#   ros2 launch face_filter face_filter.launch.py            (uses the installed copy of this file)
#
# rcl prefers a node-name entry over `-p name:=value` given on the same command line: to change
# one value of this file from the command line, use `-p ukf_node:name:=value` or a second
# --params-file. Floats need a decimal point (0.0, 1.0e-06): an integer where a float is expected
# is a start-up error. Every node exits at start-up with a one-line error naming the parameter and
# its allowed values when a value is invalid, and warns in one line about parameters it does not
# declare. "read-only" parameters are fixed at start-up; the others change live with
# `ros2 param set`, and an invalid value is rejected with the reason.
#
# The publisher's added noise is `noise_std` (m) and `pixel_noise_std` (px), its face model file
# `face_model_path`; a filter's `measurement_noise_std` is its R = sigma_m^2 I, and
# head_pose_node's face model comes from `face_model.*`, `dataset`, `user`.
#
# Every value here is the paper's (profile 'paper'): a filter given this file runs the paper's
# settings even on real faces, since a value in a file is the user's and wins over `profile`.
# Without a file, profile 'auto' picks the real-face defaults on real-face input (README).


/**:
  ros__parameters:
    # every node: QoS of its landmark topics (and evaluation/mse)
    # QoS reliability of the landmark topics: 'reliable' (a replay loses nothing) or 'best_effort' (sensor-data style) (reliable | best_effort; read-only)
    qos_reliability: reliable
    # QoS KEEP_LAST history depth of the landmark topics, messages ([1, 100000]; read-only)
    qos_depth: 100

publisher_node:
  ros__parameters:
    # UPNA-layout root folder; empty = the embedded synthetic database (read-only)
    dataset: ""
    # User number (1-based) ([1, 99]; read-only)
    user: 1
    # Video number (1-based) ([1, 99]; read-only)
    video: 1
    # Path of a 54x3 face model file (mm) replacing the user's; empty = none (read-only)
    face_model_path: ""
    # Frame rate of the sequence, Hz; stamps are start + k/fps ([0.1, 10000.0]; read-only)
    fps: 30.0
    # Playback speed: 1 = real time, k = k times faster, 0 = as fast as acknowledged delivery allows ([0.0, 1000.0]; read-only)
    rate_scale: 1.0
    # Replay forever (noise realization = loop index); otherwise exit after the last frame (read-only)
    loop: false
    # sigma_m of the Gaussian noise added to landmarks/measured, m ([0.0, 1.0]; read-only)
    noise_std: 0.001
    # Noise seed (same seed and sigma_m, same noise as the offline experiment) ([0, 2147483647]; read-only)
    seed: 0
    # Start only once each topic has this many matched subscribers ([0, 1000]; read-only)
    wait_for_subscribers: 0
    # rate_scale 0 with no wait_for_* set: how long to wait for a first subscriber of landmarks/measured (frames are paced by its acknowledgements; without one they would all go to nobody) before exiting with an error, s; 0 = forever ([0.0, 1000000.0]; read-only)
    subscriber_timeout_s: 30.0
    # Start only once landmarks/measured has at least this many matched subscribers ([0, 1000]; read-only)
    wait_for_measured_subscribers: 0
    # Also publish landmarks/measured_2d: pinhole projections (u, v, px) of the true landmarks with the dataset's Camera_parameters.mat, plus pixel noise (read-only)
    publish_2d: false
    # sigma_px of the Gaussian noise added to landmarks/measured_2d, px (same seed, same noise as the pose2d experiment) ([0.0, 100.0]; read-only)
    pixel_noise_std: 1.0
    # With publish_2d: start only once landmarks/measured_2d has at least this many matched subscribers ([0, 1000]; read-only)
    wait_for_measured_2d_subscribers: 0
    # header.frame_id of every topic (read-only)
    frame_id: camera_optical_frame

ekf_node:
  ros__parameters:
    # Filter: 'ekf', 'ukf', 'hybrid' (EKF or UKF step per frame from the NIS) or 'one_euro' (One Euro low-pass, no covariance); preset by ekf_node / ukf_node (ekf | ukf | hybrid | one_euro; read-only)
    filter_type: ekf
    # Defaults for the input: 'paper' (the reproduction's table defaults), 'real_faces' (measured on MediaPipe faces, docs/results/REAL_VIDEO.md) or 'auto' (real_faces when the input comes from per-face topics under /humans/faces, face_id_source 'namespace' or hri.input; paper otherwise); a value the user sets always wins (auto | paper | real_faces; read-only)
    profile: auto
    # Per-landmark motion model (the rigid-head pose models run in head_pose_node) (static | random_walk | constant_velocity; read-only)
    model: random_walk
    # 'fast' (batched per-landmark filters) or 'reference' (filterpy full state, slow) (fast | reference; read-only)
    implementation: fast
    # Landmarks per message (points per cloud) ([1, 100000]; read-only)
    n_landmarks: 54
    # Fixed time step, s; 0 = from header stamps ([0.0, 10.0])
    dt: 0.0
    # A stamp older than the last one by more than this resets the filter, s ([0.001, 1000000.0])
    reset_jump_s: 1.0
    # A stamp newer than the last one by more than this re-initialises the filter instead of extrapolating across the gap, s; 0 = never ([0.0, 1000000.0])
    max_gap_s: 0.0
    # sigma_m, measurement noise std, m (R = sigma_m^2 I) ([0.0, 1.0])
    measurement_noise_std: 0.001
    # sigma_w, process noise std, m ([0.0, 1.0])
    process_noise_std: 0.0005
    # sigma_v, velocity noise std, m/s (random_walk: Q = (sigma_v^2 dt^2 + sigma_w^2) I; constant_velocity: initial velocity std) ([0.0, 100.0])
    velocity_noise_std: 0.05
    # sigma_a, white acceleration std, m/s^2 (constant_velocity only) ([0.0, 1000.0])
    acceleration_noise_std: 1.0
    # p0, initial position covariance P0 = p0 I, m^2 (used at the next (re)initialisation) ([0.0, 1.0])
    initial_covariance: 1.0e-06
    # Merwe sigma-point spread alpha (UKF only) ([1e-06, 1.0])
    ukf.alpha: 0.001
    # Merwe prior-knowledge parameter beta (UKF only; 2 = Gaussian) ([0.0, 10.0])
    ukf.beta: 2.0
    # Merwe secondary scaling kappa (UKF only) ([-2.0, 100.0])
    ukf.kappa: 0.0
    # UKF takes sqrt((n+lambda)(P + floor I)); keeps it defined when P -> 0, m^2 ([0.0, 0.001])
    ukf.sqrt_floor: 1.0e-15
    # Per-landmark Mahalanobis gate as a chi-square PROBABILITY with 3 dof, not sigmas: a landmark with d^2 = sum y^2/S > chi2_3^-1(p) is rejected (p = 0.997: d^2 > 13.9; 0.9999: 21.1); 0 = off. robot_localization's *_rejection_threshold is in sigmas (use gating.sigmas) ([0.0, 0.999999]; read-only)
    gating.probability: 0.0
    # The same gate in robot_localization's unit: reject when d^2 > n^2, n in sigmas, i.e. p = P(chi2_3 <= n^2) (3 sigmas = p 0.971, not 0.997); 0 = off ([0.0, 5.0]; read-only)
    gating.sigmas: 0.0
    # A landmark rejected this many frames in a row restarts from the measurement, frames ([1, 1000]; read-only)
    gating.reacquire_frames: 3
    # No gating in a frame where more than this fraction of the tracked landmarks, and more than one, fail (a manoeuvre, not outliers), in (0, 1] ([0.001, 1.0]; read-only)
    gating.max_fraction: 0.2
    # Huber IRLS update: landmarks whose RMS per-axis residual exceeds k sigma_m get R/w, w = k/e; k in sigmas; 0 = off (1.5 measured in docs/results/ROBUSTNESS.md) ([0.0, 100.0]; read-only)
    robust.huber_k: 0.0
    # Huber IRLS iterations per update ([1, 100]; read-only)
    robust.iterations: 3
    # Innovation-based adaptive R/Q: forgetting factor lambda per frame (memory ~ 1/lambda frames); 0 = off; needs implementation 'fast' ([0.0, 1.0]; read-only)
    adaptive.forgetting: 0.0
    # Adaptive R-hat is at least this times sigma_m^2, dimensionless ([1e-06, 1000000.0]; read-only)
    adaptive.r_min_scale: 0.1
    # Adaptive Q: the prior covariance is inflated by at most this factor, dimensionless ([1.0, 1000000.0]; read-only)
    adaptive.max_inflation: 100.0
    # hybrid only: take the EKF step when the prior's mean NIS per degree of freedom exceeds this (1 = consistent), dimensionless ([1e-06, 1000000.0])
    hybrid.switch_to_ekf_nis: 2.0
    # hybrid only: back to the UKF step when the mean NIS per dof falls below this (the band between the two is the hysteresis), dimensionless ([1e-06, 1000000.0])
    hybrid.switch_to_ukf_nis: 1.3
    # one_euro only: cutoff frequency at rest, Hz (lower = smoother, more lag) ([1e-06, 10000.0])
    one_euro.min_cutoff: 1.0
    # one_euro only: cutoff increase with speed, Hz per (m/s), or per (face size/s) with one_euro.scale_by_face_size (higher = less lag when moving) ([0.0, 1000000.0])
    one_euro.beta: 0.0
    # one_euro only: cutoff of the speed estimate's low-pass, Hz ([1e-06, 10000.0])
    one_euro.d_cutoff: 1.0
    # one_euro only: MediaPipe-style speed in face sizes/s (face size = mean of the cloud's x and y extents), so one beta fits near and far faces
    one_euro.scale_by_face_size: false
    # What the filter runs on: 'cartesian' (x, y, z of each landmark, the model above) or 'image_depth' (x/z, y/z of each landmark, one depth for the face fused from the measured depths and the face's image size, and each landmark's relief; noise estimated from the stream; constant velocity; docs/results/REAL_VIDEO.md); one_euro ignores it (cartesian | image_depth; read-only)
    coordinates: cartesian
    # image_depth: answer each measurement L frames later with the fixed-lag RTS smoother over those frames (the estimate keeps the stamp of the measurement it answers and is published L frames after it); 0 = the causal filter, frames ([0, 10]; read-only)
    fixed_lag_frames: 0
    # image_depth: white acceleration std of x/z and y/z, 1/s^2 ([1e-06, 10000.0])
    image_depth.image_acceleration_std: 0.5
    # image_depth: white acceleration std of the face's depth, m/s^2 ([1e-06, 10000.0])
    image_depth.depth_acceleration_std: 0.2
    # image_depth: white acceleration std of each landmark's relief (depth less the face's), m/s^2 ([1e-06, 10000.0])
    image_depth.relief_acceleration_std: 0.01
    # image_depth: memory of the face's size in metres (depth x image size), which turns the image size into a depth, s ([0.001, 10000.0])
    image_depth.scale_time_constant_s: 3.0
    # image_depth: memory of the measurement noise estimated from the stream, s ([0.001, 10000.0])
    image_depth.noise_time_constant_s: 3.0
    # image_depth: the image coordinates are published extrapolated this far along their velocity (offsets the filter's delay; 0 = off; not with fixed_lag_frames > 0), s ([0.0, 1.0])
    image_depth.lead_s: 0.0
    # image_depth: how x/z, y/z move: 'per_landmark' (a constant-velocity filter per coordinate, white acceleration image_acceleration_std) or 'rigid_offsets' (a rigid head plus slowly changing per-landmark offsets: image_acceleration_std on the 6-DoF motion's span, deformation_acceleration_std on the rest; core/filters/rigid_image.py) (per_landmark | rigid_offsets; read-only)
    image_depth.image_model: per_landmark
    # image_depth, image_model rigid_offsets: white acceleration std of x/z, y/z off the rigid head's motion (the face's deformation), 1/s^2 ([1e-06, 10000.0])
    image_depth.deformation_acceleration_std: 0.05
    # image_depth: white acceleration std of x/z and y/z while the face moves: with it, a still/moving IMM (image_acceleration_std the still mode's, one mode probability per face); 0 = one constant-velocity model, 1/s^2 ([0.0, 10000.0]; read-only)
    image_depth.moving_acceleration_std: 0.0
    # image_depth: white acceleration std of the face's depth while the face moves (the still/moving IMM's mode probability mixes it with depth_acceleration_std); 0 = depth_acceleration_std always, m/s^2 ([0.0, 10000.0])
    image_depth.moving_depth_acceleration_std: 0.0
    # image_depth: mean time the face stays still or moving (the IMM's switching; with image_depth.moving_acceleration_std > 0), s ([0.001, 10000.0])
    image_depth.mode_dwell_s: 1.0
    # image_depth: divisor of the face's pooled mode likelihood (its channels' noise is correlated, so they are fewer independent looks; 1 = independent; with image_depth.moving_acceleration_std > 0) ([1.0, 10000.0])
    image_depth.mode_pooling: 1.0
    # A measurement with a finite coordinate beyond +-this is rejected as malformed, m; 0 = no bound ([0.0, 1000000000.0]; read-only)
    max_abs_coordinate_m: 100.0
    # The measurements' expected header.frame_id (the camera frame); '' = the first message's (read-only)
    frame_id: ""
    # A measurement in another frame than frame_id: 'ignore' (accepted), 'warn' (accepted, throttled warning, counted), 'reject' (rejected as malformed, counted) (ignore | warn | reject; read-only)
    frame_check: warn
    # Period of /diagnostics, s ([0.05, 60.0]; read-only)
    diagnostics_period_s: 1.0
    # Where a message's face id comes from: 'none' (one face, id face_id), 'frame_id' (the face_<id> suffix of header.frame_id), 'namespace' (topics <faces_namespace>/<id>/landmarks/measured) (none | namespace | frame_id; read-only)
    face_id_source: "none"
    # The face id with face_id_source 'none' (read-only)
    face_id: "0"
    # Absolute prefix of the per-face topics (ROS4HRI): inputs (namespace mode) and outputs of face <id> are <faces_namespace>/<id>/... (read-only)
    faces_namespace: /humans/faces
    # A face not heard from for this long is dropped (tracker, publishers), s ([0.01, 3600.0]; read-only)
    face_timeout_s: 2.0
    # Most faces tracked at once; a new face beyond it is rejected (counted) until one times out ([1, 10000]; read-only)
    max_faces: 64
    # Period of the topic discovery in namespace mode, s ([0.01, 60.0]; read-only)
    face_discovery_period_s: 0.5
    # Frame of the outputs when a frame_id-mode measurement's frame is only face_<id> (read-only)
    camera_frame_id: camera_optical_frame

ukf_node:
  ros__parameters:
    # Filter: 'ekf', 'ukf', 'hybrid' (EKF or UKF step per frame from the NIS) or 'one_euro' (One Euro low-pass, no covariance); preset by ekf_node / ukf_node (ekf | ukf | hybrid | one_euro; read-only)
    filter_type: ukf
    # Defaults for the input: 'paper' (the reproduction's table defaults), 'real_faces' (measured on MediaPipe faces, docs/results/REAL_VIDEO.md) or 'auto' (real_faces when the input comes from per-face topics under /humans/faces, face_id_source 'namespace' or hri.input; paper otherwise); a value the user sets always wins (auto | paper | real_faces; read-only)
    profile: auto
    # Per-landmark motion model (the rigid-head pose models run in head_pose_node) (static | random_walk | constant_velocity; read-only)
    model: random_walk
    # 'fast' (batched per-landmark filters) or 'reference' (filterpy full state, slow) (fast | reference; read-only)
    implementation: fast
    # Landmarks per message (points per cloud) ([1, 100000]; read-only)
    n_landmarks: 54
    # Fixed time step, s; 0 = from header stamps ([0.0, 10.0])
    dt: 0.0
    # A stamp older than the last one by more than this resets the filter, s ([0.001, 1000000.0])
    reset_jump_s: 1.0
    # A stamp newer than the last one by more than this re-initialises the filter instead of extrapolating across the gap, s; 0 = never ([0.0, 1000000.0])
    max_gap_s: 0.0
    # sigma_m, measurement noise std, m (R = sigma_m^2 I) ([0.0, 1.0])
    measurement_noise_std: 0.001
    # sigma_w, process noise std, m ([0.0, 1.0])
    process_noise_std: 0.0005
    # sigma_v, velocity noise std, m/s (random_walk: Q = (sigma_v^2 dt^2 + sigma_w^2) I; constant_velocity: initial velocity std) ([0.0, 100.0])
    velocity_noise_std: 0.05
    # sigma_a, white acceleration std, m/s^2 (constant_velocity only) ([0.0, 1000.0])
    acceleration_noise_std: 1.0
    # p0, initial position covariance P0 = p0 I, m^2 (used at the next (re)initialisation) ([0.0, 1.0])
    initial_covariance: 1.0e-06
    # Merwe sigma-point spread alpha (UKF only) ([1e-06, 1.0])
    ukf.alpha: 0.001
    # Merwe prior-knowledge parameter beta (UKF only; 2 = Gaussian) ([0.0, 10.0])
    ukf.beta: 2.0
    # Merwe secondary scaling kappa (UKF only) ([-2.0, 100.0])
    ukf.kappa: 0.0
    # UKF takes sqrt((n+lambda)(P + floor I)); keeps it defined when P -> 0, m^2 ([0.0, 0.001])
    ukf.sqrt_floor: 1.0e-15
    # Per-landmark Mahalanobis gate as a chi-square PROBABILITY with 3 dof, not sigmas: a landmark with d^2 = sum y^2/S > chi2_3^-1(p) is rejected (p = 0.997: d^2 > 13.9; 0.9999: 21.1); 0 = off. robot_localization's *_rejection_threshold is in sigmas (use gating.sigmas) ([0.0, 0.999999]; read-only)
    gating.probability: 0.0
    # The same gate in robot_localization's unit: reject when d^2 > n^2, n in sigmas, i.e. p = P(chi2_3 <= n^2) (3 sigmas = p 0.971, not 0.997); 0 = off ([0.0, 5.0]; read-only)
    gating.sigmas: 0.0
    # A landmark rejected this many frames in a row restarts from the measurement, frames ([1, 1000]; read-only)
    gating.reacquire_frames: 3
    # No gating in a frame where more than this fraction of the tracked landmarks, and more than one, fail (a manoeuvre, not outliers), in (0, 1] ([0.001, 1.0]; read-only)
    gating.max_fraction: 0.2
    # Huber IRLS update: landmarks whose RMS per-axis residual exceeds k sigma_m get R/w, w = k/e; k in sigmas; 0 = off (1.5 measured in docs/results/ROBUSTNESS.md) ([0.0, 100.0]; read-only)
    robust.huber_k: 0.0
    # Huber IRLS iterations per update ([1, 100]; read-only)
    robust.iterations: 3
    # Innovation-based adaptive R/Q: forgetting factor lambda per frame (memory ~ 1/lambda frames); 0 = off; needs implementation 'fast' ([0.0, 1.0]; read-only)
    adaptive.forgetting: 0.0
    # Adaptive R-hat is at least this times sigma_m^2, dimensionless ([1e-06, 1000000.0]; read-only)
    adaptive.r_min_scale: 0.1
    # Adaptive Q: the prior covariance is inflated by at most this factor, dimensionless ([1.0, 1000000.0]; read-only)
    adaptive.max_inflation: 100.0
    # hybrid only: take the EKF step when the prior's mean NIS per degree of freedom exceeds this (1 = consistent), dimensionless ([1e-06, 1000000.0])
    hybrid.switch_to_ekf_nis: 2.0
    # hybrid only: back to the UKF step when the mean NIS per dof falls below this (the band between the two is the hysteresis), dimensionless ([1e-06, 1000000.0])
    hybrid.switch_to_ukf_nis: 1.3
    # one_euro only: cutoff frequency at rest, Hz (lower = smoother, more lag) ([1e-06, 10000.0])
    one_euro.min_cutoff: 1.0
    # one_euro only: cutoff increase with speed, Hz per (m/s), or per (face size/s) with one_euro.scale_by_face_size (higher = less lag when moving) ([0.0, 1000000.0])
    one_euro.beta: 0.0
    # one_euro only: cutoff of the speed estimate's low-pass, Hz ([1e-06, 10000.0])
    one_euro.d_cutoff: 1.0
    # one_euro only: MediaPipe-style speed in face sizes/s (face size = mean of the cloud's x and y extents), so one beta fits near and far faces
    one_euro.scale_by_face_size: false
    # What the filter runs on: 'cartesian' (x, y, z of each landmark, the model above) or 'image_depth' (x/z, y/z of each landmark, one depth for the face fused from the measured depths and the face's image size, and each landmark's relief; noise estimated from the stream; constant velocity; docs/results/REAL_VIDEO.md); one_euro ignores it (cartesian | image_depth; read-only)
    coordinates: cartesian
    # image_depth: answer each measurement L frames later with the fixed-lag RTS smoother over those frames (the estimate keeps the stamp of the measurement it answers and is published L frames after it); 0 = the causal filter, frames ([0, 10]; read-only)
    fixed_lag_frames: 0
    # image_depth: white acceleration std of x/z and y/z, 1/s^2 ([1e-06, 10000.0])
    image_depth.image_acceleration_std: 0.5
    # image_depth: white acceleration std of the face's depth, m/s^2 ([1e-06, 10000.0])
    image_depth.depth_acceleration_std: 0.2
    # image_depth: white acceleration std of each landmark's relief (depth less the face's), m/s^2 ([1e-06, 10000.0])
    image_depth.relief_acceleration_std: 0.01
    # image_depth: memory of the face's size in metres (depth x image size), which turns the image size into a depth, s ([0.001, 10000.0])
    image_depth.scale_time_constant_s: 3.0
    # image_depth: memory of the measurement noise estimated from the stream, s ([0.001, 10000.0])
    image_depth.noise_time_constant_s: 3.0
    # image_depth: the image coordinates are published extrapolated this far along their velocity (offsets the filter's delay; 0 = off; not with fixed_lag_frames > 0), s ([0.0, 1.0])
    image_depth.lead_s: 0.0
    # image_depth: how x/z, y/z move: 'per_landmark' (a constant-velocity filter per coordinate, white acceleration image_acceleration_std) or 'rigid_offsets' (a rigid head plus slowly changing per-landmark offsets: image_acceleration_std on the 6-DoF motion's span, deformation_acceleration_std on the rest; core/filters/rigid_image.py) (per_landmark | rigid_offsets; read-only)
    image_depth.image_model: per_landmark
    # image_depth, image_model rigid_offsets: white acceleration std of x/z, y/z off the rigid head's motion (the face's deformation), 1/s^2 ([1e-06, 10000.0])
    image_depth.deformation_acceleration_std: 0.05
    # image_depth: white acceleration std of x/z and y/z while the face moves: with it, a still/moving IMM (image_acceleration_std the still mode's, one mode probability per face); 0 = one constant-velocity model, 1/s^2 ([0.0, 10000.0]; read-only)
    image_depth.moving_acceleration_std: 0.0
    # image_depth: white acceleration std of the face's depth while the face moves (the still/moving IMM's mode probability mixes it with depth_acceleration_std); 0 = depth_acceleration_std always, m/s^2 ([0.0, 10000.0])
    image_depth.moving_depth_acceleration_std: 0.0
    # image_depth: mean time the face stays still or moving (the IMM's switching; with image_depth.moving_acceleration_std > 0), s ([0.001, 10000.0])
    image_depth.mode_dwell_s: 1.0
    # image_depth: divisor of the face's pooled mode likelihood (its channels' noise is correlated, so they are fewer independent looks; 1 = independent; with image_depth.moving_acceleration_std > 0) ([1.0, 10000.0])
    image_depth.mode_pooling: 1.0
    # A measurement with a finite coordinate beyond +-this is rejected as malformed, m; 0 = no bound ([0.0, 1000000000.0]; read-only)
    max_abs_coordinate_m: 100.0
    # The measurements' expected header.frame_id (the camera frame); '' = the first message's (read-only)
    frame_id: ""
    # A measurement in another frame than frame_id: 'ignore' (accepted), 'warn' (accepted, throttled warning, counted), 'reject' (rejected as malformed, counted) (ignore | warn | reject; read-only)
    frame_check: warn
    # Period of /diagnostics, s ([0.05, 60.0]; read-only)
    diagnostics_period_s: 1.0
    # Where a message's face id comes from: 'none' (one face, id face_id), 'frame_id' (the face_<id> suffix of header.frame_id), 'namespace' (topics <faces_namespace>/<id>/landmarks/measured) (none | namespace | frame_id; read-only)
    face_id_source: "none"
    # The face id with face_id_source 'none' (read-only)
    face_id: "0"
    # Absolute prefix of the per-face topics (ROS4HRI): inputs (namespace mode) and outputs of face <id> are <faces_namespace>/<id>/... (read-only)
    faces_namespace: /humans/faces
    # A face not heard from for this long is dropped (tracker, publishers), s ([0.01, 3600.0]; read-only)
    face_timeout_s: 2.0
    # Most faces tracked at once; a new face beyond it is rejected (counted) until one times out ([1, 10000]; read-only)
    max_faces: 64
    # Period of the topic discovery in namespace mode, s ([0.01, 60.0]; read-only)
    face_discovery_period_s: 0.5
    # Frame of the outputs when a frame_id-mode measurement's frame is only face_<id> (read-only)
    camera_frame_id: camera_optical_frame

filter_node:
  ros__parameters:
    # filter_type (ekf | ukf | hybrid | one_euro, read-only): give it on the command line,
    # -p filter_type:=one_euro; a value here would win over -p.
    # Defaults for the input: 'paper' (the reproduction's table defaults), 'real_faces' (measured on MediaPipe faces, docs/results/REAL_VIDEO.md) or 'auto' (real_faces when the input comes from per-face topics under /humans/faces, face_id_source 'namespace' or hri.input; paper otherwise); a value the user sets always wins (auto | paper | real_faces; read-only)
    profile: auto
    # Per-landmark motion model (the rigid-head pose models run in head_pose_node) (static | random_walk | constant_velocity; read-only)
    model: random_walk
    # 'fast' (batched per-landmark filters) or 'reference' (filterpy full state, slow) (fast | reference; read-only)
    implementation: fast
    # Landmarks per message (points per cloud) ([1, 100000]; read-only)
    n_landmarks: 54
    # Fixed time step, s; 0 = from header stamps ([0.0, 10.0])
    dt: 0.0
    # A stamp older than the last one by more than this resets the filter, s ([0.001, 1000000.0])
    reset_jump_s: 1.0
    # A stamp newer than the last one by more than this re-initialises the filter instead of extrapolating across the gap, s; 0 = never ([0.0, 1000000.0])
    max_gap_s: 0.0
    # sigma_m, measurement noise std, m (R = sigma_m^2 I) ([0.0, 1.0])
    measurement_noise_std: 0.001
    # sigma_w, process noise std, m ([0.0, 1.0])
    process_noise_std: 0.0005
    # sigma_v, velocity noise std, m/s (random_walk: Q = (sigma_v^2 dt^2 + sigma_w^2) I; constant_velocity: initial velocity std) ([0.0, 100.0])
    velocity_noise_std: 0.05
    # sigma_a, white acceleration std, m/s^2 (constant_velocity only) ([0.0, 1000.0])
    acceleration_noise_std: 1.0
    # p0, initial position covariance P0 = p0 I, m^2 (used at the next (re)initialisation) ([0.0, 1.0])
    initial_covariance: 1.0e-06
    # Merwe sigma-point spread alpha (UKF only) ([1e-06, 1.0])
    ukf.alpha: 0.001
    # Merwe prior-knowledge parameter beta (UKF only; 2 = Gaussian) ([0.0, 10.0])
    ukf.beta: 2.0
    # Merwe secondary scaling kappa (UKF only) ([-2.0, 100.0])
    ukf.kappa: 0.0
    # UKF takes sqrt((n+lambda)(P + floor I)); keeps it defined when P -> 0, m^2 ([0.0, 0.001])
    ukf.sqrt_floor: 1.0e-15
    # Per-landmark Mahalanobis gate as a chi-square PROBABILITY with 3 dof, not sigmas: a landmark with d^2 = sum y^2/S > chi2_3^-1(p) is rejected (p = 0.997: d^2 > 13.9; 0.9999: 21.1); 0 = off. robot_localization's *_rejection_threshold is in sigmas (use gating.sigmas) ([0.0, 0.999999]; read-only)
    gating.probability: 0.0
    # The same gate in robot_localization's unit: reject when d^2 > n^2, n in sigmas, i.e. p = P(chi2_3 <= n^2) (3 sigmas = p 0.971, not 0.997); 0 = off ([0.0, 5.0]; read-only)
    gating.sigmas: 0.0
    # A landmark rejected this many frames in a row restarts from the measurement, frames ([1, 1000]; read-only)
    gating.reacquire_frames: 3
    # No gating in a frame where more than this fraction of the tracked landmarks, and more than one, fail (a manoeuvre, not outliers), in (0, 1] ([0.001, 1.0]; read-only)
    gating.max_fraction: 0.2
    # Huber IRLS update: landmarks whose RMS per-axis residual exceeds k sigma_m get R/w, w = k/e; k in sigmas; 0 = off (1.5 measured in docs/results/ROBUSTNESS.md) ([0.0, 100.0]; read-only)
    robust.huber_k: 0.0
    # Huber IRLS iterations per update ([1, 100]; read-only)
    robust.iterations: 3
    # Innovation-based adaptive R/Q: forgetting factor lambda per frame (memory ~ 1/lambda frames); 0 = off; needs implementation 'fast' ([0.0, 1.0]; read-only)
    adaptive.forgetting: 0.0
    # Adaptive R-hat is at least this times sigma_m^2, dimensionless ([1e-06, 1000000.0]; read-only)
    adaptive.r_min_scale: 0.1
    # Adaptive Q: the prior covariance is inflated by at most this factor, dimensionless ([1.0, 1000000.0]; read-only)
    adaptive.max_inflation: 100.0
    # hybrid only: take the EKF step when the prior's mean NIS per degree of freedom exceeds this (1 = consistent), dimensionless ([1e-06, 1000000.0])
    hybrid.switch_to_ekf_nis: 2.0
    # hybrid only: back to the UKF step when the mean NIS per dof falls below this (the band between the two is the hysteresis), dimensionless ([1e-06, 1000000.0])
    hybrid.switch_to_ukf_nis: 1.3
    # one_euro only: cutoff frequency at rest, Hz (lower = smoother, more lag) ([1e-06, 10000.0])
    one_euro.min_cutoff: 1.0
    # one_euro only: cutoff increase with speed, Hz per (m/s), or per (face size/s) with one_euro.scale_by_face_size (higher = less lag when moving) ([0.0, 1000000.0])
    one_euro.beta: 0.0
    # one_euro only: cutoff of the speed estimate's low-pass, Hz ([1e-06, 10000.0])
    one_euro.d_cutoff: 1.0
    # one_euro only: MediaPipe-style speed in face sizes/s (face size = mean of the cloud's x and y extents), so one beta fits near and far faces
    one_euro.scale_by_face_size: false
    # What the filter runs on: 'cartesian' (x, y, z of each landmark, the model above) or 'image_depth' (x/z, y/z of each landmark, one depth for the face fused from the measured depths and the face's image size, and each landmark's relief; noise estimated from the stream; constant velocity; docs/results/REAL_VIDEO.md); one_euro ignores it (cartesian | image_depth; read-only)
    coordinates: cartesian
    # image_depth: answer each measurement L frames later with the fixed-lag RTS smoother over those frames (the estimate keeps the stamp of the measurement it answers and is published L frames after it); 0 = the causal filter, frames ([0, 10]; read-only)
    fixed_lag_frames: 0
    # image_depth: white acceleration std of x/z and y/z, 1/s^2 ([1e-06, 10000.0])
    image_depth.image_acceleration_std: 0.5
    # image_depth: white acceleration std of the face's depth, m/s^2 ([1e-06, 10000.0])
    image_depth.depth_acceleration_std: 0.2
    # image_depth: white acceleration std of each landmark's relief (depth less the face's), m/s^2 ([1e-06, 10000.0])
    image_depth.relief_acceleration_std: 0.01
    # image_depth: memory of the face's size in metres (depth x image size), which turns the image size into a depth, s ([0.001, 10000.0])
    image_depth.scale_time_constant_s: 3.0
    # image_depth: memory of the measurement noise estimated from the stream, s ([0.001, 10000.0])
    image_depth.noise_time_constant_s: 3.0
    # image_depth: the image coordinates are published extrapolated this far along their velocity (offsets the filter's delay; 0 = off; not with fixed_lag_frames > 0), s ([0.0, 1.0])
    image_depth.lead_s: 0.0
    # image_depth: how x/z, y/z move: 'per_landmark' (a constant-velocity filter per coordinate, white acceleration image_acceleration_std) or 'rigid_offsets' (a rigid head plus slowly changing per-landmark offsets: image_acceleration_std on the 6-DoF motion's span, deformation_acceleration_std on the rest; core/filters/rigid_image.py) (per_landmark | rigid_offsets; read-only)
    image_depth.image_model: per_landmark
    # image_depth, image_model rigid_offsets: white acceleration std of x/z, y/z off the rigid head's motion (the face's deformation), 1/s^2 ([1e-06, 10000.0])
    image_depth.deformation_acceleration_std: 0.05
    # image_depth: white acceleration std of x/z and y/z while the face moves: with it, a still/moving IMM (image_acceleration_std the still mode's, one mode probability per face); 0 = one constant-velocity model, 1/s^2 ([0.0, 10000.0]; read-only)
    image_depth.moving_acceleration_std: 0.0
    # image_depth: white acceleration std of the face's depth while the face moves (the still/moving IMM's mode probability mixes it with depth_acceleration_std); 0 = depth_acceleration_std always, m/s^2 ([0.0, 10000.0])
    image_depth.moving_depth_acceleration_std: 0.0
    # image_depth: mean time the face stays still or moving (the IMM's switching; with image_depth.moving_acceleration_std > 0), s ([0.001, 10000.0])
    image_depth.mode_dwell_s: 1.0
    # image_depth: divisor of the face's pooled mode likelihood (its channels' noise is correlated, so they are fewer independent looks; 1 = independent; with image_depth.moving_acceleration_std > 0) ([1.0, 10000.0])
    image_depth.mode_pooling: 1.0
    # A measurement with a finite coordinate beyond +-this is rejected as malformed, m; 0 = no bound ([0.0, 1000000000.0]; read-only)
    max_abs_coordinate_m: 100.0
    # The measurements' expected header.frame_id (the camera frame); '' = the first message's (read-only)
    frame_id: ""
    # A measurement in another frame than frame_id: 'ignore' (accepted), 'warn' (accepted, throttled warning, counted), 'reject' (rejected as malformed, counted) (ignore | warn | reject; read-only)
    frame_check: warn
    # Period of /diagnostics, s ([0.05, 60.0]; read-only)
    diagnostics_period_s: 1.0
    # Where a message's face id comes from: 'none' (one face, id face_id), 'frame_id' (the face_<id> suffix of header.frame_id), 'namespace' (topics <faces_namespace>/<id>/landmarks/measured) (none | namespace | frame_id; read-only)
    face_id_source: "none"
    # The face id with face_id_source 'none' (read-only)
    face_id: "0"
    # Absolute prefix of the per-face topics (ROS4HRI): inputs (namespace mode) and outputs of face <id> are <faces_namespace>/<id>/... (read-only)
    faces_namespace: /humans/faces
    # A face not heard from for this long is dropped (tracker, publishers), s ([0.01, 3600.0]; read-only)
    face_timeout_s: 2.0
    # Most faces tracked at once; a new face beyond it is rejected (counted) until one times out ([1, 10000]; read-only)
    max_faces: 64
    # Period of the topic discovery in namespace mode, s ([0.01, 60.0]; read-only)
    face_discovery_period_s: 0.5
    # Frame of the outputs when a frame_id-mode measurement's frame is only face_<id> (read-only)
    camera_frame_id: camera_optical_frame

head_pose_node:
  ros__parameters:
    # Pose filter: 'ekf' or 'ukf' (error-state on the rotation manifold) (ekf | ukf; read-only)
    filter_type: ekf
    # Defaults for the input: 'paper' (the reproduction's table defaults), 'real_faces' (measured on MediaPipe faces, docs/results/REAL_VIDEO.md) or 'auto' (real_faces when the input comes from per-face topics under /humans/faces, face_id_source 'namespace' or hri.input; paper otherwise); a value the user sets always wins (auto | paper | real_faces; read-only)
    profile: auto
    # rigid_head_3d (input landmarks/measured, m) or rigid_head_2d (landmarks/measured_2d, u v px; needs the camera); docs/results/POSE.md (rigid_head_3d | rigid_head_2d; read-only)
    model: rigid_head_3d
    # 'fast' (batched per-landmark filters) or 'reference' (filterpy full state, slow) (fast | reference; read-only)
    implementation: fast
    # Landmarks per message (points per cloud) ([1, 100000]; read-only)
    n_landmarks: 54
    # Fixed time step, s; 0 = from header stamps ([0.0, 10.0])
    dt: 0.0
    # A stamp older than the last one by more than this resets the filter, s ([0.001, 1000000.0])
    reset_jump_s: 1.0
    # A stamp newer than the last one by more than this re-initialises the filter instead of extrapolating across the gap, s; 0 = never ([0.0, 1000000.0])
    max_gap_s: 0.0
    # UPNA-layout root giving the face model (face_model.path empty) and Camera_parameters.mat (camera.path empty and camera.fx..cy 0); empty = the embedded synthetic database (read-only)
    dataset: ""
    # Whose face model in dataset (1-based) ([1, 99]; read-only)
    user: 1
    # 'dataset' (face_model.path, or dataset/user) or 'estimated' (generalized Procrustes over each face's first face_model.estimation_frames frames; rigid_head_3d only) (dataset | estimated; read-only)
    face_model.source: dataset
    # A 54x3 face model file, mm (UPNA user_XX_model3D.txt); empty = dataset/user's (read-only)
    face_model.path: ""
    # face_model.source estimated: K frames collected (nothing published) before the model is estimated and the filter starts ([2, 10000]; read-only)
    face_model.estimation_frames: 10
    # rigid_head_2d: the camera's sensor_msgs/CameraInfo, whose K replaces the camera.* fallback (the detector's and a camera driver's /camera/camera_info) (read-only)
    camera.info_topic: /camera/camera_info
    # rigid_head_2d: a Camera_parameters.mat; empty = dataset's (read-only)
    camera.path: ""
    # rigid_head_2d: focal length f_x, px; 0 (all four) = from camera.path ([0.0, 1000000.0]; read-only)
    camera.fx: 0.0
    # rigid_head_2d: focal length f_y, px ([0.0, 1000000.0]; read-only)
    camera.fy: 0.0
    # rigid_head_2d: principal point c_x, px ([0.0, 1000000.0]; read-only)
    camera.cx: 0.0
    # rigid_head_2d: principal point c_y, px ([0.0, 1000000.0]; read-only)
    camera.cy: 0.0
    # rigid_head_3d: sigma_m of the 3D landmarks (R = sigma_m^2 I; with noise_scale face_size the per-point part), m ([1e-06, 1.0])
    pose.measurement_noise_std: 0.001
    # rigid_head_2d: sigma_px of the 2D landmarks (R = sigma_px^2 I; with noise_scale face_size the size-independent floor), px ([0.001, 100.0])
    pose.pixel_noise_std: 1.0
    # Measurement noise: 'fixed' (R from sigma_px / sigma_m, the paper's) or 'face_size' (per frame from the measured face: 2D R = (sigma_px^2 + (k s)^2) I, s the landmarks' RMS radius in px, k = pose.relative_noise_std; 3D R = sigma_m^2 I + a common depth error of relative std pose.depth_noise_per_m x mean depth) (fixed | face_size)
    pose.noise_scale: fixed
    # rigid_head_2d, noise_scale face_size: k, the landmarks' misfit per px of the face's RMS radius, dimensionless ([0.0, 10.0])
    pose.relative_noise_std: 0.08
    # rigid_head_3d, noise_scale face_size: k_z, the relative depth error of the whole face per metre of depth (depth std k_z Z^2, Z in m; 1/m) ([0.0, 10.0])
    pose.depth_noise_per_m: 0.04
    # sigma_a, white linear acceleration std, m/s^2 ([1e-06, 1000.0])
    pose.acceleration_noise_std: 0.3
    # sigma_alpha, white angular acceleration std, rad/s^2 ([1e-06, 1000.0])
    pose.angular_acceleration_noise_std: 1.0
    # sigma_v, prior std of the initial velocity, m/s (used at the next initialisation) ([1e-06, 100.0])
    pose.velocity_noise_std: 0.1
    # sigma_omega, prior std of the initial angular velocity, rad/s (next initialisation) ([1e-06, 100.0])
    pose.angular_velocity_noise_std: 0.5
    # Pose UKF: Merwe alpha (n = 12) ([1e-06, 1.0])
    pose.ukf.alpha: 1.0
    # Pose UKF: Merwe beta ([0.0, 10.0])
    pose.ukf.beta: 2.0
    # Pose UKF: Merwe kappa ([-2.0, 100.0])
    pose.ukf.kappa: 0.0
    # Rigid-head RANSAC of the face model before each update: landmarks it flags are left out of that update (counted in /diagnostics); docs/results/ROBUSTNESS.md (read-only)
    pose.ransac.enabled: false
    # rigid_head_3d: RANSAC inlier bound tau on a landmark's residual, m ([1e-05, 1.0]; read-only)
    pose.ransac.threshold_m: 0.008
    # rigid_head_2d: RANSAC inlier bound tau on a landmark's reprojection residual, px ([0.01, 1000.0]; read-only)
    pose.ransac.threshold_px: 8.0
    # RANSAC minimal sets tried per face and frame (3 points 3D, 4 points 2D) ([1, 10000]; read-only)
    pose.ransac.hypotheses: 64
    # A measurement with a finite coordinate beyond +-this is rejected as malformed, m; 0 = no bound ([0.0, 1000000000.0]; read-only)
    max_abs_coordinate_m: 100.0
    # The measurements' expected header.frame_id (the camera frame); '' = the first message's (read-only)
    frame_id: ""
    # A measurement in another frame than frame_id: 'ignore' (accepted), 'warn' (accepted, throttled warning, counted), 'reject' (rejected as malformed, counted) (ignore | warn | reject; read-only)
    frame_check: warn
    # Period of /diagnostics, s ([0.05, 60.0]; read-only)
    diagnostics_period_s: 1.0
    # Where a message's face id comes from: 'none' (one face, id face_id), 'frame_id' (the face_<id> suffix of header.frame_id), 'namespace' (topics <faces_namespace>/<id>/landmarks/measured (or landmarks/measured_2d)) (none | namespace | frame_id; read-only)
    face_id_source: "none"
    # The face id with face_id_source 'none': head_pose/transform's child frame is face_<face_id> (read-only)
    face_id: "0"
    # Absolute prefix of the per-face topics (ROS4HRI): inputs (namespace mode) and outputs of face <id> are <faces_namespace>/<id>/... (read-only)
    faces_namespace: /humans/faces
    # A face not heard from for this long is dropped (tracker, publishers), s ([0.01, 3600.0]; read-only)
    face_timeout_s: 2.0
    # Most faces tracked at once; a new face beyond it is rejected (counted) until one times out ([1, 10000]; read-only)
    max_faces: 64
    # Period of the topic discovery in namespace mode, s ([0.01, 60.0]; read-only)
    face_discovery_period_s: 0.5
    # Frame of the outputs when a frame_id-mode measurement's frame is only face_<id> (read-only)
    camera_frame_id: camera_optical_frame
    # Broadcast each face's REP-155 frames face_<id>, gaze_<id> on /tf (tf2_ros, or tf2_msgs/TFMessage when only that imports) (read-only)
    broadcast_tf: true
    # Read faces the ROS4HRI way: follow <faces_namespace>/tracked (hri_msgs/IdsList) and read <faces_namespace>/<id>/landmarks (hri_msgs/FacialLandmarks, c = 0 unseen); needs model rigid_head_2d; face model face_model.path (70 points) or the 70-point mean face; intrinsics from camera.info_topic (CameraInfo), camera.* until one comes (read-only)
    hri.input: false
    # Publish <faces_namespace>/tracked (IdsList of the faces with a pose): face_filter is the face source (not with hri.input, which reads that topic) (read-only)
    hri.publish_tracked: false
    # Prefix of the /tf child frames <prefix>face_<id>, <prefix>gaze_<id> (e.g. 'filtered_' beside hri_face_detect, which broadcasts face_<id>) (read-only)
    hri.frame_prefix: ""
    # head_pose and head_pose/transform in REP-155's face_<id> convention (origin at the sellion, x out of the face, z up; covariance moved there); false: the face model's frame (read-only)
    hri.rep155_pose: false
    # Per-face topic <faces_namespace>/<id>/<this> of the filtered landmarks as hri_msgs/FacialLandmarks (70-point face model and a known image size); empty = off (read-only)
    hri.landmarks_topic: landmarks_filtered

evaluator_node:
  ros__parameters:
    # output_dir: REQUIRED, no default (empty = start-up error); OUTPUT_DIR/bag must not exist yet.
    # Give it on the command line: -p output_dir:=/tmp/face_filter_eval
    # Estimate topics (PointCloud2) to score (read-only)
    estimate_topics: [landmarks/filtered]
    # Measurement topic: scored as the raw baseline and recorded (read-only)
    measured_topic: landmarks/measured
    # Messages buffered per topic while waiting for a match; the oldest are evicted ([1, 1000000]; read-only)
    max_pending: 2000
