"""The bearer token: generated on first start, stored with mode 0600 (unless configured)."""

from __future__ import annotations

import hmac
import logging
import os
import secrets
from pathlib import Path

from stair_grasp.api.errors import SettingsError

log = logging.getLogger(__name__)


def read_token(path: Path) -> str:
    """The stored token; SettingsError when there is none or it is unreadable."""
    try:
        token = path.read_text().strip()
    except OSError as exc:
        raise SettingsError(f"cannot read the API token at {path}: {exc.strerror}") from None
    if not token:
        raise SettingsError(f"the API token file {path} is empty")
    return token


def load_or_create_token(path: Path, configured: str = "") -> str:
    """The configured token, else the one stored at `path`, else a new one written there (0600)."""
    if configured:
        return configured
    if path.exists():
        return read_token(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    token = secrets.token_urlsafe(32)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:  # another process won the race: use its token
        return read_token(path)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    log.warning("generated an API token (shown once; `stair-grasp token` prints it): %s", token)
    return token


def token_matches(expected: str, authorization: str | None) -> bool:
    """Whether an Authorization header value carries the expected bearer token."""
    if not authorization:
        return False
    scheme, _, value = authorization.partition(" ")
    return scheme.lower() == "bearer" and hmac.compare_digest(value.strip(), expected)
