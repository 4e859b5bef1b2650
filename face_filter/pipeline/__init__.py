"""The application layer between ROS parameters and messages and the numerical core.

- :mod:`~face_filter.pipeline.step`: the one step interface every product implements (``Step``,
  ``StepResult``, ``Output`` = topic, CDR bytes, stamp), which nodes, replay, the experiments and
  the benchmarks drive.
- :mod:`~face_filter.pipeline.parameters`: one :class:`~face_filter.pipeline.parameters.Param`
  row per ROS parameter (name → settings field, type, default, unit, range, read-only/live) and
  their checks, whose one-line errors name the parameter.
- :mod:`~face_filter.pipeline.common`: the rows both filter products share (time rules, input
  checks, QoS, diagnostics, faces), their settings objects, and the decoding of a measurement
  cloud under the input contract.
- :mod:`~face_filter.pipeline.landmarks`: the landmark product (ekf, ukf, hybrid, one_euro,
  robust wrappers): table, ``LandmarkSettings``, tracker builder;
  :mod:`~face_filter.pipeline.landmark_step`: its ``LandmarkStep``.
- :mod:`~face_filter.pipeline.head_pose_settings`: the head-pose product's table,
  ``HeadPoseSettings``, face model and camera loading.
- :mod:`~face_filter.pipeline.head_pose`: the head-pose step (rigid_head_3d / rigid_head_2d):
  ``HeadPoseStep``, a camera frame's faces in one batched step, its outputs' CDR.
- :mod:`~face_filter.pipeline.params_files`: parameter files as rcl reads them.

Nodes (:mod:`face_filter.nodes`), ``face-filter replay`` and the tests call these; the layer
imports nothing from ``face_filter.nodes`` or ``face_filter.tools``.
"""
