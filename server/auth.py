"""Bearer-token access control for the API.

With ``require_token`` on, every mutating endpoint (and, unless ``open_reads``,
every read) wants ``Authorization: Bearer <token>``. The token is the
configured ``api_token``, else the one in ``data_dir/api_token``, else a new
one generated on first start, written there readable by its owner only and
printed once; ``swarmlink up`` reads it from there.
"""

from __future__ import annotations

import logging
import os
import secrets
import sys
from pathlib import Path
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from server.settings import Settings

log = logging.getLogger(__name__)
TOKEN_FILE = "api_token"
_bearer = HTTPBearer(auto_error=False, description="The API token (see data_dir/api_token).")
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


def token_path(data_dir: Path) -> Path:
    return data_dir / TOKEN_FILE


def load_or_create_token(settings: Settings) -> str:
    """The API token: configured, stored, or new (written owner-only, printed once)."""
    if settings.api_token:
        return settings.api_token
    path = token_path(settings.data_dir)
    if path.exists():
        return path.read_text().strip()
    path.parent.mkdir(parents=True, exist_ok=True)
    token = secrets.token_urlsafe(32)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    print(f"swarmlink: new API token (also in {path}): {token}", file=sys.stderr)
    log.warning("generated an API token in %s", path)
    return token


def _check(request: Request, credentials: HTTPAuthorizationCredentials | None) -> None:
    token: str | None = getattr(request.app.state, "token", None)
    if token is None:
        return
    given = credentials.credentials if credentials is not None else ""
    if not secrets.compare_digest(given.encode(), token.encode()):
        raise HTTPException(
            401, detail="a valid bearer token is required", headers={"WWW-Authenticate": "Bearer"}
        )


def require_write(request: Request, credentials: Credentials) -> None:
    """Dependency of every mutating endpoint."""
    _check(request, credentials)


def require_read(request: Request, credentials: Credentials) -> None:
    """Dependency of every read-only endpoint (open when ``open_reads`` is set)."""
    if not request.app.state.settings.open_reads:
        _check(request, credentials)


def stream_allowed(headers: dict[str, str], query: dict[str, str], app_state: object) -> bool:
    """For a WebSocket (no dependency can answer 401): the token, as header or ``?token=``."""
    token: str | None = getattr(app_state, "token", None)
    if token is None or app_state.settings.open_reads:  # type: ignore[attr-defined]
        return True
    given = query.get("token") or headers.get("authorization", "").removeprefix("Bearer ")
    return secrets.compare_digest(given.encode(), token.encode())
