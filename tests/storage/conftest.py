"""Storage fixtures: every storage test runs on SQLite *and* on a real, throwaway PostgreSQL.

``pg_server`` (session): ``initdb`` + ``pg_ctl`` of Debian's ``postgresql`` package into a temp
directory, listening only on a Unix socket in that directory (no TCP), run as the ``postgres``
user when the tests run as root (PostgreSQL refuses root). Where the binaries are absent or the
server cannot start, PostgreSQL cases skip with a message saying how to get them
(``apt-get install -y postgresql``; or set ``LANGNAV_TEST_POSTGRES_URL`` to a server of your own).

``db_url`` is parametrised over ``sqlite`` and ``postgresql``; each test gets a fresh database.
"""

from __future__ import annotations

import glob
import itertools
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Iterator

import pytest

from core.eval import run_rollouts, score_rollouts
from core.policy import RandomPolicy
from storage import ModelInfo, open_database, record_run
from tests.storage.curated import curated_set

PG_ENV = "LANGNAV_TEST_POSTGRES_URL"
_counter = itertools.count()


def _pg_bin() -> Path | None:
    found = shutil.which("initdb")
    if found:
        return Path(found).parent
    versions = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(p.split("/")[4]))
    return Path(versions[-1]).parent if versions else None


def _as_server_user(command: list[str]) -> list[str]:
    if os.geteuid() != 0:
        return command
    return ["runuser", "-u", "postgres", "--", *command]


class PgServer:
    """A running throwaway server; ``url(name)`` is a SQLAlchemy URL of database ``name``."""

    def __init__(self, base_url: str, admin_url: str):
        self.base_url = base_url
        self.admin_url = admin_url

    def create_database(self) -> str:
        import psycopg

        name = f"langnav_test_{os.getpid()}_{next(_counter)}"
        with psycopg.connect(self.admin_url, autocommit=True) as connection:
            connection.execute(f'CREATE DATABASE "{name}"')
        return self.base_url.format(name=name)


def _start_server() -> tuple[PgServer | str, callable]:
    binaries = _pg_bin()
    if binaries is None:
        return "PostgreSQL binaries not found (Debian: apt-get install -y postgresql)", lambda: None
    if os.geteuid() == 0 and subprocess.run(["id", "postgres"], capture_output=True).returncode != 0:
        return "running as root and there is no 'postgres' user to run the server as", lambda: None
    root = Path(tempfile.mkdtemp(prefix="langnav-pg-"))
    data, sockets = root / "data", root / "sock"
    sockets.mkdir()
    if os.geteuid() == 0:
        shutil.chown(root, "postgres")
        shutil.chown(sockets, "postgres")
    init = subprocess.run(_as_server_user([str(binaries / "initdb"), "-D", str(data), "-U", "postgres", "-A", "trust",
                                           "--no-sync", "-E", "UTF8", "--locale=C"]), capture_output=True, text=True)
    if init.returncode != 0:
        shutil.rmtree(root, ignore_errors=True)
        return f"initdb failed: {init.stderr.strip()[-300:]}", lambda: None
    options = f"-c listen_addresses='' -c unix_socket_directories={sockets} -c fsync=off -c port=5432"
    start = subprocess.run(_as_server_user([str(binaries / "pg_ctl"), "-D", str(data), "-l", str(root / "log"), "-w",
                                            "-t", "30", "-o", options, "start"]), capture_output=True, text=True)
    if start.returncode != 0:
        log = (root / "log").read_text(errors="replace")[-300:] if (root / "log").exists() else start.stderr
        shutil.rmtree(root, ignore_errors=True)
        return f"pg_ctl start failed: {log.strip()}", lambda: None

    def stop() -> None:
        subprocess.run(_as_server_user([str(binaries / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop"]), capture_output=True)
        shutil.rmtree(root, ignore_errors=True)

    server = PgServer(f"postgresql+psycopg://postgres@/{{name}}?host={sockets}",
                      f"host={sockets} user=postgres dbname=postgres")
    return server, stop


@pytest.fixture(scope="session")
def pg_server() -> Iterator[PgServer]:
    """A throwaway PostgreSQL server for the session (skips with the reason when unavailable)."""
    external = os.environ.get(PG_ENV)
    if external:
        from sqlalchemy.engine import make_url

        url = make_url(external)
        admin = f"host={url.query.get('host', url.host or 'localhost')} user={url.username} dbname=postgres"
        if url.port:
            admin += f" port={url.port}"
        if url.password:
            admin += f" password={url.password}"
        yield PgServer(url.set(database="{name}").render_as_string(hide_password=False).replace("%7Bname%7D", "{name}"), admin)
        return
    server, stop = _start_server()
    if isinstance(server, str):
        pytest.skip(f"PostgreSQL tests skipped: {server}")
    try:
        yield server
    finally:
        stop()


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A fresh, empty database URL on each backend."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'studio.db'}"
    return request.getfixturevalue("pg_server").create_database()


@pytest.fixture
def db(db_url: str):
    database = open_database(db_url)
    yield database
    database.close()


@pytest.fixture
def recorded(db, synthetic_world):
    """(db, dataset, run id) with a random-policy run over the synthetic val_seen split stored."""
    dataset = synthetic_world.dataset()
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), RandomPolicy(3))
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    run_id = record_run(db, dataset, ModelInfo("random"), "val_seen", "greedy", rollouts, metrics)
    return db, dataset, run_id


@pytest.fixture
def curated(recorded):
    """A set with an accepted caption fix + counterfactual, an accepted probe, a pending fix and a
    draft (`tests.storage.curated.curated_set`)."""
    return curated_set(recorded)
