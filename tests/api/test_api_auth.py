"""The bearer token: created once with mode 0600, reused, configured tokens never written."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest

from stair_grasp.api.auth import load_or_create_token, read_token, token_matches
from stair_grasp.api.errors import SettingsError


def test_token_is_generated_once_with_mode_0600(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "token"
    token = load_or_create_token(path)
    assert len(token) >= 32
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert load_or_create_token(path) == token
    assert read_token(path) == token


def test_configured_token_is_used_and_not_stored(tmp_path: Path) -> None:
    path = tmp_path / "token"
    assert load_or_create_token(path, "configured-token-123") == "configured-token-123"
    assert not path.exists()


def test_unreadable_or_empty_token_is_a_settings_error(tmp_path: Path) -> None:
    with pytest.raises(SettingsError, match="cannot read"):
        read_token(tmp_path / "missing")
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(SettingsError, match="empty"):
        read_token(tmp_path / "empty")


@pytest.mark.parametrize(
    ("header", "ok"),
    [
        ("Bearer secret-token", True),
        ("bearer secret-token", True),
        ("Bearer  secret-token ", True),
        ("Bearer wrong", False),
        ("Basic secret-token", False),
        ("secret-token", False),
        ("", False),
        (None, False),
    ],
)
def test_token_matches(header: str | None, ok: bool) -> None:
    assert token_matches("secret-token", header) is ok
