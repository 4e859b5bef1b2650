"""Docs that cannot drift: every repository path a tracked file names exists, every relative
Markdown link reaches its file and heading, every executable is in the README's install section,
and bench/ stands on its own.

A path is a word that starts with ``docs/``, ``bench/``, ``config/`` or ``launch/`` (not inside a
longer path or URL); trailing punctuation is not part of it, and a word with ``<…>`` or ``{…}`` in
it is a template, not a path. ``*`` is a glob: at least one file must match it.
"""

from __future__ import annotations

import ast
import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ROOTS = ("docs", "bench", "config", "launch")
PATH = re.compile(r"(?<![\w.@/-])((?:" + "|".join(ROOTS) + r")/[\w./*<>{}-]*)")
TRAILING = ".,;:)'`\""
BINARY = {".png", ".jpg", ".mp4", ".mcap", ".db3"}


def tracked_files() -> list[Path]:
    """The files git tracks (the repository a clone gets), or, outside a checkout, every file
    below the root except the build products."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True, timeout=30
        ).stdout.decode()
        return [REPO / name for name in out.split("\0") if name]
    except (OSError, subprocess.SubprocessError):
        skip = {".git", ".venv", ".venv-detector", "build", "install", "log", "out"}
        return [
            p
            for p in REPO.rglob("*")
            if p.is_file()
            and not skip & set(p.relative_to(REPO).parts)
            and "__pycache__" not in p.parts
        ]


def named_paths(text: str) -> set[str]:
    """The repository paths ``text`` names (module docstring); a folder without its last ``/``."""
    paths = {m.group(1).rstrip(TRAILING).rstrip("/") for m in PATH.finditer(text)}
    return {p for p in paths if not any(c in p for c in "<>{}")}


def test_named_paths_are_read_as_meant():
    text = (
        "see docs/results/POSE.md, `bench/common.py`; bench/<group>/<name>.py and "
        "https://x.org/docs/a.md and face_filter/docs/x.md; bench/results/a_*.json; "
        "(`bench/reliability/`)."
    )
    assert named_paths(text) == {
        "docs/results/POSE.md",
        "bench/common.py",
        "bench/results/a_*.json",
        "bench/reliability",
    }


def missing_paths() -> dict[str, list[str]]:
    """{named path that does not exist: the files that name it} (this file's made-up examples
    aside)."""
    missing: dict[str, list[str]] = {}
    for file in tracked_files():
        if file.suffix in BINARY or not file.is_file() or file == Path(__file__).resolve():
            continue
        try:
            text = file.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for path in named_paths(text):
            exists = any(REPO.glob(path)) if "*" in path else (REPO / path).exists()
            if not exists:
                missing.setdefault(path, []).append(str(file.relative_to(REPO)))
    return missing


def test_every_docs_bench_config_and_launch_path_named_in_the_repository_exists():
    assert missing_paths() == {}


def heading_anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation other than ``-`` and ``_``
    dropped, spaces as ``-``."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(markdown: str) -> set[str]:
    """The anchors of the headings of ``markdown`` (outside fenced code)."""
    found, fenced = set(), False
    for line in markdown.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif line.startswith("#") and not fenced:
            found.add(heading_anchor(line.lstrip("#")))
    return found


def test_heading_anchors_are_githubs():
    assert heading_anchor(" Landmark filter nodes (`filter_node`, `ekf_node`, `ukf_node`)") == (
        "landmark-filter-nodes-filter_node-ekf_node-ukf_node"
    )
    assert anchors("# A b\n```\n# not a heading\n```\n## ROS4HRI frames\n") == {
        "a-b",
        "ros4hri-frames",
    }


def test_every_relative_markdown_link_reaches_its_file_and_heading():
    broken = []
    for file in tracked_files():
        if file.suffix != ".md" or not file.is_file():
            continue
        for target in re.findall(r"\]\(([^)\s]+)\)", file.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+:", target):
                continue  # a URL
            path, _, anchor = target.partition("#")
            dest = (file.parent / path) if path else file
            if not dest.exists():
                broken.append(f"{file.relative_to(REPO)}: {target} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest.read_text()):
                broken.append(f"{file.relative_to(REPO)}: {target} (no such heading)")
    assert broken == []


def console_scripts() -> list[str]:
    """The console scripts of setup.py's entry points (read with ``ast``, not run)."""
    tree = ast.parse((REPO / "setup.py").read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            match = re.fullmatch(r"\s*([\w-]+)\s*=\s*face_filter(\.\w+)+:\w+\s*", node.value)
            if match:
                names.append(match.group(1))
    return names


def install_section(readme: str) -> str:
    """The README's ``## Install`` section: what a user finds after installing."""
    return readme.split("\n## Install\n", 1)[1].split("\n## ", 1)[0]


def test_every_executable_is_named_in_the_readmes_install_section():
    scripts = console_scripts()
    assert {"face-filter", "ukf_node", "landmark_detector_node"} <= set(scripts)
    section = install_section((REPO / "README.md").read_text())
    absent = [n for n in scripts if not re.search(rf"(?<![\w-]){re.escape(n)}(?![\w-])", section)]
    assert absent == []


def test_bench_imports_nothing_from_test():
    """bench/ runs without test/ on the path: no module of bench imports a module of test/, and
    none edits sys.path."""
    test_modules = {p.stem for p in (REPO / "test").glob("*.py")}
    offenders = []
    for path in sorted((REPO / "bench").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                tops = {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and not node.level:
                tops = {(node.module or "").split(".")[0]}
            elif isinstance(node, ast.Attribute) and ast.unparse(node) == "sys.path":
                tops = {"sys.path"}
            else:
                continue
            offenders += [
                f"{path.relative_to(REPO)}: {t}" for t in tops & (test_modules | {"sys.path"})
            ]
    assert offenders == []
