"""The benchmarks, grouped by what they measure; run each from the repository root as a module.

- ``filters/``: the cost of one filter step (landmark, pose, RANSAC) and the pose errors offline.
- ``nodes/``: the ROS nodes as processes: latency, lossless rate, RSS, profiles, many faces.
- ``real_video/``: the detector and the filters on real clips.
- ``reproduction/``: the paper's reproduction and the studies behind docs/results/.
- ``reliability/``: ``make reliability`` (fuzz, kills, restarts, numerics, load, namespaces) and
  the scenarios the CI tests run smaller.
- ``tools/``: the command-line tools' memory and batch throughput.

``common.py`` holds the helpers they share; nothing here imports from test/ (the tests import the
scenarios from here).

    .venv/bin/python -m bench.run_all            # make bench
    .venv/bin/python -m bench.nodes.node_latency --help
"""
