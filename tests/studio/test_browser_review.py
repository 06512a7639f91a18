"""Real-browser tests of the Corrections tab's "reject all pending review": refused with a
warning while its note is empty (nothing rejected), then, with a note, every submitted item
pending review rejected, the count said, the tables refreshed and the note box cleared; and its
"accept all" refused (a toast, the table refreshed) when items were submitted since it was shown."""

from __future__ import annotations

import pytest

from tests.studio.browser import chromium, new_page, skip_without_chromium, table_column

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(autouse=True)
def _needs_chromium():
    skip_without_chromium()


def _submitted_set(config, texts):
    """A set "bad" of edits of ``texts`` (by the studio's author), submitted; returns its edit ids."""
    from app.studio.callbacks import Studio
    from app.studio.curation import Curation
    from app.studio.session import Session

    studio = Studio(config)
    session = studio.open(Session(), config.run_id, "1_0")
    for text in texts:
        studio.apply_edit(session, 0, text, "correction", "tester")
    curation = Curation(config)
    curation.build_set("bad", ", ".join(str(row[0]) for row in curation.log_table()), "tester")
    curation.submit("bad")
    return sorted(row[0] for row in curation.items("bad"))


def test_reject_all_needs_a_note_then_rejects_every_pending_item(launched_studio):
    from storage.corrections import review_histories

    url, config = launched_studio
    ids = _submitted_set(config, ["a flight of stairs", "a lamp"])
    dialogs: list[str] = []
    with chromium() as browser:
        page = new_page(browser, url, dialogs)
        page.get_by_role("tab", name="Corrections").click()
        page.wait_for_function("() => document.querySelector('#set-items').innerText.includes('submitted')")
        page.locator("#reject-all").click()  # no note: a warning, nothing rejected
        page.get_by_text("write a rejection note first").first.wait_for()
        assert set(table_column(page, "set-items", 2)) == {"pending"}
        page.locator("#reject-notes textarea").fill("the <b>wrong</b> room")
        page.locator("#reject-all").click()
        page.wait_for_function("() => document.querySelector('#curation-status').innerText.includes('rejected 2 item(s)')")
        page.wait_for_function("() => !document.querySelector('#set-items').innerText.includes('pending')")
        assert table_column(page, "set-items", 2) == ["rejected", "rejected"]
        assert table_column(page, "set-items", 3) == ["tester", "tester"]  # the studio's author, on their own edits
        assert "rejected 2 item(s) of bad pending review" in page.locator("#curation-status").inner_text()
        assert "bad: submitted/rejected" in page.locator("#edit-log").inner_text()  # the log refreshed too
        assert page.locator("#reject-notes textarea").input_value() == ""  # a second click needs a note anew
    assert dialogs == []
    histories = review_histories(config.database, "bad")
    assert {edit: [(e.review, e.notes) for e in histories[edit]] for edit in ids} == {
        edit: [("rejected", "the <b>wrong</b> room")] for edit in ids}


def test_accept_all_is_refused_when_items_were_submitted_since_the_table_was_shown(launched_studio):
    """A teammate (a second writer on the studio's database) submits an item after the curator's
    table was shown: "accept all pending review" accepts nothing, a warning toast says how many
    are pending now against shown, and the table is refreshed with the new item; the next click
    accepts both."""
    from storage.corrections import add_items, review_histories, submit_set
    from storage.database import open_database
    from storage.edits import record_edit

    url, config = launched_studio
    ids = _submitted_set(config, ["a flight of stairs"])
    dialogs: list[str] = []
    with chromium() as browser:
        page = new_page(browser, url, dialogs)
        page.get_by_role("tab", name="Corrections").click()
        page.wait_for_function("() => document.querySelector('#set-items').innerText.includes('submitted')")
        teammate = open_database(config.database.url)
        try:
            edit = record_edit(teammate, config.dataset, "synth01", "a", 3, "a teammate's <b>lamp</b>", scope="correction",
                               author="teammate")
            add_items(teammate, "bad", [edit.id])
            submit_set(teammate, "bad")
        finally:
            teammate.close()
        page.locator("#accept-all").click()
        page.get_by_text("set 'bad' has 2 item(s) pending review now, 1 when they were shown; nothing was marked "
                         "accepted: look at its items again (the table is refreshed)").first.wait_for()
        page.wait_for_function("() => document.querySelector('#set-items').innerText.includes(\"a teammate's <b>lamp</b>\")")
        assert table_column(page, "set-items", 2) == ["pending", "pending"]
        assert "nothing was marked accepted" in page.locator("#curation-status").inner_text()
        assert review_histories(config.database, "bad") == {}  # nothing written
        page.locator("#accept-all").click()
        page.wait_for_function("() => document.querySelector('#curation-status').innerText.includes('accepted 2 item(s)')")
        assert table_column(page, "set-items", 2) == ["accepted", "accepted"]
    assert dialogs == []
    assert sorted(review_histories(config.database, "bad")) == sorted(ids + [edit.id])
