"""`python -m app users ...`: manage users on the server itself (no credential needed: whoever
runs it can read the database anyway). Each change is in the audit trail as `cli:<os user>`."""

from __future__ import annotations

import argparse
import getpass
import sys

from app.auth import passwords, service
from app.auth.roles import ROLES, Actor, Role, Via
from app.core.config import Settings
from app.core.db import Database
from app.core.errors import DomainError


def add_parser(sub: argparse._SubParsersAction) -> None:
    users = sub.add_parser("users", help="create and manage users (roles, passwords, tokens)")
    cmd = users.add_subparsers(dest="users_command", required=True)
    create = cmd.add_parser(
        "create", help="a new user; prints a password and, on the last line, an API token"
    )
    create.add_argument("name")
    create.add_argument("--role", required=True, choices=[str(r) for r in ROLES])
    password = create.add_mutually_exclusive_group()
    password.add_argument("--password-stdin", action="store_true", help="read the password")
    password.add_argument(
        "--no-password", action="store_true", help="a service account: tokens only, no login"
    )
    cmd.add_parser("list", help="every user with role and state")
    set_role = cmd.add_parser("set-role", help="change a user's role (ends their sessions)")
    set_role.add_argument("name")
    set_role.add_argument("role", choices=[str(r) for r in ROLES])
    for name, text in (
        ("disable", "refuse the user's logins and tokens"),
        ("enable", "undo disable"),
    ):
        cmd.add_parser(name, help=text).add_argument("name")
    reset = cmd.add_parser("reset-password", help="a new password (printed); ends sessions")
    reset.add_argument("name")
    reset.add_argument("--password-stdin", action="store_true", help="read the password")


def run(args: argparse.Namespace, settings: Settings) -> int:
    db = Database.from_settings(settings)
    actor = Actor.local(f"cli:{getpass.getuser()}"[:64], Via.cli)
    try:
        return _run(args, db, actor)
    except DomainError as exc:
        print(f"error: {exc.detail}", file=sys.stderr)
        return 2
    finally:
        db.dispose()


def _password(args: argparse.Namespace) -> tuple[str, bool]:
    """The password to set, and whether it was generated (then it is printed)."""
    if getattr(args, "password_stdin", False):
        return sys.stdin.readline().rstrip("\n"), False
    return passwords.generate_password(), True


def _run(args: argparse.Namespace, db: Database, actor: Actor) -> int:
    command = args.users_command
    if command == "list":
        print(f"{'id':>4}  {'name':<24} {'role':<9} state")
        for user in service.list_users(db=db)[0]:
            state = "disabled" if user.disabled else "active"
            if user.password_hash is None:
                state += ", no password"
            print(f"{user.id:>4}  {user.name:<24} {user.role:<9} {state}")
        return 0
    if command == "create":
        password, generated = (None, False) if args.no_password else _password(args)
        user = service.create_user(
            db=db, actor=actor, name=args.name, role=Role(args.role), password=password
        )
        new = service.create_token(db=db, actor=actor, name="first token", user_id=user.id)
        print(f"created user {user.name} ({user.role}), id {user.id}")
        if generated:
            print(f"password: {password}")
        print("API token (shown once; send it as 'Authorization: Bearer <token>'):")
        print(new.secret)
        return 0
    user = service.user_named(db=db, name=args.name)
    if command == "set-role":
        service.update_user(db=db, actor=actor, user_id=user.id, role=Role(args.role))
        print(f"{user.name} is now {args.role}")
    elif command in ("disable", "enable"):
        service.update_user(db=db, actor=actor, user_id=user.id, disabled=command == "disable")
        print(f"{user.name} is {command}d")
    elif command == "reset-password":
        password, generated = _password(args)
        service.update_user(db=db, actor=actor, user_id=user.id, password=password)
        print(f"new password for {user.name}" + (f": {password}" if generated else " set"))
    return 0
