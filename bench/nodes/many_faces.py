"""Many faces, dense meshes: one landmark node and one head-pose node at 30 Hz with F faces × N
landmarks each (F in 1, 4, 8; N in 54, 70, 478).

Both nodes run with ``face_id_source:=frame_id`` (one input topic; each message's face is the
``face_f<i>`` of its ``header.frame_id``, outputs on ``<faces_namespace>/f<i>/landmarks/filtered``:
a ROS name token cannot start with a digit),
``n_landmarks:=N``, reliable KEEP_LAST 10 frames of faces (≥ 100), in an isolated domain
(bench/common.py); the probe drains its reply queues as the nodes do (64 faces answer 1920
messages a second). The
landmark node is ``ukf_node`` (the paper's UKF, random walk, fast path); the head-pose node is
``head_pose_node`` (rigid_head_3d, EKF) with a **synthetic face model** of N points: seeded
uniform random points on an ellipsoid of semi-axes 75 × 95 × 60 mm (written to a file and given
as ``face_model.path``): UPNA's model has 54 points and MediaPipe's mesh has no 3D model here.

Each camera frame (tick k of period 1/30 s) the probe publishes one cloud per face to a node, in
one burst, as a detector does; one node at a time (the other idles: on 2 shared cores two busy
nodes and the probe would measure each other). Face i's points are the model rotated about y by
5°·sin(2πk/60), shifted 0.15·i m sideways and 0.6 m ahead, plus 1 mm noise. Per (node, F, N): CPU
share of one core (``/proc/PID/stat`` over the measurement), CPU per message (× messages/s, the
share the node would take if it got the CPU it asks for: on a loaded machine the share is capped
by the scheduler), lost messages (sent, never answered: must be 0), median and p99 latency
(publish → answer, ms). The nodes restart for each N (``n_landmarks`` is read-only); F grows
1 → 4 → 8 on the same nodes.

All faces of a tick share its stamp (``time.time_ns()``), as a detector's faces of one camera
frame do: the head-pose node groups them by stamp into one batched step; each answer is
identified by its face (topic) and stamp. ``head_pose_numpy`` (``--nodes``) is the same
head-pose node on the numpy pose filters (``FACE_FILTER_POSE_KERNEL=numpy``), the compiled
kernel's before in the same run.

Targets: 8 faces × 478 landmarks at 30 Hz with 0 lost and ≤ 30 % of one core for the landmark
node; the head-pose node's CPU per message ≤ the landmark node's at 8 × 70, 0 lost; 64 faces × 70
at 30 Hz within one core, 0 lost (issue 25).

    .venv/bin/python -m bench.nodes.many_faces [--quick] [--faces 1 4 8] [--landmarks 54 70 478]
        [--nodes landmark head_pose head_pose_numpy]
"""

from __future__ import annotations

import argparse
import gc
import tempfile
import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import (  # noqa: E402
    bench_session,
    log,
    machine,
    main_for,
    read_stamp_ns,
    ros_context,
    set_stamp,
)

RATE_HZ = 30.0
FACES = (1, 4, 8)
LANDMARKS = (54, 70, 478)
FULL_DURATION_S = 8.0
QUICK_DURATION_S = 4.0
WARMUP_S = 2.0
TARGET_CPU_FRACTION = 0.30
SEMI_AXES_MM = (75.0, 95.0, 60.0)
FRAMES_PER_FACE = 60
NODES = {
    "landmark": ("@ukf_node", "/lm/faces"),
    "head_pose": ("@head_pose_node", "/hp/faces"),
    "head_pose_numpy": ("@head_pose_node", "/hpn/faces"),
}
DEFAULT_NODES = ("landmark", "head_pose")
NODE_ENV = {"head_pose_numpy": {"FACE_FILTER_POSE_KERNEL": "numpy"}}


def queue_depth(faces: int) -> int:
    """KEEP_LAST depth of every input and output: ten camera frames of ``faces`` faces (at
    least 100), so a node the loaded machine deschedules for a few frames loses nothing."""
    return max(100, 10 * faces)


def ellipsoid_model_mm(n: int, seed: int = 0) -> np.ndarray:
    """``n`` points uniform in direction on the ellipsoid ``SEMI_AXES_MM`` (mm, head frame)."""
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return directions * np.asarray(SEMI_AXES_MM)


def face_frames(model_mm: np.ndarray, face: int, seed: int) -> list[bytearray]:
    """Serialized PointCloud2 measurements of one face (module docstring), stamps to patch."""
    from rclpy.serialization import serialize_message

    from face_filter.io.pointcloud import landmarks_to_cloud

    rng = np.random.default_rng(seed)
    frames = []
    for k in range(FRAMES_PER_FACE):
        angle = np.deg2rad(5.0) * np.sin(2 * np.pi * k / FRAMES_PER_FACE)
        c, s = np.cos(angle), np.sin(angle)
        rotation = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        points = model_mm / 1000.0 @ rotation.T + [0.15 * face, 0.0, 0.6]
        points += rng.normal(0.0, 0.001, points.shape)
        cloud = landmarks_to_cloud(points, 0, f"camera_optical_frame/face_f{face}")
        frames.append(bytearray(serialize_message(cloud)))
    return frames


class FacesProbe:
    """Publishes each face's clouds to each node's input and takes every face's answers."""

    def __init__(
        self, context: Any, model_mm: np.ndarray, max_faces: int, names: Sequence[str]
    ) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from sensor_msgs.msg import PointCloud2

        from face_filter.nodes.common import create_draining_subscription, landmark_qos

        self.node = Node("many_faces_probe", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        qos = landmark_qos("reliable", queue_depth(max_faces))
        self.frames = [face_frames(model_mm, i, seed=i) for i in range(max_faces)]
        self.names = tuple(names)
        self.pubs = {
            name: self.node.create_publisher(PointCloud2, f"/{name}/landmarks/measured", qos)
            for name in self.names
        }
        self.sent: dict[str, list[tuple[int, int]]] = {name: [] for name in self.names}
        self.replies: dict[str, list[tuple[tuple[int, int], int]]] = {
            name: [] for name in self.names
        }
        self.subs = [
            create_draining_subscription(
                self.node,
                PointCloud2,
                f"{NODES[name][1]}/f{i}/landmarks/filtered",
                partial(self._on_reply, self.replies[name], i),
                qos,
                raw=True,
            )
            for name in self.names
            for i in range(max_faces)
        ]
        self.tick = 0

    @staticmethod
    def _on_reply(replies: list, face: int, data: bytes) -> None:
        replies.append(((face, read_stamp_ns(data)), time.time_ns()))

    def send_tick(self, faces: int, names: Sequence[str] | None = None) -> None:
        """One camera frame: one cloud per face, all with the tick's stamp, to each node of
        ``names`` (default: all)."""
        now = time.time_ns()
        for name in names or self.names:
            publisher = self.pubs[name]
            for i in range(faces):
                data = self.frames[i][self.tick % FRAMES_PER_FACE]
                set_stamp(data, now)
                publisher.publish(bytes(data))
                self.sent[name].append((i, now))
        self.tick += 1

    def wait_matched(self, session: Any, timeout_s: float = 60.0) -> None:
        """Send single-face ticks until both nodes answer face 0 (their readers and our writers
        matched both ways), then forget them."""
        deadline = time.monotonic() + timeout_s
        while not all(self.replies.values()):
            session.check_alive()
            if time.monotonic() > deadline:
                raise RuntimeError(f"nodes did not answer within {timeout_s} s")
            if all(p.get_subscription_count() for p in self.pubs.values()):
                self.send_tick(1)
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.02)
        self.drain()
        self.clear()

    def play(self, faces: int, duration_s: float, names: Sequence[str]) -> float:
        """Ticks at ``RATE_HZ`` for ``duration_s`` to the nodes ``names``, answers taken in
        between; wall seconds."""
        gc.collect()
        gc.disable()
        try:
            start = time.perf_counter()
            for k in range(int(round(duration_s * RATE_HZ))):
                due = start + k / RATE_HZ
                while (now := time.perf_counter()) < due:
                    self.executor.spin_once(timeout_sec=due - now)
                self.send_tick(faces, names)
            return time.perf_counter() - start
        finally:
            gc.enable()

    def drain(self, quiet_s: float = 1.0, timeout_s: float = 10.0) -> None:
        """Spin until every message is answered or nothing came for ``quiet_s``."""
        deadline = time.monotonic() + timeout_s
        last, changed = -1, time.monotonic()
        while time.monotonic() < deadline:
            count = sum(len(r) for r in self.replies.values())
            if all(len(self.replies[n]) >= len(self.sent[n]) for n in self.names):
                return
            if count != last:
                last, changed = count, time.monotonic()
            elif time.monotonic() - changed > quiet_s:
                return
            self.executor.spin_once(timeout_sec=0.01)

    def clear(self) -> None:
        for name in self.names:
            self.sent[name].clear()
            self.replies[name].clear()

    def stats(self, name: str) -> dict[str, Any]:
        """Sent, lost, median and p99 latency (ms) of one node since the last clear."""
        sent = set(self.sent[name])
        latency = {}
        for key, received in self.replies[name]:
            if key in sent:
                latency.setdefault(key, received - key[1])
        ms = np.array(list(latency.values()), dtype=float) / 1e6
        return {
            "sent": len(sent),
            "lost": len(sent) - len(latency),
            "median_ms": float(np.median(ms)) if ms.size else None,
            "p99_ms": float(np.percentile(ms, 99)) if ms.size else None,
        }

    def destroy(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


def measure_landmarks(
    n: int,
    faces: Sequence[int],
    duration_s: float,
    keep: bool,
    executor: str,
    names: Sequence[str] = DEFAULT_NODES,
) -> list[dict[str, Any]]:
    """Both nodes at ``n`` landmarks, one measurement per face count."""
    rows = []
    model_mm = ellipsoid_model_mm(n)
    with tempfile.TemporaryDirectory(prefix="many_faces_") as work:
        model_path = Path(work) / f"ellipsoid_{n}_model3D.txt"
        np.savetxt(model_path, model_mm, fmt="%.6f", delimiter="\t")
        with bench_session(keep) as session:
            common = [
                "-p",
                "face_id_source:=frame_id",
                "-p",
                f"n_landmarks:={n}",
                "-p",
                f"qos_depth:={queue_depth(max(faces))}",
                "-p",
                "face_timeout_s:=30.0",
                "-p",
                f"max_faces:={max(64, max(faces))}",
            ]
            processes = {
                name: session.start(
                    name,
                    [exe],
                    [
                        "-r",
                        f"__ns:=/{name}",
                        *common,
                        "-p",
                        f"faces_namespace:={prefix}",
                        *(
                            ["-p", f"face_model.path:={model_path}", "-p", "broadcast_tf:=false"]
                            if name.startswith("head_pose")
                            else []
                        ),
                    ],
                    env={
                        **session.env,
                        "FACE_FILTER_EXECUTOR": executor,
                        **NODE_ENV.get(name, {}),
                    },
                )
                for name, (exe, prefix) in NODES.items()
                if name in names
            }
            with ros_context(session) as context:
                probe = FacesProbe(context, model_mm, max(faces), list(processes))
                try:
                    probe.wait_matched(session)
                    for count in faces:
                        row: dict[str, Any] = {
                            "faces": count,
                            "n_landmarks": n,
                            "rate_hz": RATE_HZ,
                            "duration_s": duration_s,
                            "load_avg_1": round(machine()["load_avg_1_5_15"][0], 2),
                            "executor": executor,
                        }
                        for name, process in processes.items():  # one node at a time
                            probe.play(count, WARMUP_S, [name])  # new faces' writers match
                            probe.drain()
                            probe.clear()
                            cpu0 = process.cpu_s()
                            wall = probe.play(count, duration_s, [name])
                            cpu1 = process.cpu_s()
                            probe.drain()
                            session.check_alive()
                            stats = probe.stats(name)
                            answered = stats["sent"] - stats["lost"]
                            row[name] = {
                                **stats,
                                "cpu_fraction_of_one_core": (cpu1 - cpu0) / wall,
                                # what a message costs, whatever share the scheduler gave
                                "cpu_us_per_msg": (cpu1 - cpu0) / max(stats["sent"], 1) * 1e6,
                                "cpu_us_per_answer": (cpu1 - cpu0) / max(answered, 1) * 1e6,
                            }
                            probe.clear()
                        rows.append(row)
                        log(format_row(row))
                finally:
                    probe.destroy()
    return rows


def run(
    quick: bool = False,
    faces: Sequence[int] = FACES,
    landmarks: Sequence[int] = LANDMARKS,
    duration_s: float | None = None,
    keep: bool = False,
    executor: str = "single_threaded",
    nodes: Sequence[str] = DEFAULT_NODES,
) -> dict[str, Any]:
    """Every (N, F) of the module docstring; rows and whether the targets are met."""
    duration = duration_s or (QUICK_DURATION_S if quick else FULL_DURATION_S)
    start = time.monotonic()
    result: dict[str, Any] = {
        "benchmark": "many_faces",
        "quick": quick,
        "machine": machine(),
        "nodes": {
            "landmark": "ukf_node (random walk, fast), face_id_source frame_id",
            "head_pose": "head_pose_node (rigid_head_3d, ekf), face_id_source frame_id, "
            "synthetic ellipsoid face model",
            "head_pose_numpy": "head_pose with FACE_FILTER_POSE_KERNEL=numpy",
        },
        "nodes_run": list(nodes),
        "executor": executor,
        "face_model": f"seeded random points on an ellipsoid {SEMI_AXES_MM} mm (semi-axes)",
        "rows": [],
    }
    for n in landmarks:
        result["rows"] += measure_landmarks(
            int(n), [int(f) for f in faces], duration, keep, executor, nodes
        )
    result["targets"] = head_pose_targets(result["rows"])
    target = [r for r in result["rows"] if r["faces"] == 8 and r["n_landmarks"] == 478]
    if target and "landmark" in target[0]:
        lm = target[0]["landmark"]
        result["target"] = {
            "what": "landmark node, 8 faces x 478 landmarks at 30 Hz: 0 lost, <= 30 % of a core",
            "cpu_fraction": lm["cpu_fraction_of_one_core"],
            "lost": lm["lost"],
            "met": lm["lost"] == 0 and lm["cpu_fraction_of_one_core"] <= TARGET_CPU_FRACTION,
        }
    result["lost_total"] = sum(
        r[name]["lost"] for r in result["rows"] for name in NODES if name in r
    )
    result["wall_s"] = time.monotonic() - start
    return result


def head_pose_targets(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Issue 25's node targets in these rows: at 8 faces the head-pose node's CPU per message
    over the landmark node's (≤ 1, 0 lost), and at 64 faces its share of one core (≤ 1, 0
    lost)."""
    out = []
    for r in rows:
        hp = r.get("head_pose")
        if hp is None:
            continue
        if r["faces"] == 8 and "landmark" in r:
            ratio = hp["cpu_us_per_msg"] / r["landmark"]["cpu_us_per_msg"]
            out.append(
                {
                    "what": f"head-pose / landmark node CPU per message, 8 x {r['n_landmarks']}",
                    "value": ratio,
                    "limit": 1.0,
                    "lost": hp["lost"],
                    "met": ratio <= 1.0 and hp["lost"] == 0,
                }
            )
        if r["faces"] == 64:
            share = hp["cpu_us_per_answer"] * 1e-6 * r["faces"] * RATE_HZ
            out.append(
                {
                    "what": f"head-pose node, 64 x {r['n_landmarks']} at 30 Hz: CPU it asks of "
                    "one core",
                    "value": share,
                    "limit": 1.0,
                    "lost": hp["lost"],
                    "met": share <= 1.0 and hp["lost"] == 0,
                }
            )
    return out


def format_row(row: dict[str, Any]) -> str:
    """One line per node of a measurement."""
    parts = [f"F={row['faces']} N={row['n_landmarks']} (load {row['load_avg_1']}):"]
    for name in NODES:
        if name not in row:
            continue
        s = row[name]
        p99 = "nan" if s["p99_ms"] is None else f"{s['p99_ms']:.2f}"
        parts.append(
            f"  {name}: cpu {100 * s['cpu_fraction_of_one_core']:.1f} % "
            f"({s['cpu_us_per_msg']:.0f} us/msg), "
            f"lost {s['lost']}/{s['sent']}, p99 {p99} ms"
        )
    return "\n".join(parts)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="4 s per measurement")
    parser.add_argument("--faces", type=int, nargs="+", default=list(FACES))
    parser.add_argument("--landmarks", type=int, nargs="+", default=list(LANDMARKS))
    parser.add_argument("--duration-s", type=float, help="measurement time per (F, N), s")
    parser.add_argument("--keep", action="store_true", help="keep the node logs")
    parser.add_argument(
        "--executor",
        default="single_threaded",
        choices=["single_threaded", "events"],
        help="FACE_FILTER_EXECUTOR of both nodes",
    )
    parser.add_argument(
        "--nodes", nargs="+", default=list(DEFAULT_NODES), choices=list(NODES), help="nodes run"
    )
    return parser


if __name__ == "__main__":
    main_for(run, build_parser)
