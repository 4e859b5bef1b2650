"""UPNA-layout loader (face_filter.data.upna): synthetic database round trip, error messages."""

import numpy as np
import pytest
import scipy.io

from face_filter.core.geometry.rigid_head import project_pinhole
from face_filter.data.synthetic import (
    CAMERA,
    generate_database,
    synthetic_sequence,
    synthetic_user_model,
)
from face_filter.data.upna import DatasetError, UpnaDatabase, read_camera, read_table

FRAMES = 30


@pytest.fixture(scope="module")
def small_db(tmp_path_factory):
    root = tmp_path_factory.mktemp("db") / "upna"
    return UpnaDatabase(generate_database(root, users=2, videos=12, frames=FRAMES, seed=5))


def _user_folder(tmp_path):
    folder = tmp_path / "User_01"
    folder.mkdir()
    return folder


def test_lists_users_and_videos(small_db):
    assert small_db.users() == [1, 2]
    assert small_db.videos(2) == list(range(1, 13))


@pytest.mark.parametrize("user, video", [(1, 1), (1, 6), (2, 9), (2, 12)])
def test_round_trip_equals_generator_arrays(small_db, user, video):
    seq = synthetic_sequence(user, video, frames=FRAMES, seed=5)
    pose = small_db.pose(user, video)
    assert pose.shape == (FRAMES, 6)
    np.testing.assert_allclose(pose, seq.pose, rtol=1e-12, atol=0)
    np.testing.assert_allclose(
        small_db.pose(user, video, zeroed=True), pose - pose[0], rtol=0, atol=1e-9
    )
    landmarks = small_db.landmarks_3d_mm(user, video)
    assert landmarks.shape == (FRAMES, 54, 3)
    np.testing.assert_allclose(landmarks, seq.landmarks_3d_mm, rtol=1e-9, atol=0)
    pixels = small_db.landmarks_2d(user, video)
    assert pixels.shape == (FRAMES, 54, 2)
    np.testing.assert_array_equal(pixels, seq.landmarks_2d_px)
    camera = small_db.camera()
    projected = project_pinhole(landmarks, camera.focal_length, camera.principal_point)
    np.testing.assert_allclose(pixels, projected, rtol=0, atol=0.5e-4 + 1e-9)  # written at 1e-4 px


def test_camera_and_face_model(small_db):
    camera = small_db.camera()
    np.testing.assert_array_equal(camera.focal_length, CAMERA.focal_length)
    np.testing.assert_array_equal(camera.principal_point, [640.0, 360.0])
    assert camera.focal_length.shape == (2,)
    with pytest.raises(ValueError, match="read-only"):
        camera.principal_point[0] = 0.0
    np.testing.assert_array_equal(small_db.face_model(2), synthetic_user_model(2, seed=5))


def test_rotation_order_reaches_landmarks(small_db):
    # video 7 combines rotations, so another order gives other landmarks
    diff = small_db.landmarks_3d_mm(1, 7, order="xyz") - small_db.landmarks_3d_mm(1, 7)
    assert np.abs(diff).max() > 1.0


def test_face_model_path_overrides_every_user(small_db, tmp_path):
    override = tmp_path / "model.txt"
    override.write_text("".join("1\t2\t3\t\n" for _ in range(54)))
    db = UpnaDatabase(small_db.root, face_model_path=override)
    np.testing.assert_array_equal(db.face_model(1), np.tile([1.0, 2.0, 3.0], (54, 1)))
    np.testing.assert_array_equal(db.face_model(2), db.face_model(1))


@pytest.mark.parametrize("shape", [(1, 2), (2, 1), (2,)])
def test_camera_accepts_matlab_shapes(tmp_path, shape):
    path = tmp_path / "Camera_parameters.mat"
    scipy.io.savemat(
        path,
        {
            "focal_length": np.array([1100.0, 1090.0]).reshape(shape),
            "principal_point": np.array([639.5, 359.5]).reshape(shape),
        },
        oned_as="column",
    )
    camera = read_camera(path)
    np.testing.assert_array_equal(camera.focal_length, [1100.0, 1090.0])
    np.testing.assert_array_equal(camera.principal_point, [639.5, 359.5])


def test_camera_with_wrong_size_or_missing_variable(tmp_path):
    path = tmp_path / "Camera_parameters.mat"
    scipy.io.savemat(
        path, {"focal_length": np.array([1.0, 2.0, 3.0]), "principal_point": np.zeros(2)}
    )
    with pytest.raises(DatasetError, match="focal_length must hold 2 values"):
        read_camera(path)
    scipy.io.savemat(path, {"focal_length": np.ones(2)})
    with pytest.raises(DatasetError, match="principal_point"):
        read_camera(path)


def test_trailing_tab_trailing_blank_lines_and_spaces_are_accepted(tmp_path):
    path = tmp_path / "table.txt"
    path.write_text("1\t2.5\t-3e2\t\n4 5\t6\n\n  \n")
    np.testing.assert_array_equal(read_table(path, 3), [[1.0, 2.5, -300.0], [4.0, 5.0, 6.0]])


def test_blank_line_between_rows_names_file_and_line(tmp_path):
    path = tmp_path / "table.txt"
    path.write_text("1\t2\t3\t\n\n4\t5\t6\t\n")
    with pytest.raises(DatasetError, match=r"table\.txt, line 2: blank line between rows"):
        read_table(path, 3)


def test_last_row_cut_inside_a_number_names_file_and_line(tmp_path):
    path = tmp_path / "table.txt"
    path.write_text("1\t2\t3.25\t\n4\t5\t6.7")  # was 6.75 and its tab and newline
    with pytest.raises(DatasetError, match=r"table\.txt, line 2: the last row is cut short"):
        read_table(path, 3)


def test_last_line_without_newline_is_accepted_where_no_row_has_a_trailing_tab(tmp_path):
    path = tmp_path / "table.txt"
    path.write_text("1 2 3\n4 5 6")
    np.testing.assert_array_equal(read_table(path, 3), [[1, 2, 3], [4, 5, 6]])


@pytest.mark.parametrize(
    "content",
    [b"", b"MATLAB 5.0 MAT-file" + bytes(108) + bytes(range(256)) * 4, b"not a mat file at all"],
    ids=["empty", "garbled-after-header", "text"],
)
def test_garbled_camera_file_names_it(tmp_path, content):
    path = tmp_path / "Camera_parameters.mat"
    path.write_bytes(content)
    with pytest.raises(DatasetError, match=r"cannot read .*Camera_parameters\.mat as a MATLAB"):
        read_camera(path)


def test_missing_file_names_it_and_the_expected_layout(tmp_path):
    _user_folder(tmp_path)
    with pytest.raises(DatasetError) as err:
        UpnaDatabase(tmp_path).pose(1, 3)
    message = str(err.value)
    assert "user_01_video_03_groundtruth3D.txt" in message
    assert "missing file" in message and "User_XX/user_XX_model3D.txt" in message


def test_wrong_column_count_names_file_and_line(tmp_path):
    path = _user_folder(tmp_path) / "user_01_video_01_groundtruth3D.txt"
    path.write_text("1\t2\t3\t4\t5\t6\t\n1\t2\t3\t4\t5\t6\t\n1\t2\t3\t4\t5\t\n")
    expected = r"user_01_video_01_groundtruth3D\.txt, line 3: expected 6 columns, found 5"
    with pytest.raises(DatasetError, match=expected):
        UpnaDatabase(tmp_path).pose(1, 1)


def test_non_numeric_value_names_file_line_and_value(tmp_path):
    path = _user_folder(tmp_path) / "user_01_video_02_groundtruth2D.txt"
    rows = ["\t".join(["1.0"] * 108) for _ in range(4)]
    rows[2] = rows[2].replace("1.0", "abc", 1)
    path.write_text("\t\n".join(rows) + "\t\n")
    expected = r"groundtruth2D\.txt, line 3, column 1: non-numeric value 'abc'"
    with pytest.raises(DatasetError, match=expected):
        UpnaDatabase(tmp_path).landmarks_2d(1, 2)


def test_non_finite_value_is_rejected(tmp_path):
    path = tmp_path / "table.txt"
    path.write_text("1\t2\n3\tnan\n")
    with pytest.raises(DatasetError, match="line 2: non-finite"):
        read_table(path, 2)


def test_empty_file_is_rejected(tmp_path):
    path = _user_folder(tmp_path) / "user_01_video_01_groundtruth3D_zeroed.txt"
    path.write_text("\n\t\n")
    with pytest.raises(DatasetError, match="zeroed.txt: empty file"):
        UpnaDatabase(tmp_path).pose(1, 1, zeroed=True)


def test_face_model_with_wrong_row_count(tmp_path):
    (_user_folder(tmp_path) / "user_01_model3D.txt").write_text("1\t2\t3\t\n" * 53)
    with pytest.raises(DatasetError, match="model3D.txt: expected 54 rows"):
        UpnaDatabase(tmp_path).face_model(1)


def test_missing_root_user_and_videos(tmp_path):
    with pytest.raises(DatasetError, match="is not a directory"):
        UpnaDatabase(tmp_path / "nowhere")
    with pytest.raises(DatasetError, match="no User_XX folder"):
        UpnaDatabase(tmp_path).users()
    _user_folder(tmp_path)
    db = UpnaDatabase(tmp_path)
    with pytest.raises(DatasetError, match=r"User_02; users found: \[1\]"):
        db.videos(2)
    with pytest.raises(DatasetError, match="no user_01_video_YY_groundtruth3D.txt"):
        db.videos(1)
    with pytest.raises(DatasetError, match="Camera_parameters.mat"):
        db.camera()
