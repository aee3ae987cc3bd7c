"""The QA store's core: the database connection, one transaction per call, what a refusal is, and the checks
every write passes (the SQLite file is still the one opened, and writable: health and writes agree).

SQLite writes take the write lock up front (``BEGIN IMMEDIATE``) so concurrent writers queue instead of
failing, and commits are synced (``synchronous=FULL``): an acknowledged write survives the process being
killed, and the machine losing power.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from sqlalchemy import create_engine, event, select, text
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.exc import InvalidatePoolError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

from .models import ROLES, Base, Reason
from .records import FlagRecord

MIGRATIONS = Path(__file__).parent / "migrations"
FLAGS, AUDIT = Base.metadata.tables["flags"], Base.metadata.tables["audit"]
TRIAGE = Base.metadata.tables["triage_frames"]


class QAError(Exception):
    """A request the store refuses; the message says why."""


class NotFound(QAError):
    pass


class Invalid(QAError):
    pass


class Forbidden(QAError):
    pass


class Unavailable(QAError):
    """The database cannot take this now (gone, replaced, read-only, disk full, unreachable): nothing was
    stored. The message says what is wrong."""


class Conflict(QAError):
    def __init__(self, message: str, current: FlagRecord | None = None):
        super().__init__(message)
        self.current = current


@dataclass(frozen=True)
class Actor:
    id: int
    name: str
    role: str

    def can(self, role: str) -> bool:
        """Roles are ordered: annotator < reviewer < admin."""
        return ROLES.index(self.role) >= ROLES.index(role)


@dataclass(frozen=True)
class FlagInput:
    """A new flag: one frame (start = end) or a time range of one sequence."""

    id: str
    sequence: str
    frame_start: int
    frame_end: int
    stamp_start: str
    stamp_end: str
    t_start: float
    t_end: float
    reason: str
    note: str = ""
    source: str = "manual"


EDITABLE = ("status", "note", "reason_code", "frame_start", "frame_end", "stamp_start", "stamp_end", "t_start", "t_end")


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


class StoreCore:
    """The connection, transactions and the checks every write passes; the store's parts build on it."""

    def __init__(self, url: str, *, migrate: bool = True):
        self.url = url
        self.is_sqlite = url.startswith("sqlite")
        self.path: Path | None = None  # the SQLite file, whose identity every write checks
        self._identity: tuple[int, int] | None = None
        if self.is_sqlite:
            path = url.split("///", 1)[-1]
            if path and path != ":memory:":
                self.path = Path(path)
                self.path.parent.mkdir(parents=True, exist_ok=True)
            self.engine: Engine = create_engine(url, connect_args={"timeout": 30, "check_same_thread": False})
            _sqlite_setup(self.engine)
        else:
            # Room for every thread of a server that may hold a connection at once (its request and token
            # threads, its work pools, and more if WILDCROSS_REQUEST_THREADS is raised): none waits for one.
            self.engine = create_engine(url, pool_size=20, max_overflow=30)
            _ping_when_idle(self.engine)
        self._write_lock = threading.Lock()
        self._reason_codes: set[str] = set()
        self._compiled: dict[Any, Any] = {}  # prebuilt statements, compiled for this database (a handful)
        # The hot reads (a token, a frame's flags, a job's frame) are single statements or need no snapshot of
        # their own: on PostgreSQL they run outside a transaction, saving its BEGIN and ROLLBACK round trips
        # (its default isolation, read committed, gives each statement its own snapshot anyway).
        self._reads = self.engine if self.is_sqlite else self.engine.execution_options(isolation_level="AUTOCOMMIT")
        self._read = sessionmaker(self.engine, expire_on_commit=False)
        self._write = sessionmaker(self.engine.execution_options(wcv_write=True), expire_on_commit=False)
        if migrate:
            self.migrate()
        if self.path is not None:
            with self.engine.connect():  # makes the file when it is new
                pass
            st = self.path.stat()
            self._identity = (st.st_dev, st.st_ino)

    def migrate(self) -> None:
        """Bring the schema to the newest revision (Alembic)."""
        cfg = Config()
        cfg.set_main_option("script_location", str(MIGRATIONS))
        with self.engine.begin() as conn:
            cfg.attributes["connection"] = conn
            command.upgrade(cfg, "head")

    def close(self) -> None:
        self.engine.dispose()

    @contextmanager
    def _tx(self, write: bool = False) -> Iterator[Session]:
        # SQLite has one writer at a time. Writers of this process queue on a lock, which wakes the next
        # at once; left to SQLite's busy handler they would poll with sleeps of up to 100 ms.
        lock = self._write_lock if write and self.is_sqlite else nullcontext()
        try:
            with lock, (self._write if write else self._read)() as s, s.begin():
                yield s
                if write:
                    self._check_file()  # before the commit: nothing is acknowledged that is not kept
        except OperationalError as e:  # read-only, disk full, server gone: the transaction was rolled back
            raise Unavailable(f"the QA database cannot be {'written' if write else 'read'}: {e.orig}") from e

    @contextmanager
    def _read_connection(self) -> Iterator[Connection]:
        """A plain connection for one prebuilt read on a hot path: no ORM session to set up and tear down."""
        try:
            with self._reads.connect() as conn:
                yield conn
        except OperationalError as e:
            raise Unavailable(f"the QA database cannot be read: {e.orig}") from e

    def _read_row(self, statement: Any, params: dict[str, Any]) -> tuple[Any, ...] | None:
        """The first row of a prebuilt ``statement`` (plain columns, no type conversions), straight on the
        driver's connection: no transaction of ours around one SELECT (on SQLite, where BEGIN and ROLLBACK
        are two more calls, each letting go of the interpreter lock). For the lookups every request makes."""
        compiled = self._compiled.get(statement)
        if compiled is None:
            compiled = self._compiled[statement] = statement.compile(dialect=self.engine.dialect)
        args: Any = [params[name] for name in compiled.positiontup or ()] if compiled.positional else params
        dbapi = self.engine.dialect.loaded_dbapi
        try:
            conn = self.engine.raw_connection()
            driver: Any = conn.driver_connection
            try:
                if not self.is_sqlite:
                    driver.autocommit = True  # one statement: no BEGIN and ROLLBACK around it
                cur = conn.cursor()
                cur.execute(str(compiled), args)
                row = cur.fetchone()
                cur.close()
            except dbapi.Error as e:
                if self.engine.dialect.is_disconnect(e, driver, None):
                    # What SQLAlchemy's own Connection does on a disconnect, here by hand (this call is the
                    # driver's): this connection is dropped, and every one made before it is replaced when
                    # next checked out, without closing connections made since.
                    self.engine.pool._invalidate(conn, e)
                raise
            finally:
                try:
                    if not self.is_sqlite and not driver.closed:
                        driver.autocommit = False  # as the pool's other users expect it
                finally:
                    conn.close()  # back to the pool
        except (OperationalError, dbapi.OperationalError) as e:
            raise Unavailable(f"the QA database cannot be read: {getattr(e, 'orig', e)}") from e
        return tuple(row) if row is not None else None

    def _check_file(self) -> None:
        """Unavailable unless the SQLite file is still the one opened (not removed, not replaced) and may be
        written. Asked before every commit, with the same answer ``problem`` gives /api/health: a file made
        read-only while serving refuses writes (503) even though the open connection could still write it."""
        if self.path is None or self._identity is None:
            return
        try:
            st = self.path.stat()
        except OSError:
            raise Unavailable(f"the QA database {self.path} is gone (its folder removed?): restart serve") from None
        if (st.st_dev, st.st_ino) != self._identity:
            raise Unavailable(f"the QA database {self.path} was replaced by another file: restart serve")
        if _read_only(self.path, st.st_mode) or _read_only(self.path.parent):
            raise Unavailable(f"the QA database {self.path} is read-only: make it writable again (chmod u+w)")

    def problem(self) -> str | None:
        """What keeps the database from taking writes now (for /api/health), or None."""
        try:
            self._check_file()
            if self.path is not None:
                if shutil.disk_usage(self.path.parent).free < 16 * 2**20:
                    return f"the disk holding {self.path} is full"
            else:
                with self._reads.connect() as conn:
                    conn.execute(text("SELECT 1"))
        except Unavailable as e:
            return str(e)
        except (OSError, OperationalError) as e:
            return f"the QA database cannot be reached: {e}"
        return None

    def _require_reason(self, code: str) -> None:
        """Invalid unless ``code`` is an active reason. Known codes are remembered; a miss asks again,
        since another process may have added it."""
        if code in self._reason_codes:
            return
        with self._tx() as s:
            self._reason_codes = set(s.scalars(select(Reason.code).where(Reason.active)))
        if code not in self._reason_codes:
            raise Invalid(f"unknown reason {code!r}; known reasons: {', '.join(sorted(self._reason_codes))}")


def _read_only(path: Path, mode: int | None = None) -> bool:
    """Whether ``path`` may not be written: by its permissions for this process, or (for a process that may
    write anything, as root may) by having no write bit at all: someone made it read-only on purpose."""
    if not os.access(path, os.W_OK):
        return True
    if mode is None:
        mode = path.stat().st_mode
    return not mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)


# A pooled connection unused for longer than this is checked before it is handed out (a round trip), in
# case the database restarted meanwhile; one in steady use is not: the check was one of a token lookup's
# four round trips. A connection broken within the window fails its request (503)
# and makes the pool drop every connection it held then, so the next request gets a new one.
IDLE_BEFORE_PING_S = 2.0


def _ping_when_idle(engine: Engine) -> None:
    @event.listens_for(engine, "checkin")
    def _checkin(dbapi_conn: Any, record: Any) -> None:
        record.info["wcv_idle_since"] = time.monotonic()

    @event.listens_for(engine, "checkout")
    def _checkout(dbapi_conn: Any, record: Any, proxy: Any) -> None:
        since = record.info.get("wcv_idle_since")
        if since is None or time.monotonic() - since <= IDLE_BEFORE_PING_S:
            return
        try:
            engine.dialect.do_ping(dbapi_conn)
        except Exception as e:  # any failure: the database went away (a restart): every older connection too
            raise InvalidatePoolError(f"the pooled connection is broken: {e}") from e


def _sqlite_setup(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # transactions are ours: see _begin
        cur = dbapi_conn.cursor()
        for pragma in ("journal_mode=WAL", "synchronous=FULL", "foreign_keys=ON", "busy_timeout=30000"):
            cur.execute(f"PRAGMA {pragma}")
        cur.close()

    @event.listens_for(engine, "begin")
    def _begin(conn: Any) -> None:
        # Writers take the lock at BEGIN, so two writers never deadlock upgrading a read lock.
        conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get("wcv_write") else "BEGIN")
