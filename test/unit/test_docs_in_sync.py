"""The ROS API tables of docs/DESIGN.md are what ``face_filter.nodes.ros_api_doc`` generates from
the nodes' parameter tables, so the docs cannot drift from the code; they are kept there only, and
the README links to them. After changing
a parameter, topic or description: ``.venv/bin/python -m face_filter.nodes.ros_api_doc``."""

import re
from pathlib import Path

import pytest

from face_filter.nodes import ros_api_doc
from face_filter.pipeline.head_pose import head_pose_params
from face_filter.pipeline.landmarks import landmark_params
from face_filter.pipeline.parameters import Param

ROOT = Path(__file__).resolve().parents[2]
BLOCKS = (
    "filter_node",
    "head_pose_node",
    "publisher_node",
    "evaluator_node",
    "landmark_detector_node",
)


@pytest.mark.parametrize("document", ros_api_doc.DOCUMENTS)
def test_committed_tables_are_the_generated_ones(document):
    text = (ROOT / document).read_text()
    assert ros_api_doc.update_text(text) == text, (
        f"{document} is out of date: run python -m face_filter.nodes.ros_api_doc"
    )


@pytest.mark.parametrize("document", ros_api_doc.DOCUMENTS)
def test_every_node_has_its_block(document):
    text = (ROOT / document).read_text()
    found = re.findall(r"<!-- ros-api:([a-z_]+):begin -->", text)
    assert sorted(found) == sorted(BLOCKS)


def test_the_tables_are_kept_once_and_the_readme_links_to_each_node():
    assert ros_api_doc.DOCUMENTS == ("docs/DESIGN.md",)
    skip = {".venv", ".venv-detector", "build", "install", "log", "out"}
    elsewhere = [
        str(path.relative_to(ROOT))
        for path in ROOT.rglob("*.md")
        if not skip & set(path.relative_to(ROOT).parts)
        and str(path.relative_to(ROOT)) not in ros_api_doc.DOCUMENTS
        and "<!-- ros-api:" in path.read_text()
    ]
    assert elsewhere == []
    readme = (ROOT / "README.md").read_text()
    for anchor in ("nodes-and-topics", "head_pose_node", "landmark_detector_node"):
        assert f"(docs/DESIGN.md#{anchor})" in readme


def test_every_parameter_of_every_node_has_a_row():
    tables = {name: api.tables for name, api in ros_api_doc.node_apis().items()}
    for block, by_executable in tables.items():
        rendered = ros_api_doc.render(block)
        for rows in by_executable.values():
            for row in rows:
                assert f"| `{row.name}` |" in rendered, (block, row.name)


def test_a_changed_description_makes_the_check_fail(tmp_path, monkeypatch):
    for document in ros_api_doc.DOCUMENTS:
        (tmp_path / document).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / document).write_text((ROOT / document).read_text())
    assert ros_api_doc.main(["--check", "--root", str(tmp_path)]) == 0
    (document,) = ros_api_doc.DOCUMENTS
    text = (tmp_path / document).read_text()
    (tmp_path / document).write_text(text.replace("| `ukf.alpha` |", "| `ukf.alfa` |"))
    assert ros_api_doc.main(["--check", "--root", str(tmp_path)]) == 1
    assert ros_api_doc.main(["--root", str(tmp_path)]) == 0
    assert (tmp_path / document).read_text() == text


def test_defaults_that_differ_between_the_landmark_executables_are_each_shown():
    table = ros_api_doc.parameter_table(ros_api_doc.node_apis()["filter_node"].tables)
    (row,) = [line for line in table.splitlines() if line.startswith("| `filter_type` |")]
    assert "`ekf` (filter_node); `ekf` (ekf_node); `ukf` (ukf_node)" in row
    (alpha,) = [line for line in table.splitlines() if line.startswith("| `ukf.alpha` |")]
    assert "| double | `0.001` | — | [1e-06, 1.0] | live |" in alpha


def test_units_come_from_the_descriptions():
    landmark = {row.name: ros_api_doc.unit(row) for row in landmark_params()}
    pose = {row.name: ros_api_doc.unit(row) for row in head_pose_params()}
    assert landmark["dt"] == "s"
    assert landmark["measurement_noise_std"] == "m"
    assert landmark["velocity_noise_std"] == "m/s"
    assert landmark["initial_covariance"] == "m^2"
    assert landmark["one_euro.min_cutoff"] == "Hz"
    assert pose["pose.angular_acceleration_noise_std"] == "rad/s^2"
    assert pose["camera.fx"] == "px"
    assert ros_api_doc.unit(Param("x", 1.0, "No unit named here")) == "—"


def test_table_cells_escape_markdown():
    row = Param("p", "", "a | b, <id> *x*", read_only=True)
    line = ros_api_doc.parameter_table({"n": (row,)}).splitlines()[-1]
    assert "a \\| b, &lt;id&gt; \\*x\\*" in line
    assert line.count(" | ") == 6
