"""Session set-up shared by every test module."""
from __future__ import annotations

from collections.abc import Iterator

import pytest
from ros_env import clean_shared_memory_zombies


@pytest.fixture(scope="session", autouse=True)
def shared_memory_left_clean() -> Iterator[None]:
    """Start without the Fast DDS shared-memory zombies earlier runs' killed processes left, and
    leave none of ours."""
    clean_shared_memory_zombies()
    yield
    clean_shared_memory_zombies()
