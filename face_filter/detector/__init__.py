"""The face detector front end: MediaPipe face mesh on video files and cameras, into a bag.

MediaPipe 0.10.21 (the last wheel that ships the legacy face-mesh models) needs numpy<2, so it
runs in an environment of its own, ``.venv-detector`` (``make detector``), as a child process:

- :mod:`face_filter.detector.mesh` (detector environment; imports cv2 and mediapipe) reads the
  frames and their container timestamps and runs the face mesh on each; ``python -m
  face_filter.detector VIDEO... --out-dir DIR`` writes one ``.npz`` of raw detections per video
  (:func:`face_filter.detector.mesh.save_detections` documents its arrays). With it run the
  small-face pass (:mod:`face_filter.detector.small_faces`: faces too small for the mesh's own
  detector, and new faces refined) and the shot-cut test (:mod:`face_filter.detector.cuts`).
- :mod:`face_filter.detector.command` (main environment) is ``face-filter detect``: it runs that
  child, associates the faces across frames (:mod:`face_filter.detector.association`), picks
  the layout's points (:mod:`face_filter.core.layouts`), back-projects them to metres with a
  face-size prior (:mod:`face_filter.detector.geometry`) and writes the rosbag2 MCAP bag with
  face_filter's writer.

- :mod:`face_filter.detector.live` (detector environment) is the streaming child of
  ``landmark_detector_node`` (:mod:`face_filter.nodes.landmark_detector_node`): one framed record
  (:mod:`face_filter.detector.framing`) of raw detections per frame over a pipe; the node
  associates and measures with the same functions as ``face-filter detect``.

:mod:`~face_filter.detector.geometry`, :mod:`~face_filter.detector.association` and
:mod:`~face_filter.detector.framing` are pure numpy and import in both environments. Of the rest
of face_filter only ``landmark_detector_node`` imports this package.
"""
