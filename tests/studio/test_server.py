"""The studio served on a free port of 127.0.0.1 and driven through its API with gradio_client."""

from __future__ import annotations

import json
import os
import zipfile

import pytest
from gradio_client import Client

from storage.edits import list_edits
from tests.studio.conftest import HOSTILE, serve, stop_client


def _html_with(outputs, marker):
    """The one HTML output that contains ``marker`` (outputs are positional; states are left out)."""
    found = [o for o in outputs if isinstance(o, str) and marker in o]
    assert len(found) == 1, f"{len(found)} outputs contain {marker!r}"
    return found[0]


@pytest.fixture
def client(studio_config):
    """A gradio_client ``Client`` of the studio of ``studio_config``; its threads are ended after
    the server is closed (`stop_client`)."""
    with serve(studio_config) as url:
        api = Client(url, analytics_enabled=False, verbose=False)
        yield api, studio_config
    stop_client(api)


def test_browse_open_edit_rerun_and_export_through_the_api(client):
    api, config = client
    table, summary, _scan = api.predict(config.run_id, "failure", "", "", False, "instr_id", False, api_name="/browse")
    failures = [row[0] for row in table["data"]]
    assert failures and all(row[1] == "failure" for row in table["data"])
    assert f"<b>{len(failures)}</b>" in summary
    opened = api.predict(config.run_id, failures[0], api_name="/open_episode")
    assert failures[0] in _html_with(opened, "ln-instruction")
    html_outputs = [o for o in opened if isinstance(o, str)]
    assert any("&lt;img src=x onerror=alert(1)&gt;" in o for o in html_outputs)
    assert not any(HOSTILE in o for o in html_outputs)  # HTML carries the hostile caption escaped only
    rerun = api.predict(0, "a hallway leading to stairs", "probe", api_name="/rerun_decision")
    badge = _html_with(rerun, "flip-badge")
    assert "FLIPPED" in badge or "unchanged" in badge
    assert "a hallway leading to stairs" in _html_with(rerun, "<li>step 1")  # the pending-edits list
    logged = list_edits(config.database)
    assert logged and logged[0].new_text == "a hallway leading to stairs" and logged[0].scope == "probe"
    api.predict("api set", "", api_name="/build_set")
    api.predict("api set", api_name="/submit_set")
    api.predict("api set", api_name="/accept_all")
    archive, manifest, status = api.predict("api set", False, api_name="/export_set")
    assert status.startswith("<p>exported 1 record(s)") and "<b>api set</b>" in status
    with zipfile.ZipFile(archive) as bundle:
        assert {"records.jsonl", "train.jsonl", "manifest.json"} <= set(bundle.namelist())
    assert json.loads(manifest)["set"] == "api set"


def test_user_errors_come_back_as_messages(client):
    api, config = client
    with pytest.raises(Exception, match="unknown instr_id|no episode"):
        api.predict(config.run_id, "424242_0", api_name="/open_episode")
    api.predict(config.run_id, "1_0", api_name="/open_episode")
    with pytest.raises(Exception, match="empty"):
        api.predict(0, "   ", "probe", api_name="/apply_edit")


def test_sweep_and_reopen_through_the_api(client):
    from storage.blames import sweep_reports

    api, config = client
    summary, table, _chart, _episodes, _stored = api.predict(config.run_id, "hallway -> staircase\ndrop-details", False, 1,
                                                             api_name="/sweep")
    stored = sweep_reports(config.database, config.run_id)
    assert len(stored) == 1 and f"sweep {stored[0].id}" in summary and "hallway -&gt; staircase" in summary
    assert [row[0] for row in table["data"]] == list(stored[0].slices)
    assert [row[3] for row in table["data"]] == [s["flips"] for s in stored[0].slices.values()]
    again = api.predict(stored[0].id, api_name="/reopen_sweep")
    assert again[1]["data"] == table["data"]
    with pytest.raises(Exception, match="nothing after '->'"):
        api.predict(config.run_id, "hallway ->", False, 1, api_name="/sweep")


def test_reject_all_through_the_api_needs_a_note(client):
    """An API client's reject all without a note is an error with the message (a browser gets a
    warning toast), nothing written; with one, the status line counts what it rejected."""
    api, config = client
    api.predict(config.run_id, "1_0", api_name="/open_episode")
    api.predict(0, "a hallway leading to stairs", "correction", api_name="/apply_edit")
    api.predict("api set", "", api_name="/build_set")
    api.predict("api set", api_name="/submit_set")
    with pytest.raises(Exception, match="write a rejection note first"):
        api.predict("api set", "  ", api_name="/reject_all")
    _log, items, status, note = api.predict("api set", "not this room", api_name="/reject_all")
    assert status == "<p>rejected 1 item(s) of <b>api set</b> pending review, with your note</p>" and note == ""
    assert [row[2] for row in items["data"]] == ["rejected"]


PROXY_VARIABLES = ("http_proxy", "https_proxy", "HTTP_PROXY", "HTTPS_PROXY", "all_proxy", "ALL_PROXY")


def test_the_studio_launches_and_answers_with_an_http_proxy_in_the_environment(studio_config, monkeypatch):
    """A machine whose environment names an HTTP proxy that cannot reach its loopback (port 9:
    nothing listens): Gradio's launch checked its own URL through the proxy and failed, so no
    studio started there (nor did any served-studio test). The launch exempts its host."""
    for name in PROXY_VARIABLES:
        monkeypatch.setenv(name, "http://127.0.0.1:9")
    monkeypatch.delenv("NO_PROXY", raising=False)
    monkeypatch.delenv("no_proxy", raising=False)
    with serve(studio_config) as url:
        api = Client(url, analytics_enabled=False, verbose=False)
        try:
            table, _, _ = api.predict(studio_config.run_id, "all", "", "", False, "instr_id", False, api_name="/browse")
        finally:
            api.close()
    stop_client(api)
    assert len(table["data"]) == len(studio_config.dataset.instructions("val_seen"))
    assert "127.0.0.1" in os.environ["NO_PROXY"].split(",") and "localhost" in os.environ["no_proxy"].split(",")
