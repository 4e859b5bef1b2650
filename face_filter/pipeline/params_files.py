"""ROS parameter files (``--params-file``) as rcl reads them, for offline callers and warnings.

:func:`read_params_files` does not parse YAML itself: it starts a private rclpy ``Context`` with
``--ros-args --params-file PATH …``, creates a bare node of the given name in it (no parameter
services, no rosout) that declares every override, and returns the values rcl gave it. So
``face-filter replay`` gets exactly what the node of that name gets at start-up: rcl's node-name
matching (``/**``, ``*``, namespaces), its precedence (every matching entry applies, in the order
its key first appeared across the files and ``-p`` rules, so the last one wins), its typing of
scalars (quoted = string, ``yes``/``on`` = bool, …) and its errors.

:func:`params_file_problem` checks a file before rcl reads it, so that a folder, an unreadable
file or broken YAML is one line naming the file and what is wrong (rcl says "Error parsing a event
near line 0" for a folder, and logs a second line of its own); :func:`rcl_error_text` trims what
rcl says about the files it does parse but refuses (its C source locations).

:func:`file_has_entry_for` answers whether a file holds any entry that applies to a node (its
name, or a wildcard matching it): both the nodes and replay warn when it holds none, which is what
a misspelt node-name key looks like. The matching is rcl's: ``/**`` any number of name tokens,
``*`` part of one token, namespaces joined from nested keys.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

PARAMETERS_KEY = "ros__parameters"


def read_params_files(
    paths: Sequence[Path | str], node_fqn: str, rules: Sequence[str] = ()
) -> dict[str, Any]:
    """``{name: value}`` that the node ``node_fqn`` (``ukf_node`` or ``/ns/ukf_node``) gets from
    the parameter files ``paths`` and the ``-p`` ``rules`` (``NAME:=VALUE``, after the files, as
    on a node's command line; module docstring), ``use_sim_time`` left out unless set. ValueError
    (one line) for a file or rule rcl cannot read."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    namespace, _, name = node_fqn.rpartition("/")
    args = ["--ros-args"]
    for path in paths:
        problem = params_file_problem(path)
        if problem is not None:
            raise ValueError(f"cannot read parameter file {path} (--params-file): {problem}")
        args += ["--params-file", str(path)]
    for rule in rules:
        args += ["-p", rule]
    context = Context()
    try:
        rclpy.init(args=args, context=context)
    except RuntimeError as err:  # rclpy's RCLError: rcl's YAML parser refused a file or rule
        what = f"parameter file {' '.join(map(str, paths))} (--params-file)" if paths else ""
        if rules:
            what = (what + " / " if what else "") + f"-p {' -p '.join(rules)}"
        raise ValueError(f"cannot read {what}: {rcl_error_text(err)}") from None
    try:
        node = Node(
            name,
            namespace=namespace or "/",
            context=context,
            start_parameter_services=False,
            enable_rosout=False,
            automatically_declare_parameters_from_overrides=True,
        )
        try:
            overrides = set(node._parameter_overrides)
            return {
                key: parameter.value
                for key, parameter in node.get_parameters_by_prefix("").items()
                if key in overrides
            }
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def params_file_problem(path: Path | str) -> str | None:
    """Why the parameter file ``path`` cannot be used, in a few words, or None if rcl may read it:
    a folder, a file that cannot be read or is not UTF-8 text, YAML that does not parse (with its
    line and column), or a document that is not a mapping of node names."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except IsADirectoryError:
        return "it is a folder, not a YAML file"
    except UnicodeDecodeError as err:
        return f"not UTF-8 text (byte {err.start})"
    except OSError as err:
        return err.strerror or str(err)
    try:
        root = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or " ".join(str(err).split())
        return f"not valid YAML{where}: {problem}"
    if root is not None and not isinstance(root, dict):
        return (
            "expected a mapping of node names to ros__parameters, "
            f"got a YAML {type(root).__name__}"
        )
    return _structure_problem(root or {}, "")


def _structure_problem(mapping: dict, prefix: str) -> str | None:
    """rcl's layout rule: under node-name keys (nested for namespaces), every value sits in a
    ``ros__parameters`` mapping."""
    for key, value in mapping.items():
        where = f"{prefix}/{key}"
        if key == PARAMETERS_KEY:
            if value is not None and not isinstance(value, dict):
                return f"{where.lstrip('/')} must be a mapping of parameter names to values"
        elif isinstance(value, dict):
            problem = _structure_problem(value, where)
            if problem is not None:
                return problem
        else:
            return (
                f"{where.lstrip('/')} holds a value outside any ros__parameters "
                f"(expected NODE_NAME: {{{PARAMETERS_KEY}: {{name: value}}}})"
            )
    return None


def params_files_in(argv: Sequence[str]) -> list[str]:
    """The paths given to ``--params-file`` inside the ``--ros-args`` sections of ``argv``."""
    paths, in_ros_args = [], False
    for k, arg in enumerate(argv):
        if arg == "--ros-args":
            in_ros_args = True
        elif arg == "--":
            in_ros_args = False
        elif in_ros_args and arg == "--params-file" and k + 1 < len(argv):
            paths.append(argv[k + 1])
    return paths


def rcl_error_text(err: BaseException) -> str:
    """rcl's error on one line, without the C source locations it appends
    (``, at /project/src/parse.c:782``)."""
    text = " ".join(str(err).split())
    return re.sub(r",? at \S+\.c:\d+", "", text)


def file_has_entry_for(path: Path | str, node_fqn: str) -> bool:
    """True when the parameter file ``path`` has an entry (``ros__parameters`` under a node-name
    key) that applies to ``node_fqn`` (module docstring). A file that cannot be read counts as
    having one: rcl reports it."""
    try:
        root = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError):
        return True
    fqn = node_fqn if node_fqn.startswith("/") else f"/{node_fqn}"
    return any(_pattern(key).fullmatch(fqn) for key in _entry_keys(root, ""))


def _entry_keys(mapping: Any, prefix: str) -> list[str]:
    """The node-name keys (namespaces joined) that hold a ``ros__parameters`` mapping."""
    if not isinstance(mapping, dict):
        return []
    keys = []
    for key, value in mapping.items():
        if key == PARAMETERS_KEY:
            keys.append(prefix or "/")
        else:
            keys += _entry_keys(value, f"{prefix}/{str(key).strip('/')}")
    return keys


def _pattern(key: str) -> re.Pattern[str]:
    """rcl's node-name wildcards: ``**`` is any number of tokens, ``*`` part of one token."""
    regex = ""
    for token in key.strip("/").split("/"):
        regex += "(/[^/]+)*" if token == "**" else "/" + re.escape(token).replace(r"\*", "[^/]*")
    return re.compile(regex)
