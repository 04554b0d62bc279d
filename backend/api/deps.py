"""`Annotated` dependencies: settings, a database session per request, the write guard."""

from __future__ import annotations

import secrets
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Request, status
from sqlalchemy.orm import Session

from ..core.config import Settings


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings   # set by create_app
    return settings


def get_session(request: Request) -> Iterator[Session]:
    session = request.app.state.session_factory()
    try:
        yield session
    finally:
        session.close()


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_session)]


def require_token(settings: SettingsDep, authorization: Annotated[str | None, Header()] = None) -> None:
    """Writes need `Authorization: Bearer <token>` when a token is configured."""
    if settings.api_token is None:
        return
    expected = settings.api_token.get_secret_value()
    scheme, _, given = (authorization or "").partition(" ")
    # compare bytes: compare_digest refuses str with non-ASCII characters (a header is latin-1)
    if scheme.lower() != "bearer" or not secrets.compare_digest(given.strip().encode("utf-8", "surrogateescape"),
                                                                 expected.encode("utf-8")):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED,
                            "this workbench needs 'Authorization: Bearer <token>' for writes",
                            headers={"WWW-Authenticate": "Bearer"})


WriteGuard = Depends(require_token)
