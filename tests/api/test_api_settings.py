"""The API's settings: defaults, environment, bad values."""

from __future__ import annotations

from pathlib import Path

import pytest

from stair_grasp.api.errors import SettingsError
from stair_grasp.api.settings import ApiSettings
from stair_grasp.common.runtime import DEFAULT_HTTP_PORT


def test_defaults_bind_loopback_on_the_documented_port(tmp_path: Path) -> None:
    s = ApiSettings.from_env({"STAIR_DATA_DIR": str(tmp_path)})
    assert (s.host, s.port) == ("127.0.0.1", DEFAULT_HTTP_PORT)
    assert s.database == tmp_path / "jobs.sqlite3"
    assert s.token_file == tmp_path / "token"
    assert s.required_services == ("perception", "grasp_planner", "arm_driver")
    assert not s.access_log


def test_environment_overrides(tmp_path: Path) -> None:
    s = ApiSettings.from_env(
        {
            "STAIR_API_PORT": "9000",
            "STAIR_API_HOST": "0.0.0.0",
            "STAIR_API_DB_PATH": str(tmp_path / "x.db"),
            "STAIR_API_REQUIRED_SERVICES": "perception, arm_driver",
            "STAIR_EXEC_SCENE_TIMEOUT": "2.5",
            "STAIR_EXEC_TOP_K": "3",
            "STAIR_API_ACCESS_LOG": "on",
        }
    )
    assert s.port == 9000 and s.host == "0.0.0.0"
    assert s.database == tmp_path / "x.db"
    assert s.required_services == ("perception", "arm_driver")
    assert s.executive.scene_timeout == 2.5 and s.executive.top_k == 3
    assert s.access_log


@pytest.mark.parametrize(
    "env",
    [
        {"STAIR_API_PORT": "http"},
        {"STAIR_API_PORT": "70000"},
        {"STAIR_API_TOKEN": "short"},
        {"STAIR_EXEC_TOP_K": "1.5"},
    ],
)
def test_bad_values_are_settings_errors(env: dict[str, str]) -> None:
    with pytest.raises(SettingsError):
        ApiSettings.from_env(env)
