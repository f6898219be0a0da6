from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, StrictBool, model_validator

from app.auth.models import ApiToken, User
from app.auth.passwords import MAX_PASSWORD_CHARS, MIN_PASSWORD_CHARS
from app.auth.roles import Role
from app.auth.service import MAX_TOKEN_DAYS, NAME_PATTERN
from app.core.db import MAX_ID
from app.core.types import NO_NUL, UtcDateTime, numbers_only

UserName = Annotated[str, Field(min_length=1, max_length=64, pattern=NAME_PATTERN)]
Password = Annotated[
    str, Field(min_length=MIN_PASSWORD_CHARS, max_length=MAX_PASSWORD_CHARS, pattern=NO_NUL)
]


class LoginRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    # Any text: a wrong name is a failed login (counted), not a 422 that is not.
    name: Annotated[str, Field(max_length=200, pattern=NO_NUL)]
    password: Annotated[str, Field(max_length=MAX_PASSWORD_CHARS, pattern=NO_NUL)]


class UserRead(BaseModel):
    id: int
    name: str
    role: Role
    disabled: bool
    has_password: bool
    created_at: UtcDateTime

    @classmethod
    def of(cls, user: User) -> UserRead:
        return cls(
            id=user.id,
            name=user.name,
            role=Role(user.role),
            disabled=user.disabled,
            has_password=user.password_hash is not None,
            created_at=user.created_at,
        )


class Me(BaseModel):
    """Who the request acts as."""

    id: int | None = Field(description="the user's id; null for the bootstrap token")
    name: str
    role: Role
    via: str = Field(description="session, token or bootstrap")
    csrf_token: str | None = Field(
        None, description="send it as X-CSRF-Token with every change made with the cookie"
    )


class SignedIn(BaseModel):
    user: UserRead
    csrf_token: str
    expires_at: UtcDateTime


class UserCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: UserName
    role: Role
    password: Password | None = Field(None, description="none: only tokens can act as them")


class UserUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    role: Role | None = None
    disabled: StrictBool | None = None  # JSON true/false, not 1 or "yes"
    password: Password | None = None


class TokenCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _numbers(cls, data: Any) -> Any:
        return numbers_only(data, ("expires_in_days", "user_id"))

    name: Annotated[str, Field(min_length=1, max_length=100, pattern=r"^[^\x00]*\S[^\x00]*$")]
    role: Role | None = Field(None, description="at most the owner's; default the owner's")
    expires_in_days: Annotated[int, Field(ge=1, le=MAX_TOKEN_DAYS)] | None = None
    user_id: Annotated[int, Field(ge=1, le=MAX_ID)] | None = Field(
        None, description="admins: the user the token is for (default: yourself)"
    )


class TokenRead(BaseModel):
    id: int
    user_id: int
    name: str
    prefix: str = Field(description="the token's first characters, to tell it apart")
    role: Role
    created_at: UtcDateTime
    expires_at: UtcDateTime | None
    last_used_at: UtcDateTime | None = Field(description="to the minute")
    revoked_at: UtcDateTime | None

    @classmethod
    def of(cls, token: ApiToken) -> TokenRead:
        return cls(
            id=token.id,
            user_id=token.user_id,
            name=token.name,
            prefix=token.prefix,
            role=Role(token.role),
            created_at=token.created_at,
            expires_at=token.expires_at,
            last_used_at=token.last_used_at,
            revoked_at=token.revoked_at,
        )


class TokenCreated(TokenRead):
    token: str = Field(description="the secret: shown this once, never again")
