"""What a copy of the data directory gives away (issue 22, defect 5): the directory is the
service user's alone, the SQLite file and its journals 0600, and the database holds no CSRF
token (each is derived from its session's cookie, which the database keeps only hashed)."""

from __future__ import annotations

import os
import sqlite3
import stat

import pytest

from app.auth import service as auth
from app.auth.roles import Actor, Role, Via
from app.core import migrate
from app.core.config import Settings
from app.core.db import Database

ADMIN = Actor.local("test", Via.cli)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture
def umask_022():
    before = os.umask(0o022)  # the usual default: files 0644, directories 0755
    yield
    os.umask(before)


def test_a_new_data_dir_is_private_and_so_are_the_database_and_its_journals(tmp_path, umask_022):
    settings = Settings(data_dir=tmp_path / "data")
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    try:
        auth.create_user(db=db, actor=ADMIN, name="someone", role=Role.viewer, password="x" * 12)
        data = settings.data_dir
        assert mode(data) == 0o700 and mode(data / "uploads") == 0o700
        files = sorted(p.name for p in data.iterdir() if p.is_file())
        assert "tpms.sqlite3-wal" in files, files  # written to, in WAL mode
        for name in files:
            assert mode(data / name) == 0o600, f"{name}: {oct(mode(data / name))}"
    finally:
        db.dispose()


def test_an_older_world_readable_data_dir_is_tightened(tmp_path, umask_022):
    settings = Settings(data_dir=tmp_path / "data")
    migrate.upgrade(settings)
    data = settings.data_dir
    for path, old in ((data, 0o755), (data / "uploads", 0o755), (data / "tpms.sqlite3", 0o644)):
        path.chmod(old)  # as every data directory was made before
    migrate.upgrade(settings)
    assert mode(data) == 0o700 and mode(data / "uploads") == 0o700
    assert mode(data / "tpms.sqlite3") == 0o600


def test_the_database_holds_no_csrf_token(tmp_path):
    settings = Settings(data_dir=tmp_path)
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    try:
        auth.create_user(db=db, actor=ADMIN, name="someone", role=Role.viewer, password="x" * 12)
        one = auth.login(db=db, settings=settings, name="someone", password="x" * 12, address=None)
        two = auth.login(db=db, settings=settings, name="someone", password="x" * 12, address=None)
        assert one.csrf_token != two.csrf_token, "a token per session"
        again = auth.authenticate_session(db=db, secret=one.secret, address=None)
        assert again.csrf_token == one.csrf_token, "the same token on every request"
    finally:
        db.dispose()
    with sqlite3.connect(tmp_path / "tpms.sqlite3") as raw:
        rows = raw.execute("SELECT * FROM login_session").fetchall()
    stored = " ".join(str(value) for row in rows for value in row)
    assert len(rows) == 2
    for new in (one, two):
        assert new.csrf_token not in stored and new.secret not in stored
