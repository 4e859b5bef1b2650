# face_filter: ROS 2 parameters of every node (DESIGN.md › Interfaces). SI units: m, s.
#
#   ros2 run face_filter ukf_node --ros-args --params-file config/face_filter.yaml -p ukf.alpha:=0.5
#   ros2 launch face_filter face_filter.launch.py            (uses the installed copy of this file)
#
# Values shown are the defaults. Everything sits under `/**` (every node; a node ignores the
# parameters it does not declare), so a later `-p name:=value` overrides this file. A node-name key
# (e.g. `ukf_node:`) would take precedence over `-p` regardless of order: rcl prefers node-specific
# entries; to set one node only, use `-p ukf_node:name:=value`.
# Floats need a decimal point (0.0, 1.0e-06): an integer where a float is expected is a start-up
# error. Every node exits at start-up with a one-line error naming the parameter and its allowed
# range when a value is invalid. "read-only" parameters are fixed at start-up; the others change
# live with `ros2 param set`, and an invalid value is rejected with the reason.

/**:
  ros__parameters:
    # ---- every node ------------------------------------------------------------------------
    qos_reliability: reliable   # QoS of the landmark topics and evaluation/mse: reliable | best_effort. read-only
    qos_depth: 100              # KEEP_LAST history depth, messages, [1, 100000]. read-only

    # ---- publisher_node: plays one sequence on landmarks/ground_truth and landmarks/measured --
    # (all read-only)
    dataset: ""                 # UPNA-layout root folder; "" = the embedded synthetic database
                                # (also the pose filter nodes' face model and camera source)
    user: 1                     # user number, 1-based, [1, 99] (pose filter nodes: whose face model)
    video: 1                    # video number, 1-based, [1, 99]
    face_model: ""              # path of a 54x3 model file (mm) replacing ROOT/User_XX/user_XX_model3D.txt; "" = none
    fps: 30.0                   # Hz, [0.1, 10000.0]; frame k is stamped start + round(k * 1e9 / fps) ns
    rate_scale: 1.0             # [0.0, 1000.0]; 1 = real time, k = k x faster,
                                # 0 = each frame once every subscriber acknowledged the previous one
    loop: false                 # replay forever (noise realization = loop index; stamps keep increasing)
    seed: 0                     # noise seed, [0, 2147483647]; same seed and sigma_m = the offline experiment's noise
    wait_for_subscribers: 0     # start once each topic has this many matched subscribers, [0, 1000]
    wait_for_measured_subscribers: 0  # ... and landmarks/measured at least this many, [0, 1000]
    frame_id: camera_optical_frame    # header.frame_id (x right, y down, z forward)
    publish_2d: false           # also publish landmarks/measured_2d: FLOAT32 u, v (px) = pinhole projection of
                                # the truth by the dataset's Camera_parameters.mat + pixel noise
    pixel_noise_std: 1.0        # sigma_px, px, [0.0, 100.0]; same seed = the pose2d experiment's noise
    wait_for_measured_2d_subscribers: 0  # with publish_2d: ... and landmarks/measured_2d this many, [0, 1000]

    # ---- shared by publisher_node and the filter nodes -------------------------------------------
    measurement_noise_std: 0.001  # sigma_m, m, [0.0, 1.0]. publisher: std of the Gaussian noise it adds
                                  # (read-only); filters: R = sigma_m^2 I (live)

    # ---- filter nodes: ekf_node, ukf_node, filter_node ------------------------------------------
    # landmarks/measured -> landmarks/filtered (x, y, z, var_x, var_y, var_z; the measurement's
    # header), /diagnostics (diagnostic_msgs/DiagnosticArray), service ~/reset (std_srvs/Trigger).
    # filter_type (ekf | ukf | hybrid | one_euro, read-only) is preset by ekf_node / ukf_node;
    # see filter_node below. The Kalman parameters (model ... ukf.*) apply to ekf, ukf and hybrid.
    model: random_walk          # static | random_walk | constant_velocity. read-only
    implementation: fast        # fast (batched per landmark) | reference (filterpy full state, slow). read-only
    n_landmarks: 54             # points per message, [1, 100000]. read-only
    process_noise_std: 0.0005   # sigma_w, m, [0.0, 1.0]; not 0 together with measurement_noise_std
    velocity_noise_std: 0.05    # sigma_v, m/s, [0.0, 100.0]; random_walk: Q = (sigma_v^2 dt^2 + sigma_w^2) I;
                                # constant_velocity: std of the initial velocity
    acceleration_noise_std: 1.0 # sigma_a, m/s^2, [0.0, 1000.0]; constant_velocity only
    initial_covariance: 1.0e-06 # p0, m^2, [0.0, 1.0]; P0 = p0 I, used at the next (re)initialisation
    dt: 0.0                     # s, [0.0, 10.0]; 0 = from the header stamps
    reset_jump_s: 1.0           # s, [0.001, 1000000.0]; a stamp older than the last by more resets the filter
    max_gap_s: 0.0              # s, [0.0, 1000000.0]; a stamp newer than the last by more re-initialises the
                                # filter instead of extrapolating across the gap; 0 = never (e.g. 0.5 for a
                                # 30 fps camera whose publisher may restart; see docs/RELIABILITY.md)
    ukf:                        # Merwe scaled sigma points (UKF only)
      alpha: 0.001              # spread, [1.0e-06, 1.0]
      beta: 2.0                 # prior knowledge, [0.0, 10.0]; 2 is optimal for Gaussians
      kappa: 0.0                # secondary scaling, [-2.0, 100.0]
      sqrt_floor: 1.0e-15       # m^2, [0.0, 0.001]; sqrt((n + lambda)(P + floor I)) stays defined as P -> 0
    # Robustness (core/robust.py), ekf | ukf | hybrid; every one 0 = off (the defaults), all read-only.
    # Any of gating / Huber / adaptive on wraps the filter (docs/ROBUSTNESS.md › In the node).
    gating:
      probability: 0.0          # per-landmark gate as a chi-square PROBABILITY, 3 dof (not sigmas), [0.0, 0.999999];
                                # reject d^2 = sum y^2/S > chi2_3^-1(p): 0.997 -> d^2 > 13.9, 0.9999 -> 21.1
                                # (0.9999 measured better than 0.997 on fast heads: docs/ROBUSTNESS.md); 0 = off
      sigmas: 0.0               # the same gate in robot_localization's sigmas, [0.0, 5.0]: d^2 > n^2, i.e.
                                # p = P(chi2_3 <= n^2) (3 -> 0.971, 2 -> 0.739); 0 = off; not with probability
      reacquire_frames: 3       # frames, [1, 1000]; rejected this many in a row -> restart from the measurement
      max_fraction: 0.2         # [0.001, 1.0]; no gating in a frame where more of the landmarks (and > 1) fail: a manoeuvre
    robust:
      huber_k: 0.0              # Huber IRLS threshold in sigmas (RMS per-axis residual / sigma_m), [0.0, 100.0];
                                # 0 = off (1.5 in docs/ROBUSTNESS.md)
      iterations: 3             # IRLS iterations, [1, 100]
    adaptive:
      forgetting: 0.0           # innovation-based adaptive R/Q, lambda per frame, [0.0, 1.0] (0.02 ~ 50 frames);
                                # 0 = off; needs implementation fast
      r_min_scale: 0.1          # R-hat >= this * sigma_m^2, [1.0e-06, 1000000.0]
      max_inflation: 100.0      # adaptive Q inflates the prior covariance by at most this, [1.0, 1000000.0]
    # Hybrid (filter_type hybrid, fast only; live): EKF step when the prior's mean NIS per dof > switch_to_ekf_nis,
    # back to the UKF step when < switch_to_ukf_nis (the band between is the hysteresis).
    hybrid:
      switch_to_ekf_nis: 2.0    # dimensionless, [1.0e-06, 1000000.0]; > switch_to_ukf_nis
      switch_to_ukf_nis: 1.3    # dimensionless, [1.0e-06, 1000000.0]; < switch_to_ekf_nis
    # One Euro (filter_type one_euro; live; no covariance: var_* are NaN, no gating).
    # Tuned in docs/ROBUSTNESS.md: min_cutoff 0.5, beta 60.0, d_cutoff 1.0, scale_by_face_size true.
    one_euro:
      min_cutoff: 1.0           # Hz, [1.0e-06, 10000.0]; cutoff at rest (lower = smoother, more lag)
      beta: 0.0                 # Hz per (m/s), or per (face size/s) with scale_by_face_size, [0.0, 1000000.0]
      d_cutoff: 1.0             # Hz, [1.0e-06, 10000.0]; low-pass of the speed estimate
      scale_by_face_size: false # MediaPipe-style: speed in face sizes/s (face size = mean x/y extent of the cloud)
    diagnostics_period_s: 1.0   # period of /diagnostics, s, [0.05, 60.0]. read-only

    # ---- filter nodes, head pose (issue 4; docs/POSE.md > In the node) ---------------------------
    # model: rigid_head_3d (input landmarks/measured) | rigid_head_2d (input landmarks/measured_2d, u v px)
    # publishes landmarks/filtered = R m + T (var_* = diag(J P J^T), m^2), head_pose
    # (geometry_msgs/PoseWithCovarianceStamped: quaternion x y z w; 6x6 covariance on x y z rotX rotY rotZ,
    # m^2 / rad^2, rotations about the camera axes), head_pose/transform (geometry_msgs/TransformStamped,
    # child frame face_<id>), /tf too when tf2_ros is importable. The landmark-model noise names above
    # (measurement_noise_std, ...) do not apply to the pose models: they have their own pose.* below.
    # dataset and user (above, shared with the publisher) give the face model and camera by default.
    face_model.source: dataset  # dataset (face_model.path, or dataset/user's model) | estimated (3D only:
                                # generalized Procrustes over each face's first K frames; nothing is
                                # published for the first K-1). read-only
    face_model.path: ""         # 54x3 model file, mm (UPNA user_XX_model3D.txt); "" = dataset/user's. read-only
    face_model.estimation_frames: 10  # K, frames, [2, 10000]. read-only
    camera.path: ""             # rigid_head_2d: a Camera_parameters.mat; "" = dataset's. read-only
    camera.fx: 0.0              # px, [0.0, 1000000.0]; all four > 0 = these intrinsics,
    camera.fy: 0.0              #   all four 0 = from camera.path / dataset. read-only
    camera.cx: 0.0
    camera.cy: 0.0
    pose.measurement_noise_std: 0.001      # rigid_head_3d sigma_m, m, [1e-06, 1.0]; R = sigma_m^2 I
    pose.pixel_noise_std: 1.0              # rigid_head_2d sigma_px, px, [0.001, 100.0]; R = sigma_px^2 I
    pose.acceleration_noise_std: 0.3       # sigma_a, white linear acceleration, m/s^2, [1e-06, 1000.0]
    pose.angular_acceleration_noise_std: 1.0  # sigma_alpha, white angular acceleration, rad/s^2, [1e-06, 1000.0]
    pose.velocity_noise_std: 0.1           # sigma_v, initial velocity prior, m/s, [1e-06, 100.0]
    pose.angular_velocity_noise_std: 0.5   # sigma_omega, initial angular velocity prior, rad/s, [1e-06, 100.0]
    pose.ukf.alpha: 1.0                    # pose UKF Merwe alpha, [1e-06, 1.0] (n = 12; see docs/POSE.md)
    pose.ukf.beta: 2.0                     # [0.0, 10.0]
    pose.ukf.kappa: 0.0                    # [-2.0, 100.0]
    #   (pose.* change live; a new sigma_v / sigma_omega applies at the next initialisation)

    # ---- filter nodes, several faces (every model) --------------------------------------------
    face_id_source: none        # none (one face) | frame_id (face_<id> suffix of header.frame_id on the one
                                # input topic) | namespace (subscribe <faces_namespace>/<id>/landmarks/measured,
                                # or .../measured_2d, found every face_discovery_period_s). read-only
    face_id: "0"                # face_id_source none: the face's id (child frame face_<face_id>). read-only
    faces_namespace: /humans/faces  # per-face outputs <faces_namespace>/<id>/landmarks/filtered, .../head_pose,
                                    # .../head_pose/transform (ROS4HRI); namespace mode's inputs. read-only
    face_timeout_s: 2.0         # s, [0.01, 3600.0]; a face silent this long is dropped (tracker, publishers). read-only
    max_faces: 64               # faces held at once, [1, 10000]; a further new face is rejected (counted). read-only
    face_discovery_period_s: 0.5  # s, [0.01, 60.0]; namespace mode's topic scan. read-only
    camera_frame_id: camera_optical_frame  # frame_id mode: outputs' frame when a measurement's frame is only
                                           # face_<id> (else the part before /face_<id>). read-only
    broadcast_tf: true          # pose models: also send head_pose/transform on /tf if tf2_ros imports. read-only

    # ---- evaluator_node ------------------------------------------------------------------------
    # Subscribes landmarks/ground_truth, measured_topic and estimate_topics (raw CDR), records them
    # into OUTPUT_DIR/bag (rosbag2, MCAP) exactly as received, matches each message to the ground
    # truth with the same header stamp, and writes OUTPUT_DIR/mse.csv and summary.json.
    # evaluation/mse is diagnostic_msgs/DiagnosticArray, one message per (topic, frame) match:
    #   header.stamp = the frame's stamp, header.frame_id = the ground truth's frame;
    #   status[0].name = the scored topic (resolved, e.g. /landmarks/filtered), level OK,
    #   status[0].values: mse_mm2 (mm^2), rmse_mm (mm), frame (0-based ground-truth index), stamp_ns.
    # (all read-only)
    estimate_topics: [landmarks/filtered]   # PointCloud2 topics to score
    measured_topic: landmarks/measured      # also scored (the raw baseline) and recorded
    max_pending: 2000           # messages buffered per topic awaiting a match, [1, 1000000]; evictions counted
    # output_dir: REQUIRED, no default (empty = start-up error); OUTPUT_DIR/bag must not exist yet.
    #   Give it on the command line: -p output_dir:=/tmp/face_filter_eval

# filter_node's filter_type: ekf (default) | ukf | hybrid | one_euro, read-only. Give it on the command
# line (-p filter_type:=one_euro), not under a `filter_node:` key here: a node-name entry beats -p, so
# `filter_node: {ros__parameters: {filter_type: ekf}}` would make `-p filter_type:=ukf` silently run the EKF.
# ekf_node / ukf_node refuse any filter_type but their own.
