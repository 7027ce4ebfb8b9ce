"""``GET /api/v1/health``: no authentication; what a monitor needs and nothing more."""

from __future__ import annotations

from importlib.metadata import version

from fastapi import APIRouter
from pydantic import BaseModel

from server.app.access import ConsoleDep
from server.app.core.settings import RESEARCH_NOTICE

router = APIRouter(prefix="/api/v1", tags=["health"])


class Health(BaseModel):
    status: str
    version: str
    schema_version: int
    setup_needed: bool
    running_sessions: int
    notice: str


@router.get("/health")
async def health(console: ConsoleDep) -> Health:
    return Health(status="ok", version=version("exoconsole"),
                  schema_version=console.db.version, setup_needed=console.still_needs_setup(),
                  running_sessions=len(console.sessions), notice=RESEARCH_NOTICE)
