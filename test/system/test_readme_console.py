"""The README's venv console (rclpy's parameter and service clients in place of the ``ros2``
command line, which the venv lacks) runs against a live ukf_node and does what it says."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def console_code() -> str:
    text = README.read_text()
    block = re.search(
        r"<!-- venv-console:begin -->\n```python\n(.*?)```\n<!-- venv-console:end -->", text, re.S
    )
    assert block, "README has no venv-console block"
    return block.group(1)


def test_the_readme_console_describes_sets_resets_and_echoes(launch, ros_env, tmp_path):
    node = launch("ukf_node")
    script = tmp_path / "console.py"
    script.write_text(console_code())
    done = subprocess.run(
        [sys.executable, str(script)], env=ros_env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "ParameterDescriptor(name='ukf.alpha'" in out
    assert "SetParametersResult(successful=True" in out
    assert "Trigger_Response(success=True" in out
    assert "DiagnosticArray(" in out
    assert node.alive()
