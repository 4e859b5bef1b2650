"""face-filter annotate: RTS labels in the UPNA layout, better than the measurement."""

import json

import numpy as np

from face_filter.cli import main
from face_filter.core.geometry.rigid_head import project_pinhole
from face_filter.data.sequence import open_database
from face_filter.data.synthetic import generate_database
from face_filter.data.upna import read_table
from face_filter.tools.annotate import landmarks_3d_path


def test_annotate_writes_a_loadable_upna_folder_with_better_labels(tmp_path):
    root = generate_database(tmp_path / "upna", users=1, videos=2, frames=120, seed=4)
    out = tmp_path / "labels"
    assert (
        main(["annotate", "--dataset", str(root), "--scenario", "outliers", "--out", str(out)])
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["videos"]) == 2
    for v in summary["videos"]:
        assert v["label_mse_mm2"] < 0.5 * v["measured_mse_mm2"]
    labels = open_database(out)
    assert labels.videos(1) == [1, 2]
    smoothed_mm = read_table(landmarks_3d_path(out, 1, 1), 162).reshape(-1, 54, 3)
    cam = labels.camera()
    np.testing.assert_allclose(
        labels.landmarks_2d(1, 1),
        project_pinhole(smoothed_mm, cam.focal_length, cam.principal_point),
        rtol=1e-12,
    )
    np.testing.assert_array_equal(labels.pose(1, 1), open_database(root).pose(1, 1))
