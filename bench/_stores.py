"""A fresh QA database for a benchmark: a new SQLite file, or a new schema on a PostgreSQL server
(dropped afterwards)."""

from __future__ import annotations

import tempfile
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import sqlalchemy as sa


@contextmanager
def fresh_store_url(db: str) -> Iterator[str]:
    """``db`` is ``sqlite`` or a ``postgresql+psycopg://`` URL; yields the URL of an empty store."""
    if db == "sqlite":
        with tempfile.TemporaryDirectory() as tmp:
            yield f"sqlite:///{Path(tmp) / 'qa.sqlite3'}"
        return
    schema = f"wcv_bench_{uuid.uuid4().hex[:10]}"
    engine = sa.create_engine(db)
    with engine.begin() as conn:
        conn.execute(sa.text(f"CREATE SCHEMA {schema}"))
    try:
        yield f"{db}{'&' if '?' in db else '?'}options=-csearch_path%3D{schema}"
    finally:
        with engine.begin() as conn:
            conn.execute(sa.text(f"DROP SCHEMA {schema} CASCADE"))
        engine.dispose()
