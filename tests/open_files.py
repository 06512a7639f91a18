"""Which files the test process still holds open: a database a test opened and never closed keeps
its SQLite file (and its -wal and -shm) open after the test, until a garbage collection finds its
engine."""

from __future__ import annotations

import os
from pathlib import Path

PROC_FDS = Path("/proc/self/fd")


def open_files_under(folder: Path) -> list[str]:
    """The files under ``folder`` this process holds open, sorted (Linux's /proc; none elsewhere)."""
    found = []
    for fd in PROC_FDS.iterdir() if PROC_FDS.is_dir() else ():
        try:
            target = os.readlink(fd)
        except OSError:  # the listing's own descriptor, closed as it is read
            continue
        if target.startswith(f"{folder}{os.sep}"):
            found.append(target)
    return sorted(found)


def assert_none_open_under(folder: Path) -> None:
    """Fails naming the files under ``folder`` still open (a database not closed: `Database.close`)."""
    still_open = open_files_under(folder)
    assert not still_open, f"still open (a database not closed?): {still_open}"
