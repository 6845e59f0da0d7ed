"""Scenario files for the config and load tests: the built-in default's text, edited and written."""

import pytest

from zenav.common.errors import ConfigError
from zenav.common.scenario.load import load
from zenav.models import SCENARIOS_DIR

DEFAULT_TEXT = (SCENARIOS_DIR / "default.toml").read_text()


def write_file(tmp_path, text: str, name: str = "broken.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def load_error(path) -> str:
    """The one-line ConfigError that loading `path` raises."""
    with pytest.raises(ConfigError) as info:
        load(str(path))
    message = str(info.value)
    assert "\n" not in message
    return message
