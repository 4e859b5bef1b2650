"""pipeline.profiles: ``value = user's, else the profile's, else the table default``, and
``auto`` = real_faces on the real-face path (per-face topics under /humans/faces, namespace
faces, hri.input), paper elsewhere; replay resolves it as the nodes do."""

from __future__ import annotations

import pytest

from face_filter.pipeline.landmarks import landmark_params, landmark_settings
from face_filter.pipeline.profiles import (
    PROFILES,
    apply_profile,
    choose_profile,
    profile_values,
    with_profile_defaults,
)
from face_filter.tools.replay import replay_settings

DETECT_TOPIC = "/humans/faces/f00000/landmarks/measured"
REAL = PROFILES["real_faces"]["landmarks"]


@pytest.mark.parametrize(
    "kwargs, name, reason",
    [
        ({"input_topic": DETECT_TOPIC}, "real_faces", "auto: input under /humans/faces"),
        ({"face_id_source": "namespace"}, "real_faces", "auto: per-face topics under"),
        ({"hri_input": True}, "real_faces", "auto: hri.input"),
        (
            {
                "input_topic": "/robot/faces/a/landmarks/measured",
                "faces_namespace": "/robot/faces",
            },
            "real_faces",
            "auto: input under /robot/faces",
        ),
        ({"input_topic": "/landmarks/measured"}, "paper", "auto: /landmarks/measured is not"),
        ({"input_topic": "/humans/facesx/landmarks"}, "paper", "auto:"),
        ({"face_id_source": "frame_id"}, "paper", "auto:"),
    ],
)
def test_auto_is_real_faces_exactly_on_the_real_face_path(kwargs, name, reason):
    choice = choose_profile("auto", **kwargs)
    assert choice.name == name
    assert choice.reason.startswith(reason)
    assert choice.log_line == f"profile {name} ({choice.reason})"


def test_an_explicit_profile_is_kept_whatever_the_input():
    assert choose_profile("paper", input_topic=DETECT_TOPIC).name == "paper"
    assert choose_profile("real_faces", input_topic="/landmarks/measured").name == "real_faces"
    with pytest.raises(ValueError, match="invalid parameter 'profile' = 'papr'"):
        choose_profile("papr")


def test_user_value_over_profile_value_over_table_default():
    table = landmark_params("ukf")
    values = apply_profile({"model": "random_walk"}, "real_faces", "landmarks", table)
    settings = landmark_settings(values, "ukf")
    assert settings.model == "random_walk"  # the user's
    for name, value in REAL.items():  # the profile's, where the user set nothing
        if name != "model":
            assert settings.parameters[name] == value
    default = {row.name: row.default for row in table}
    untouched = set(default) - set(REAL) - {"model"}
    assert all(settings.parameters[n] == default[n] for n in untouched)  # the table's
    assert apply_profile({}, "paper", "landmarks", table) == {}
    with pytest.raises(KeyError):
        profile_values("real", "landmarks")


def test_declared_defaults_carry_the_profile():
    rows = {
        r.name: r for r in with_profile_defaults(landmark_params("ekf"), "real_faces", "landmarks")
    }
    for name, value in REAL.items():
        assert rows[name].default == value
    plain = {r.name: r for r in landmark_params("ekf")}
    assert rows["filter_type"] == plain["filter_type"]


@pytest.mark.parametrize("kind", ["ukf", "ekf", "hybrid", "one_euro"])
def test_replay_of_a_detect_bag_topic_runs_the_real_faces_profile(kind):
    node = f"{kind}_node" if kind in ("ekf", "ukf") else "filter_node"
    real = replay_settings(kind, {}, node, warn=None, measured_topic=DETECT_TOPIC)
    paper = replay_settings(kind, {}, node, warn=None)
    assert real.profile.name == "real_faces" and paper.profile.name == "paper"
    assert real.filter_type == paper.filter_type == kind
    if kind != "one_euro":
        assert real.config.model == REAL["model"]
        assert paper.config.model == "random_walk"
    forced = replay_settings(
        kind, {"profile": "paper"}, node, warn=None, measured_topic=DETECT_TOPIC
    )
    assert forced.profile.name == "paper"
    assert {**forced.parameters, "profile": "auto"} == dict(paper.parameters)
