"""`GET /api/health`: liveness and the database answering (used by Docker's health check)."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import text

from ..deps import SessionDep
from ..routing import IdRoute

router = APIRouter(route_class=IdRoute, tags=["health"])


@router.get("/api/health")
def health(session: SessionDep) -> dict[str, str]:
    session.execute(text("SELECT 1"))
    return {"status": "ok"}
