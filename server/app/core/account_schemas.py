"""Request and response models of the account routes that the older ``schemas`` module does
not hold: one's own password change, and the tokens an administrator sees."""

from __future__ import annotations

from pydantic import BaseModel, Field

from server.app.core.schemas import Strict


class PasswordIn(Strict):
    current_password: str = Field(min_length=1, max_length=200)
    new_password: str = Field(min_length=10, max_length=200)


class UserTokenOut(BaseModel):
    """An API token as an administrator sees it (never its secret)."""
    id: int
    user_id: int
    name: str
    created_at: float
    revoked_at: float | None = None
