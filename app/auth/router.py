from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response, status

from app.auth import service
from app.auth.deps import SESSION_COOKIE, Admin, Public, Viewer, client_address
from app.auth.roles import Via
from app.auth.schemas import (
    LoginRequest,
    Me,
    SignedIn,
    TokenCreate,
    TokenCreated,
    TokenRead,
    UserCreate,
    UserRead,
    UserUpdate,
)
from app.core.db import MAX_ID
from app.core.deps import TOTAL_HEADER, Context, DefaultPaging, Id

router = APIRouter(tags=["access"])


@router.post(
    "/api/auth/login",
    response_model=SignedIn,
    responses={
        401: {"description": "wrong name or password"},
        429: {"description": "too many failed logins for the account or the address"},
    },
)
def login(data: LoginRequest, request: Request, response: Response, ctx: Context, _: Public):
    """Sign in: sets the session cookie (HttpOnly, SameSite=Lax, Secure over HTTPS) and
    returns the CSRF token that every change made with it must send as `X-CSRF-Token`."""
    new = service.login(
        db=ctx.db,
        settings=ctx.settings,
        name=data.name,
        password=data.password,
        address=client_address(request),
    )
    response.set_cookie(
        SESSION_COOKIE,
        new.secret,
        max_age=int(ctx.settings.session_ttl_s),
        path="/",
        httponly=True,
        samesite="lax",
        secure=request.url.scheme == "https",
    )
    response.headers["Cache-Control"] = "no-store"
    return SignedIn(
        user=UserRead.of(new.user), csrf_token=new.csrf_token, expires_at=new.expires_at
    )


@router.post("/api/auth/logout", status_code=status.HTTP_204_NO_CONTENT)
def logout(request: Request, ctx: Context, actor: Viewer) -> Response:
    """End this browser session (its cookie is refused from now on, wherever it is copied)."""
    service.logout(db=ctx.db, actor=actor)
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    response.delete_cookie(
        SESSION_COOKIE,
        path="/",
        httponly=True,
        samesite="lax",
        secure=request.url.scheme == "https",
    )
    return response


@router.get("/api/auth/me", response_model=Me)
def me(request: Request, response: Response, actor: Viewer) -> Me:
    response.headers["Cache-Control"] = "no-store"
    return Me(
        id=actor.user_id,
        name=actor.name,
        role=actor.role,
        via=str(actor.via),
        csrf_token=getattr(request.state, "csrf_token", None) if actor.via == Via.session else None,
    )


@router.get(
    "/api/tokens", response_model=list[TokenRead], responses={200: {"headers": TOTAL_HEADER}}
)
def list_tokens(
    ctx: Context,
    response: Response,
    page: DefaultPaging,
    actor: Viewer,
    user_id: Annotated[
        int | None,
        Query(ge=0, le=MAX_ID, description="admins: this user's tokens; 0: everyone's"),
    ] = None,
) -> list[TokenRead]:
    """Your API tokens (never their secrets), revoked ones included; 100 a page unless asked."""
    tokens, total = service.list_tokens(
        db=ctx.db, actor=actor, user_id=user_id, limit=page.limit, offset=page.offset
    )
    response.headers["X-Total-Count"] = str(total)
    return [TokenRead.of(t) for t in tokens]


@router.post(
    "/api/tokens",
    status_code=status.HTTP_201_CREATED,
    response_model=TokenCreated,
    responses={
        403: {"description": "a role above the owner's or yours"},
        404: {"description": "no such user (user_id)"},
    },
)
def create_token(data: TokenCreate, ctx: Context, actor: Viewer) -> TokenCreated:
    """A new API token; its secret is in this answer only."""
    new = service.create_token(
        db=ctx.db,
        actor=actor,
        name=data.name,
        role=data.role,
        expires_in_days=data.expires_in_days,
        user_id=data.user_id,
    )
    return TokenCreated(**TokenRead.of(new.token).model_dump(), token=new.secret)


@router.delete("/api/tokens/{token_id}", status_code=status.HTTP_204_NO_CONTENT)
def revoke_token(token_id: Id, ctx: Context, actor: Viewer) -> Response:
    """Revoke one of your tokens (admins: anyone's); it is refused from now on."""
    service.revoke_token(db=ctx.db, actor=actor, token_id=token_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/api/users", response_model=list[UserRead], responses={200: {"headers": TOTAL_HEADER}})
def list_users(ctx: Context, response: Response, page: DefaultPaging, _: Admin) -> list[UserRead]:
    """Users, oldest first; 100 a page unless asked."""
    users, total = service.list_users(db=ctx.db, limit=page.limit, offset=page.offset)
    response.headers["X-Total-Count"] = str(total)
    return [UserRead.of(u) for u in users]


@router.post("/api/users", status_code=status.HTTP_201_CREATED, response_model=UserRead)
def create_user(data: UserCreate, ctx: Context, actor: Admin) -> UserRead:
    user = service.create_user(
        db=ctx.db, actor=actor, name=data.name, role=data.role, password=data.password
    )
    return UserRead.of(user)


@router.get("/api/users/{user_id}", response_model=UserRead)
def get_user(user_id: Id, ctx: Context, _: Admin) -> UserRead:
    return UserRead.of(service.get_user(db=ctx.db, user_id=user_id))


@router.patch("/api/users/{user_id}", response_model=UserRead)
def update_user(user_id: Id, data: UserUpdate, ctx: Context, actor: Admin) -> UserRead:
    """Change a role, disable or enable, or set a password; each ends the user's sessions."""
    user = service.update_user(
        db=ctx.db,
        actor=actor,
        user_id=user_id,
        role=data.role,
        disabled=data.disabled,
        password=data.password,
    )
    return UserRead.of(user)
