"""The migrations build exactly the schema the models declare (a table or index added to a
model without its migration, or the other way round, fails here, not on a user's data dir)."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine

import app.models  # noqa: F401  (every table in the metadata)
from app.core import migrate
from app.core.config import Settings
from app.core.db import Base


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
