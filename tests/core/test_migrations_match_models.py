"""The migrations build exactly the schema the models declare (a table or index added to a
model without its migration, or the other way round, fails here, not on a user's data dir)."""

from __future__ import annotations

import sqlite3

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine

import app.models  # noqa: F401  (every table in the metadata)
from app.core import migrate
from app.core.config import SQLITE_FILE, Settings
from app.core.db import Base
from app.drives.models import DRIVEN


# SQLAlchemy does not reflect an index on an expression from SQLite: the one such index
# (ix_drive_vehicle_driven) is checked by name below instead.
@pytest.mark.filterwarnings("ignore:Skipped unsupported reflection of expression-based index")
@pytest.mark.filterwarnings("ignore:autogenerate skipping metadata-specified expression-based")
def test_the_migrated_schema_is_the_models_schema(tmp_path):
    settings = Settings(data_dir=tmp_path / "data")
    settings.prepare_dirs()
    migrate.upgrade(settings)
    engine = create_engine(settings.sqlalchemy_url)
    try:
        with engine.connect() as connection:
            differences = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    finally:
        engine.dispose()
    assert differences == [], differences
    with sqlite3.connect(settings.data_dir / SQLITE_FILE) as connection:
        (sql,) = connection.execute(
            "SELECT sql FROM sqlite_master WHERE name = 'ix_drive_vehicle_driven'"
        ).fetchone()
    index = next(i for i in Base.metadata.tables["drive"].indexes if i.name in sql)
    assert "coalesce(started_at, created_at)" in sql and DRIVEN in str(index.expressions[1]), sql
