"""The CLI commands' tests: no database a test (or the command it ran) opened outlives the test."""

from __future__ import annotations

import pytest

from tests.open_files import assert_none_open_under


@pytest.fixture(autouse=True)
def _no_database_outlives_its_test(tmp_path):
    """After each test (and every other fixture's teardown) no file of its ``tmp_path`` is still
    open: every database it opened, or a command it ran opened, was closed."""
    yield
    assert_none_open_under(tmp_path)
