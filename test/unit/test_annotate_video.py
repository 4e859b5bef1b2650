"""face-filter annotate BAG: labels, overlay, bag and summary of a bag as `face-filter detect`
writes it, made here from a synthetic turning head (the mean face model, known pose, noise)."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from face_filter.cli import main
from face_filter.core.geometry.rigid_head import rotation_matrices
from face_filter.data.face_model import mean_face_model
from face_filter.detector.geometry import Intrinsics

FPS, N_FRAMES, NOISE_M = 30.0, 60, 0.0015
GAP = slice(30, 33)  # frames where face f00000 is not detected (the smoother fills them)
LATE = 20  # face f00001 appears here
INTRINSICS = Intrinsics.default(320, 240)


def truth(n=N_FRAMES, offset_x=0.0):
    t = np.arange(n) / FPS
    yaw, pitch, roll = 25 * np.sin(2 * np.pi * 0.5 * t), 8 * np.sin(t), 4 * np.cos(t)
    R = rotation_matrices(roll, yaw, pitch)
    T = np.stack([offset_x + 0.02 * np.sin(t), 0.01 * np.cos(t), 0.6 + 0.0 * t], -1)
    points = np.einsum("tij,nj->tni", R, mean_face_model() / 1000.0) + T[:, None, :]
    return points, np.stack([roll, yaw, pitch], -1)


def project(points):
    i = INTRINSICS
    return np.stack(
        [
            i.fx * points[..., 0] / points[..., 2] + i.cx,
            i.fy * points[..., 1] / points[..., 2] + i.cy,
        ],
        -1,
    )


def write_bag(folder, faces):
    """A detect-style bag: CameraInfo and, per face, measured (m) and measured_2d (px), one
    message per frame, all-NaN where the face is not detected."""
    from face_filter.detector.command import camera_info_cdr, pixels_cdr
    from face_filter.io.bag import Rosbag2Writer, offered_qos_yaml
    from face_filter.io.pointcloud_cdr import pointcloud2_cdr

    cloud, qos = "sensor_msgs/msg/PointCloud2", offered_qos_yaml()
    with Rosbag2Writer(folder) as writer:
        writer.add_topic(
            "/camera/camera_info", "sensor_msgs/msg/CameraInfo", offered_qos_profiles=qos
        )
        for face_id in faces:
            for name in ("measured", "measured_2d"):
                writer.add_topic(
                    f"/humans/faces/{face_id}/landmarks/{name}", cloud, offered_qos_profiles=qos
                )
        for k in range(N_FRAMES):
            stamp = round(k * 1e9 / FPS)
            sec, nanosec = divmod(stamp, 10**9)
            writer.write("/camera/camera_info", camera_info_cdr(INTRINSICS, stamp, "cam"), stamp)
            for face_id, z in faces.items():
                base = f"/humans/faces/{face_id}/landmarks"
                writer.write(f"{base}/measured", pointcloud2_cdr(z[k], sec, nanosec, "cam"), stamp)
                writer.write(f"{base}/measured_2d", pixels_cdr(project(z[k]), stamp, "cam"), stamp)


@pytest.fixture(scope="module")
def head_bag(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bags")
    rng = np.random.default_rng(7)
    points, angles = truth()
    z0 = points + rng.normal(0, NOISE_M, points.shape)
    z0[GAP] = np.nan
    z1 = truth(offset_x=0.25)[0] + rng.normal(0, NOISE_M, points.shape)
    z1[:LATE] = np.nan
    write_bag(folder / "turning_head", {"f00000": z0, "f00001": z1})
    return folder / "turning_head", points, angles


@pytest.fixture(scope="module")
def annotated(head_bag, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "labels"
    assert main(["annotate", str(head_bag[0]), "--out", str(out), "--workers", "1"]) == 0
    return out


def read_labels(path):
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    return header, rows


def test_labels_cover_every_frame_of_each_face_with_pose_and_projected_landmarks(
    annotated, head_bag
):
    folder = annotated / "turning_head"
    assert sorted(p.name for p in folder.iterdir()) == [
        "README.txt",
        "bag",
        "labels.csv",
        "overlay.mp4",
        "summary.json",
    ]
    header, rows = read_labels(folder / "labels.csv")
    assert header[:17] == [
        "frame",
        "stamp_s",
        "face_id",
        "detected",
        "x_m",
        "y_m",
        "z_m",
        "qx",
        "qy",
        "qz",
        "qw",
        "yaw_deg",
        "yaw_sigma_deg",
        "pitch_deg",
        "pitch_sigma_deg",
        "roll_deg",
        "roll_sigma_deg",
    ]
    assert len(header) == 17 + 54 * 5 and header[17:22] == [
        "l0_x_m",
        "l0_y_m",
        "l0_z_m",
        "l0_u_px",
        "l0_v_px",
    ]
    assert len(rows) == N_FRAMES + (N_FRAMES - LATE)  # f00000 through its gap, f00001 from LATE
    f0 = [r for r in rows if r[2] == "f00000"]
    assert [int(r[0]) for r in f0] == list(range(N_FRAMES))
    assert [r[3] for r in f0[GAP]] == ["0", "0", "0"]
    values = np.array([[float(v) for v in r[4:]] for r in f0])
    # the head frame is the mean face's: the smoothed angles follow the true ones
    _, angles = head_bag[1], head_bag[2]
    yaw_err = np.abs(values[:, 7] - angles[:, 1])
    # annotate runs the real-face R (sigma_m 7 mm: the mean face's misfit on real faces) on this
    # head of 1.5 mm noise, so the turn is smoothed by its slow angular prior; the RTS's first and
    # last frames have data on one side only and carry that bias (2.8 deg seen), the rest do not
    ends = np.r_[:3, N_FRAMES - 3 : N_FRAMES]
    assert np.delete(yaw_err, ends).max() < 2.0, yaw_err
    assert yaw_err[ends].max() < 4.0, yaw_err
    assert np.all(values[:, 8] > 0) and np.all(values[:, 8] < 2.0)  # a 1-σ, degrees
    lm = values[:, 13:].reshape(N_FRAMES, 54, 5)
    np.testing.assert_allclose(lm[..., 3:], project(lm[..., :3]), rtol=1e-7)  # %.9g written
    # the smoothed landmarks are closer to the truth than the noise, in the gap too
    err = np.linalg.norm(lm[..., :3] - head_bag[1], axis=-1)
    assert err.mean() < 0.7 * NOISE_M * np.sqrt(3)
    assert err[GAP].mean() < 2 * NOISE_M * np.sqrt(3)
    assert "camera optical frame" in (folder / "README.txt").read_text()


def test_summary_reports_jitter_lag_and_coverage(annotated):
    summary = json.loads((annotated / "turning_head" / "summary.json").read_text())
    assert summary["frames"] == N_FRAMES and summary["overlay_frames"] == N_FRAMES
    assert summary["coverage_of_frames"] == 1.0 and summary["smoother"] == "rts"
    # the settings come from the one place of the real-face defaults
    from face_filter.pipeline.profiles import profile_values

    wanted = {
        **profile_values("real_faces", "landmarks"),
        **profile_values("real_faces", "annotate"),
    }
    for name, value in wanted.items():
        if name in summary["settings"]["landmarks"]:  # (coordinates is no FilterConfig field)
            assert summary["settings"]["landmarks"][name] == value
    assert summary["settings"]["landmarks"]["acceleration_noise_std"] == 0.1
    faces = {f["face_id"]: f for f in summary["faces"]}
    assert faces["f00000"]["frames"] == N_FRAMES and faces["f00000"]["frames_detected"] == 57
    assert faces["f00001"]["first_frame"] == LATE
    for face in faces.values():
        assert face["landmarks"]["jitter_ratio"] < 0.2
        assert abs(face["landmarks"]["lag_frames"]) < 0.5
    batch = json.loads((annotated / "batch.json").read_text())
    assert [item["status"] for item in batch["items"]] == ["ok"]


def test_bag_is_readable_by_rosbags_and_mcap(annotated):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    bag = annotated / "turning_head" / "bag"
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        smoothed = [c for c in reader.connections if c.topic.endswith("landmarks/smoothed")]
        _, _, raw = next(reader.messages(connections=smoothed[:1]))
        cloud = reader.deserialize(raw, smoothed[0].msgtype)
        pose_conn = [c for c in reader.connections if c.topic.endswith("head_pose/smoothed")]
        _, _, raw = next(reader.messages(connections=pose_conn[:1]))
        pose = reader.deserialize(raw, pose_conn[0].msgtype)
    assert counts["/humans/faces/f00000/landmarks/smoothed"] == N_FRAMES
    assert counts["/humans/faces/f00001/landmarks/smoothed"] == N_FRAMES - LATE
    assert counts["/humans/faces/f00000/head_pose/smoothed"] == N_FRAMES
    assert counts["/humans/faces/f00000/landmarks/measured"] == N_FRAMES  # the input, copied
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "var_x", "var_y", "var_z"]
    assert cloud.width == 54
    assert abs(pose.pose.pose.position.z - 0.6) < 0.05  # the head's centre, ~0.6 m away
    assert np.all(np.linalg.eigvalsh(pose.pose.covariance.reshape(6, 6)) > 0)
    with (bag / "bag_0.mcap").open("rb") as stream:
        n = sum(1 for _ in make_reader(stream).iter_messages())
    assert n == sum(counts.values())


def test_overlay_has_exactly_the_recordings_frames(annotated):
    from face_filter.tools.overlay import count_frames

    assert count_frames(annotated / "turning_head" / "overlay.mp4") == N_FRAMES


def test_smoothers_rank_by_jitter(head_bag, tmp_path):
    ratios = {}
    for smoother in ("rts", "fixed-lag", "none"):
        out = tmp_path / smoother
        argv = ["annotate", str(head_bag[0]), "--out", str(out), "--smoother", smoother]
        assert main(argv + ["--lag-frames", "5", "--workers", "1"]) == 0
        summary = json.loads((out / "turning_head" / "summary.json").read_text())
        ratios[smoother] = summary["faces"][0]["landmarks"]["jitter_ratio"]
    assert ratios["rts"] <= ratios["fixed-lag"] < ratios["none"] < 1.0, ratios


def test_a_bad_item_leaves_no_folder_and_bad_options_one_line(head_bag, tmp_path):
    from face_filter.io.bag import Rosbag2Writer

    empty = tmp_path / "corpus" / "empty"
    with Rosbag2Writer(empty) as writer:
        writer.add_topic("/chatter", "std_msgs/msg/String")
    (tmp_path / "corpus" / "copy").symlink_to(head_bag[0])
    out = tmp_path / "out"
    assert main(["annotate", str(tmp_path / "corpus"), "--out", str(out), "--workers", "1"]) == 1
    assert sorted(p.name for p in out.iterdir()) == ["batch.json", "copy"]
    items = {i["name"]: i for i in json.loads((out / "batch.json").read_text())["items"]}
    assert items["empty"]["status"] == "failed" and "landmarks/measured" in items["empty"]["error"]
    run = lambda *a: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "face_filter.cli", "annotate", *a], capture_output=True, text=True
    )
    bad = run(str(head_bag[0]), "--out", str(tmp_path / "x"), "--lag-frames", "-1")
    assert bad.returncode == 2
    assert bad.stderr.strip() == "face-filter annotate: error: --lag-frames must be >= 0, got -1"
    video = tmp_path / "clip.mp4"
    video.write_bytes(b"not a video")
    bad = run(str(video), "--out", str(tmp_path / "y"), "--detector-python", "/nope/python")
    assert bad.returncode == 2 and "no detector environment (/nope/python" in bad.stderr
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_a_stream_without_camera_info_takes_its_frames_from_the_faces(tmp_path):
    """A recorded live stream: a face publishes only while its id is open, no CameraInfo."""
    from face_filter.detector.command import pixels_cdr
    from face_filter.io.bag import Rosbag2Writer
    from face_filter.io.pointcloud_cdr import pointcloud2_cdr
    from face_filter.tools.annotate_input import read_recording

    points, _ = truth()
    bag = tmp_path / "stream"
    open_frames = {"a": range(5, 25), "b": range(15, 40)}
    with Rosbag2Writer(bag) as writer:
        for face_id in open_frames:
            for name in ("measured", "measured_2d"):
                writer.add_topic(
                    f"/humans/faces/{face_id}/landmarks/{name}", "sensor_msgs/msg/PointCloud2"
                )
        for k in range(40):
            stamp = 10**9 + round(k * 1e9 / FPS)
            sec, nanosec = divmod(stamp, 10**9)
            for face_id, frames in open_frames.items():
                if k in frames:
                    base = f"/humans/faces/{face_id}/landmarks"
                    cloud = pointcloud2_cdr(points[k], sec, nanosec, "cam")
                    writer.write(f"{base}/measured", cloud, stamp + 5_000_000)  # received later
                    writer.write(
                        f"{base}/measured_2d", pixels_cdr(project(points[k]), stamp, "cam"), stamp
                    )
    recording = read_recording(bag, "stream")
    assert recording.n_frames == 35 and recording.stamps_ns[0] == 10**9 + round(5e9 / FPS)
    assert recording.faces["a"].detected.sum() == 20 and recording.faces["b"].detected.sum() == 25
    assert recording.intrinsics.width == 640 and "no CameraInfo" in recording.notes[0]
    out = tmp_path / "out"
    assert main(["annotate", str(bag), "--out", str(out), "--workers", "1"]) == 0
    summary = json.loads((out / "stream" / "summary.json").read_text())
    assert summary["coverage_of_frames"] == 1.0 and summary["overlay_frames"] == 35


def test_a_corpus_of_bags_on_a_local_dask_cluster_matches_the_serial_run(
    head_bag, annotated, tmp_path
):
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    for name in ("one", "two"):  # copies: the batch runs one path once
        shutil.copytree(head_bag[0], corpus / name)
    out = tmp_path / "out"
    argv = ["annotate", str(corpus), "--out", str(out), "--workers", "2", "--scheduler", "local"]
    assert main(argv) == 0
    batch = json.loads((out / "batch.json").read_text())
    assert batch["engine"] == "dask" and [i["status"] for i in batch["items"]] == ["ok", "ok"]
    serial = (annotated / "turning_head" / "labels.csv").read_text()
    for name in ("one", "two"):
        assert (out / name / "labels.csv").read_text() == serial  # the same numbers, to the digit


def test_a_recording_without_any_face_gives_empty_labels_and_a_full_overlay(tmp_path):
    write_bag(tmp_path / "nobody", {})
    out = tmp_path / "out"
    assert main(["annotate", str(tmp_path / "nobody"), "--out", str(out), "--workers", "1"]) == 0
    summary = json.loads((out / "nobody" / "summary.json").read_text())
    assert summary["faces"] == [] and summary["coverage_of_frames"] == 0.0
    assert summary["overlay_frames"] == N_FRAMES and summary["notes"] == [
        "no face detected in any frame"
    ]
    assert len((out / "nobody" / "labels.csv").read_text().splitlines()) == 1  # the header
    batch = json.loads((out / "batch.json").read_text())
    assert batch["items"][0]["warnings"] == ["no face detected in any frame"]


def test_jitter_and_lag_definitions_on_known_signals():
    from face_filter.tools.annotate_smoothing import jitter, lag_frames, pearson_lag_frames

    rng = np.random.default_rng(1)
    t = np.arange(200)
    raw = np.stack([np.sin(t / 9.0), np.cos(t / 13.0)], -1)[:, None, :] + rng.normal(
        0, 0.01, (200, 1, 2)
    )
    late = np.roll(raw, 3, axis=0)  # est(t) = raw(t − 3): 3 frames late
    late[:3] = np.nan
    assert abs(pearson_lag_frames(late, raw) - 3.0) < 0.1
    assert abs(lag_frames(late, raw) - 3.0) < 0.1
    assert abs(pearson_lag_frames(raw, raw)) < 1e-9
    every = np.ones(200, dtype=bool)
    # Δ² is linear: half the signal has a quarter of the jitter, whatever the frames
    np.testing.assert_allclose(jitter(0.5 * raw, every), 0.25 * jitter(raw, every), rtol=1e-12)
    gaps = every.copy()
    gaps[50:60] = False
    assert jitter(raw, gaps) != jitter(raw, every)  # only triples of detected frames count
    assert np.isnan(pearson_lag_frames(raw[:2], raw[:2]))
