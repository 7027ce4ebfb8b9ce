"""``GET /api/v1/audit``: who did what and when (administrators only)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from server.app.access import AdminDep, ConsoleDep
from server.app.schemas import AuditOut, AuditPage

router = APIRouter(prefix="/api/v1", tags=["audit"])


@router.get("/audit")
def audit(who: AdminDep, console: ConsoleDep,
          offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
          limit: Annotated[int, Query(ge=1, le=1000)] = 100,
          object_type: Annotated[str | None, Query(max_length=40)] = None) -> AuditPage:
    rows, total = console.store.list_audit(offset, limit, object_type)
    return AuditPage(items=[AuditOut(**r) for r in rows], total=total)
