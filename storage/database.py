"""Opening a database: engine setup, automatic migrations, sessions and the retried write path.

`open_database(url)` accepts any SQLAlchemy URL; the default is SQLite at
``$LANGNAV_HOME/studio.db`` (``~/.langnav`` when unset; never inside the installed package).
Every open upgrades the schema to the newest Alembic revision (``storage/migrations``).

SQLite connections run in WAL mode with ``synchronous=FULL`` (a committed edit survives a
killed process and a power cut), a busy timeout, foreign keys on and a 64 MiB page cache. Transactions are real
SQLite transactions (SQLAlchemy's recipe: the driver's implicit BEGIN is switched off and the
engine emits ``BEGIN``): writes take ``BEGIN IMMEDIATE`` so two writers never deadlock on a lock
upgrade, and `Database.write` retries a write that still meets a busy database, with exponential
backoff, so "database is locked" does not reach the caller while another writer holds the lock.
"""

from __future__ import annotations

import json
import os
import random
import re
import time
import uuid
from contextlib import closing, contextmanager
from functools import partial
from pathlib import Path
from typing import Any, Callable, Iterator, TypeVar

from sqlalchemy import create_engine, event, select, update
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import ArgumentError, DatabaseError, DBAPIError, DontWrapMixin, NoSuchModuleError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

from core.errors import ConfigError, DataError, LangNavError
from core.textfiles import json_text
from storage.schema import JsonValue, StorageMeta

try:  # optional speed-up for JSON columns
    import orjson
except ImportError:  # pragma: no cover
    orjson = None

T = TypeVar("T")
HOME_ENV = "LANGNAV_HOME"
DEFAULT_HOME = "~/.langnav"
DB_FILE = "studio.db"
BUSY_TIMEOUT_MS = 30_000
WRITE_ATTEMPTS = 8
CACHE_KIB = 65_536  # SQLite page cache per connection (64 MiB; the default 2 MiB thrashes on a 1M-edit log)
MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
#: seconds a PostgreSQL connection may take to open (libpq's connect_timeout; a ``connect_timeout``
#: in the URL's query wins): a server behind a firewall that drops packets would hang every command
CONNECT_TIMEOUT_S = 15
#: PostgreSQL's "this login may not write here": insufficient privilege (a read-only role), a read-only transaction (a standby)
NOT_WRITABLE = ("42501", "25006")


class StorageError(LangNavError):
    """A database could not be opened or written (the message names the database and the cause)."""


class JsonValueError(DontWrapMixin, StorageError):
    """A value for a JSON column that JSON cannot hold (NaN, an infinity): reads ``{database}:
    {table.column}: {key}: {problem}``. Raised as it is bound, so nothing of its transaction is kept."""


class DatabaseUrlError(ConfigError):
    """A database URL that cannot be used: reads ``database URL '{url}': {expected}``. A command
    that took the URL from a flag re-raises it naming the flag (``value`` and ``expected`` kept)."""

    def __init__(self, url: str, expected: str):
        super().__init__("database URL", url, expected)
        self.args = (f"database URL {url!r}: {expected}",)


def default_url() -> str:
    """SQLite at ``$LANGNAV_HOME/studio.db`` (the folder is created; an explicit URL's folder must exist)."""
    home = Path(os.environ.get(HOME_ENV) or DEFAULT_HOME).expanduser()
    home.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{home / DB_FILE}"


class Database:
    """An open database: the engine, sessions, and the retried write path.

    ``read()`` yields a session for queries; ``write(fn)`` runs ``fn(session)`` in one
    transaction (retried on a busy/locked database or a serialization failure) and commits.
    """

    def __init__(self, engine: Engine):
        self.engine = engine
        self.url = engine.url.render_as_string(hide_password=True)
        self._sessions = sessionmaker(engine, expire_on_commit=False)
        self._writer = sessionmaker(engine.execution_options(langnav_write=True), expire_on_commit=False)
        self._instance_id: str | None = None
        self._file = sqlite_file(engine)
        self._identity: tuple[int, int] | None = None

    def pin_file(self) -> None:
        """Remember which file a SQLite database is (device, inode), so that a write after the file
        was removed or replaced under this process is refused instead of going into the old,
        unlinked file (where it would be lost when the process ends)."""
        if self._file is not None:
            info = self._file.stat()
            self._identity = (info.st_dev, info.st_ino)

    def _check_file(self) -> None:
        if self._identity is None:
            return
        try:
            info = self._file.stat()
            same = (info.st_dev, info.st_ino) == self._identity
        except OSError:
            same = False
        if not same:
            raise StorageError(f"{self.url}: the database file was removed or replaced while open; nothing was saved "
                               "(restart the command or the studio on the database you mean)")

    def __repr__(self) -> str:
        return f"Database({self.url!r})"

    @property
    def dialect(self) -> str:
        return self.engine.dialect.name

    @contextmanager
    def read(self) -> Iterator[Session]:
        """A session for queries (rolled back at the end; nothing is written). A database that
        cannot be read any more (the server gone or restarted without it, the file unreadable) is
        a `StorageError` naming it, as `write` says of one that cannot be written."""
        with self._sessions() as session:
            try:
                yield session
            except OperationalError as exc:
                raise StorageError(f"{self.url}: cannot read the database ({_reason(exc)})") from None
            session.rollback()

    def write(self, fn: Callable[[Session], T]) -> T:
        """Run ``fn(session)`` in one write transaction and commit; retried when the database is
        busy. ``fn`` must be safe to run again (it sees a fresh transaction each attempt)."""
        self._check_file()
        for attempt in range(WRITE_ATTEMPTS):
            try:
                with self._writer() as session:
                    with session.begin():
                        return fn(session)
            except (OperationalError, DBAPIError) as exc:
                if _is_transient(exc) and attempt < WRITE_ATTEMPTS - 1:
                    time.sleep(min(2.0, 0.02 * 2 ** attempt) * (0.5 + random.random()))
                    continue
                # a read-only file or role, a full disk, the server gone: one line, no SQL
                if isinstance(exc, OperationalError) or _sqlstate(exc) in NOT_WRITABLE:
                    raise StorageError(f"{self.url}: cannot write to the database ({_reason(exc)}); nothing was saved") from None
                raise
        raise AssertionError("unreachable")

    def check_writable(self) -> None:
        """A `StorageError` now, rather than after an hour's evaluation, when nothing can be
        written (a read-only file or folder, a read-only server role): one no-op write."""
        self.write(lambda session: session.execute(
            update(StorageMeta).where(StorageMeta.key == "instance_id").values(value=StorageMeta.value)))

    @property
    def instance_id(self) -> str:
        """A random id of this database, made when it was first opened (used for import origins)."""
        if self._instance_id is None:
            with self.read() as session:
                self._instance_id = session.scalar(select(StorageMeta.value).where(StorageMeta.key == "instance_id"))
        return self._instance_id or ""

    def close(self) -> None:
        """Release the engine's connections (the database stays as written)."""
        self.engine.dispose()

    def __enter__(self) -> "Database":
        return self

    def __exit__(self, *exc_info: object) -> None:
        """``with open_database(url) as db:`` closes it at the end of the block, raised or not."""
        self.close()


def sqlite_file(engine: Engine) -> Path | None:
    """The file of a SQLite engine (None for other backends and in-memory databases)."""
    return _sqlite_path(engine.url) if engine.url.get_backend_name() == "sqlite" else None


def _sqlite_url(url: str | None) -> Any:
    """``url`` (None: the default database) parsed when it is a SQLite URL; else None (a URL that
    does not parse is left to `open_database` to report)."""
    try:
        parsed = make_url(url or default_url())
    except (ArgumentError, ValueError):
        return None
    return parsed if parsed.get_backend_name() == "sqlite" else None


def sqlite_target(url: str | None) -> Path | None:
    """The file a SQLite URL names; None for other backends and in-memory databases."""
    parsed = _sqlite_url(url)
    return _sqlite_path(parsed) if parsed is not None else None


def is_in_memory(url: str | None) -> bool:
    """Whether ``url`` names an in-memory SQLite database (gone when its process exits)."""
    parsed = _sqlite_url(url)
    return parsed is not None and _sqlite_path(parsed) is None


@contextmanager
def new_sqlite_file_removed_on_error(url: str | None) -> Iterator[None]:
    """Run the block; if it fails and the SQLite file ``url`` names did not exist before it, the
    file (and its ``-wal``/``-shm`` companions) is removed: a failed start leaves no empty database."""
    target = sqlite_target(url)
    existed = target is None or target.exists()
    try:
        yield
    except BaseException:
        if not existed:
            for path in (target, Path(f"{target}-wal"), Path(f"{target}-shm")):
                try:
                    path.unlink(missing_ok=True)
                except OSError:  # never made (its folder is a file, or unwritable): nothing to remove
                    pass
        raise


def _sqlite_path(url: Any) -> Path | None:
    """The file a SQLite URL names: a path, or a ``file:`` URI (``sqlite:///file:PATH?mode=ro&uri=true``)
    without its query; None for an in-memory database."""
    database = url.database or ""
    if database.startswith("file:"):
        if "mode=memory" in database or url.query.get("mode") == "memory":
            return None
        database = database[len("file:"):].split("?", 1)[0]
    return Path(database).expanduser() if database and database != ":memory:" else None


def _reason(exc: DBAPIError) -> str:
    """The driver's message of ``exc`` on one line (drivers put hints on further lines)."""
    return " ".join(str(exc.orig).split())


def _sqlstate(exc: DBAPIError) -> str | None:
    """The SQLSTATE code of a PostgreSQL error (None for SQLite's)."""
    return getattr(exc.orig, "sqlstate", None) or getattr(exc.orig, "pgcode", None)


def _is_transient(exc: DBAPIError) -> bool:
    text = str(exc.orig).lower() if exc.orig is not None else str(exc).lower()
    return "locked" in text or "busy" in text or _sqlstate(exc) in ("40001", "40P01")


def json_loads(text: str | bytes) -> Any:
    """Parse a JSON column: orjson when installed (several times faster), the standard library
    for what orjson refuses (NaN/Infinity, which Python's json writes)."""
    if orjson is not None:
        try:
            return orjson.loads(text)
        except orjson.JSONDecodeError:
            pass
    return json.loads(text)


def json_dumps(url: str, value: Any) -> str:
    """The JSON text stored for ``value`` (a `storage.schema.JsonValue`, or a bare value bound
    outside a `storage.schema.Json` column): the standard library's, as SQLAlchemy writes by
    default, but a NaN or an infinity is a `JsonValueError` naming the database ``url``, the
    column and the key, on every backend (PostgreSQL's JSONB refused the row with a driver
    error; SQLite kept a text that an export wrote back as null). No value the product stores is
    non-finite (`core.policy.lm.check_finite`, `core.eval.metrics`, an import's checks): one is a
    bug of the code that made it."""
    column, value = (value.column, value.value) if isinstance(value, JsonValue) else ("a JSON column", value)
    try:
        return json_text(value, f"{url}: {column}")
    except DataError as exc:  # "NaN is not a JSON number: not written (…)"
        where = f"{exc.file}: {exc.key}" if exc.key else exc.file
        raise JsonValueError(f"{where}: {exc.problem.replace('not written', 'not stored', 1)}; nothing was saved") from None


def json_value(value: Any) -> Any:
    """A JSON column read `storage.schema.unprocessed`: SQLite's text parsed (`json_loads`), or
    the value as the driver gave it (psycopg parses JSON and JSONB itself)."""
    return json_loads(value) if isinstance(value, (str, bytes)) else value


def make_engine(url: str, must_exist: bool = False) -> Engine:
    """An engine for ``url`` with the SQLite settings above (other backends as given; PostgreSQL
    with `CONNECT_TIMEOUT_S`). With ``must_exist``, a SQLite file that is not there is a `StorageError` (nothing is created)."""
    try:
        parsed = make_url(url)
    except (ArgumentError, ValueError) as exc:  # ValueError: a port that is no number (a password's stray ':' too)
        raise DatabaseUrlError(hide_password(url), _url_expected(url, exc)) from None
    if parsed.drivername in ("postgres", "postgresql"):  # psql's and DATABASE_URL's spelling: psycopg 3
        parsed = parsed.set(drivername="postgresql+psycopg")
    serializer = partial(json_dumps, parsed.render_as_string(hide_password=True))
    if parsed.get_backend_name() != "sqlite":
        timeout = ({"connect_timeout": CONNECT_TIMEOUT_S}
                   if parsed.get_backend_name() == "postgresql" and "connect_timeout" not in parsed.query else {})
        try:
            return create_engine(parsed, pool_pre_ping=True, json_serializer=serializer, json_deserializer=json_loads,
                                 connect_args=timeout)
        except (NoSuchModuleError, ImportError) as exc:
            raise DatabaseUrlError(parsed.render_as_string(), f"a database this install can reach ({exc}; for PostgreSQL: "
                                   "pip install -e \".[postgresql]\" (psycopg) and use postgresql+psycopg://user@host/db)") from None
    file = _sqlite_path(parsed)
    if file is not None:
        folder = file.parent
        if not folder.is_dir():  # a typo'd path would silently start a new, empty database elsewhere
            problem = "is a file, not a folder" if folder.exists() else "does not exist (create it first, or check the path)"
            raise StorageError(f"{url}: cannot open the database: its folder {folder} {problem}")
        if must_exist and (not file.exists() or (file.is_file() and file.stat().st_size == 0)):  # a typo'd name: create nothing
            problem = "is an empty file" if file.exists() else "does not exist"
            raise StorageError(f"{url}: no database there ({file} {problem}; check the path — `langnav eval --record`, "
                               "`langnav studio` and `langnav import` create one)")
    engine = create_engine(parsed, connect_args={"timeout": BUSY_TIMEOUT_MS / 1000}, json_serializer=serializer,
                           json_deserializer=json_loads)
    event.listen(engine, "connect", _sqlite_connect)
    event.listen(engine, "begin", _sqlite_begin)
    return engine


def _url_expected(url: str, exc: Exception) -> str:
    """What to give instead of ``url``, which does not parse as a SQLAlchemy URL: for a plain
    path, its ``sqlite:///`` URL (a SQLite file at an absolute path takes four slashes); for one
    with credentials, how to write a password's special characters (the parser's own message,
    which can quote a piece of the password, is left out)."""
    path = url.strip()
    if ":" in path.rpartition("@")[0]:  # user:password@… (a file path may hold an "@" too)
        return ("a SQLAlchemy URL, dialect+driver://user:password@host[:port]/database, with the port a number and "
                "the password's special characters percent-encoded ('@' as %40, ':' as %3A, '/' as %2F, '%' as %25)")
    if "://" not in path and ("/" in path or path.endswith((".db", ".sqlite", ".sqlite3"))):
        return f"a SQLAlchemy URL, not a file path; give sqlite:///{Path(path).expanduser().absolute()}"
    return f"a SQLAlchemy database URL, e.g. sqlite:////abs/path.db ({exc})"


def hide_password(url: str) -> str:
    """``url`` as text with its password shown as ``***``, also when it does not parse: what
    lies between the user's ':' and the last '@' (a stray '@' or ':' of the password included)."""
    head, at, host = url.rpartition("@")
    if not at:
        return url
    scheme = re.match(r"[A-Za-z][A-Za-z0-9+.\-]*:/*", head)
    start = scheme.end() if scheme else 0
    user, colon, _ = head[start:].partition(":")
    return f"{head[:start]}{user}:***@{host}" if colon else url


def _sqlite_connect(dbapi_connection: Any, _record: Any) -> None:
    dbapi_connection.isolation_level = None  # the engine emits BEGIN itself
    cursor = dbapi_connection.cursor()
    for pragma in (f"busy_timeout = {BUSY_TIMEOUT_MS}", "journal_mode = WAL", "synchronous = FULL", "foreign_keys = ON",
                   f"cache_size = -{CACHE_KIB}"):
        cursor.execute(f"PRAGMA {pragma}")
    cursor.close()


def _sqlite_begin(connection: Any) -> None:
    write = connection.get_execution_options().get("langnav_write", False)
    connection.exec_driver_sql("BEGIN IMMEDIATE" if write else "BEGIN")


def open_database(url: str | None = None, migrate: bool = True, must_exist: bool = False) -> Database:
    """Open (creating if needed) the database at ``url`` and upgrade it to the newest schema.
    Commands that only work on what is recorded already (export, review, compare, blame, sweep,
    loop) pass ``must_exist``: a SQLite path to no file is then an error instead of a new, empty
    database (see `make_engine`).

    Raises `StorageError` naming the database when it cannot be reached, is not a database (e.g.
    a text file given as a SQLite path), or holds a schema newer than this langnav knows.
    """
    engine = make_engine(url or default_url(), must_exist)
    database = Database(engine)
    try:
        _refuse_foreign_sqlite_file(database)  # read-only, before the first connection turns WAL on
        if migrate:
            upgrade(database)
        database.write(_ensure_instance_id)
    except DatabaseError as exc:  # OperationalError ("unable to open") and "file is not a database" alike
        engine.dispose()
        raise StorageError(f"{database.url}: cannot open the database ({_reason(exc)})") from None
    except StorageError:
        engine.dispose()
        raise
    database.pin_file()
    return database


def _ensure_instance_id(session: Session) -> None:
    if session.get(StorageMeta, "instance_id") is None:
        session.add(StorageMeta(key="instance_id", value=uuid.uuid4().hex))


def alembic_config(database: Database | None = None) -> Any:
    """An Alembic `Config` pointing at the shipped migrations (no alembic.ini needed)."""
    from alembic.config import Config

    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    if database is not None:
        config.set_main_option("sqlalchemy.url", database.engine.url.render_as_string(hide_password=False).replace("%", "%%"))
    return config


def head_revision() -> str:
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(alembic_config()).get_current_head() or ""


def known_revisions() -> set[str]:
    """Every schema revision the shipped migrations define."""
    from alembic.script import ScriptDirectory

    return {script.revision for script in ScriptDirectory.from_config(alembic_config()).walk_revisions()}


def current_revision(database: Database) -> str | None:
    from alembic.runtime.migration import MigrationContext

    with database.engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


def _refuse_foreign_tables(database: Database) -> None:
    """A `StorageError` when a database without a langnav schema revision holds tables: it is
    another application's, and creating langnav's tables beside them would change it."""
    from sqlalchemy import inspect

    _refuse_tables(database, inspect(database.engine).get_table_names())


def _refuse_foreign_sqlite_file(database: Database) -> None:
    """`_refuse_foreign_tables` for an existing SQLite file, read through a read-only connection
    (the engine's own connections switch the file to WAL, which rewrites its header)."""
    import sqlite3

    file = database._file  # noqa: SLF001 (the same object's file)
    if file is None or not file.is_file() or file.stat().st_size == 0:
        return
    try:
        with closing(sqlite3.connect(f"{file.resolve().as_uri()}?mode=ro", uri=True)) as connection:
            tables = [row[0] for row in connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
    except sqlite3.DatabaseError:
        return  # not a database at all: the engine's first connection says so, leaving it as it was
    if "alembic_version" not in tables:
        _refuse_tables(database, [t for t in tables if not t.startswith("sqlite_")])


def _refuse_tables(database: Database, tables: list[str]) -> None:
    if tables:
        tables = sorted(tables)
        shown = ", ".join(tables[:5]) + (f" and {len(tables) - 5} more" if len(tables) > 5 else "")
        if "alembic_version" in tables:  # a schema revision table whose row is gone: whose tables they are is unknown
            raise StorageError(f"{database.url}: its alembic_version table holds no schema revision (tables: {shown}); it "
                               "was left as it was: if it is a langnav database whose revision you know, record it with "
                               "'alembic -c storage/migrations/alembic.ini -x url=URL stamp REVISION', else use a new "
                               "file (or database)")
        raise StorageError(f"{database.url}: holds tables that are not LangNav Studio's ({shown}) and no langnav "
                           "schema revision; it was left as it was: use a new file (or database) or a langnav one")


def upgrade(database: Database, revision: str = "head") -> None:
    """Apply the Alembic revisions up to ``revision`` (a no-op when already there).

    Concurrent openers are serialised: SQLite by the write lock of ``BEGIN IMMEDIATE``, PostgreSQL
    by a transaction-level advisory lock, so two processes never migrate at once.
    """
    current = current_revision(database)
    if revision == "head" and current == head_revision():
        return
    if current is None:
        _refuse_foreign_tables(database)
    if current is not None and current not in known_revisions():
        raise StorageError(f"{database.url}: its schema revision {current!r} is newer than this langnav knows "
                           f"(newest here: {head_revision()!r}); upgrade langnav to open it")
    from alembic import command

    config = alembic_config(database)
    with database.engine.execution_options(langnav_write=True).begin() as connection:
        if database.dialect == "postgresql":
            connection.exec_driver_sql("SELECT pg_advisory_xact_lock(7431001)")
        config.attributes["connection"] = connection
        command.upgrade(config, revision)
