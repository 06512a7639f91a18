"""Real-browser tests: Playwright driving Debian's Chromium against a launched studio.

The full scenario of the issue: filter to failures, open one, edit a caption, re-run (badge and
changed probabilities), see the edit in the history, re-run from here, build and export a set
and check the downloaded files; plus two browser contexts editing at once, deep links, and the
hostile caption rendering as text.
"""

from __future__ import annotations

import copy
import dataclasses
import time
import zipfile
from urllib.parse import quote

import pytest

from storage.edits import list_edits
from tests.studio.browser import (chromium, choose, explain_step, new_page, open_episode_by_row, plot_series, skip_without_chromium,
                                  table_column)
from tests.studio.conftest import HOSTILE, serve

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(autouse=True)
def _needs_chromium():
    skip_without_chromium()


def test_full_scenario_in_chromium(launched_studio, tmp_path):
    url, config = launched_studio
    dialogs: list[str] = []
    with chromium() as browser:
        page = new_page(browser, url, dialogs)
        page.locator("#outcome").get_by_text("failure", exact=True).click()
        page.wait_for_function("() => !document.querySelector('#episodes').innerText.includes('success')")
        outcomes = table_column(page, "episodes", 1)
        assert outcomes and set(outcomes) == {"failure"}
        first = table_column(page, "episodes", 0)[0]

        open_episode_by_row(page, 0)
        assert first in page.locator("#instruction").inner_text()
        page.wait_for_function("() => document.activeElement && document.activeElement.classList.contains('ln-instruction')")
        cards = page.locator("#cards").inner_text()
        if first.startswith("1_"):
            assert HOSTILE in cards  # shown as text, never as an element
        assert page.locator("#cards img[src='x']").count() == 0
        page.locator("#map .js-plotly-plot .main-svg").first.wait_for()

        choose(page, "edit-candidate", "#0")
        shown = page.locator('#cards [data-candidate="0"] .ln-cap').inner_text()
        page.wait_for_function("(shown) => document.querySelector('#new-caption textarea').value === shown", arg=shown)
        page.locator("#new-caption textarea").fill("a staircase going up to the landing")
        page.locator("#rerun-decision").click()
        badge = page.get_by_test_id("flip-badge")
        badge.wait_for()
        assert badge.inner_text() in ("FLIPPED", "unchanged")
        assert page.locator("#badge [role=status][aria-live=polite] [data-testid=flip-badge]").count() == 1  # read out
        before, after = plot_series(page, "comparison")
        assert len(before) == len(after) and before != after
        page.wait_for_function("() => document.querySelector('#history').innerText.includes('a staircase going up')")
        assert "a staircase going up to the landing" in page.locator("#pending").inner_text()
        assert page.locator("#history img, #episodes img, #pending img").count() == 0

        explain_step(page)

        page.locator("#rerun-from-here").click()
        page.locator("#rerollout-metrics table").wait_for()
        assert "re-run from step 1" in page.locator("#rerollout-metrics").inner_text()

        page.get_by_role("tab", name="Corrections").click()  # the log shows the Replay edits without a refresh
        page.wait_for_function("() => document.querySelector('#edit-log').innerText.includes('a staircase going up to the landing')")
        page.locator("#set-name textarea").fill("browser set")
        page.locator("#build-set").click()
        page.wait_for_function("() => document.querySelector('#set-items').innerText.includes('draft')")
        page.wait_for_timeout(500)  # the set box's own change event has run: the build's status line stays
        assert "added" in page.locator("#curation-status").inner_text() and "browser set" in page.locator("#curation-status").inner_text()
        page.locator("#submit-set").click()
        page.wait_for_function("() => document.querySelector('#set-items').innerText.includes('submitted')")
        page.locator("#accept-all").click()
        page.wait_for_function("() => document.querySelector('#set-items').innerText.includes('accepted')")
        page.wait_for_function("() => document.querySelector('#set-provenance').innerText.includes("
                               "'1 of 1 accepted item accepted by their own author')")  # the studio's author accepted it
        page.locator("#export-set").click()
        link = page.locator("#export-file a").first
        link.wait_for()
        with page.expect_download() as download:
            link.click()
        saved = tmp_path / "bundle.zip"
        download.value.save_as(saved)
        with zipfile.ZipFile(saved) as bundle:
            names = set(bundle.namelist())
            assert {"records.jsonl", "train.jsonl", "manifest.json"} <= names
            assert bundle.read("records.jsonl").strip()
        assert "browser set" in page.locator("#export-manifest").inner_text()
        assert "exported 1 record(s)" in page.locator("#curation-status").inner_text()
        chosen = page.locator("#chosen-set input")  # a set name typed that names no set: the export is refused
        chosen.fill("no such set")
        chosen.press("Enter")
        page.locator("#export-set").click()
        page.wait_for_function("() => document.querySelector('#curation-status').innerText.includes('export failed')")
        assert page.locator("#export-file a").count() == 0  # the earlier bundle is gone: it could pass for this one
        page.reload()
        page.get_by_role("tab", name="Corrections").click()  # a reloaded page shows a set's items, not an empty box
        page.wait_for_function("() => document.querySelector('#chosen-set input').value !== ''")
        page.wait_for_function("() => document.querySelector('#set-items').innerText.includes('accepted')")
    assert dialogs == []


def test_two_browser_contexts_keep_separate_pending_edits(launched_studio):
    url, config = launched_studio
    with chromium() as browser:
        alice, bob = new_page(browser, url), new_page(browser, url)
        open_episode_by_row(alice, 0)
        open_episode_by_row(bob, 1)
        for page, text in ((alice, "alice sees a red door"), (bob, "bob sees a blue door")):
            choose(page, "edit-candidate", "#0")
            page.locator("#new-caption textarea").fill(text)
            page.locator("#apply-edit").click()
        for page, mine, theirs in ((alice, "alice sees", "bob sees"), (bob, "bob sees", "alice sees")):
            page.wait_for_function(f"() => document.querySelector('#pending').innerText.includes('{mine}')")
            assert theirs not in page.locator("#pending").inner_text()
            assert theirs not in page.locator("#cards").inner_text()
            assert page.locator("#edit-candidate input").input_value().startswith("#0 · ")  # still picked, new label
            assert mine in page.locator("#edit-candidate input").input_value()
        alice.locator("#rerun-decision").click()
        alice.get_by_test_id("flip-badge").wait_for()
        alice.locator("#undo").click()  # the verdict was for the undone edit: it goes, and says why
        alice.get_by_text("an edit was undone: re-run the decision").first.wait_for()
        assert alice.get_by_test_id("flip-badge").count() == 0
        choose(alice, "edit-candidate", "#0")
        alice.locator("#new-caption textarea").fill("alice sees a green door")
        alice.locator("#apply-edit").click()  # a new edit: the undo note is not left standing as if current
        alice.get_by_text("the pending edits changed since the last re-run").first.wait_for()
        assert alice.get_by_text("an edit was undone").count() == 0
    texts = {e.new_text for e in list_edits(config.database)}
    assert {"alice sees a red door", "bob sees a blue door"} <= texts


#: whether the episodes table's "min margin" column (the 7th) reads in ascending order, blanks last
SORTED_BY_MARGIN = """() => {
    const cells = [...document.querySelectorAll("#episodes [data-testid^='cell-'][data-testid$='-6']")].map(c => c.innerText.trim());
    const numbers = cells.filter(t => t !== "").map(Number);
    return cells.length > 1 && numbers.every((x, i) => i === 0 || numbers[i - 1] <= x)
        && cells.slice(numbers.length).every(t => t === "");
}"""


def test_deep_link_user_errors_and_saved_slices(launched_studio):
    url, config = launched_studio
    with chromium() as browser:
        page = new_page(browser, f"{url}?run={config.run_id}&episode=2_1&step=1", ready="#instruction .ln-instruction")
        assert "2_1" in page.locator("#instruction").inner_text()
        assert "Step right." in page.locator("#instruction").inner_text()
        page.locator("#rerun-decision").click()  # nothing edited yet: a message, not a crash
        page.get_by_text("there are no pending edits").first.wait_for()
        page.locator("#undo").click()
        page.get_by_text("there is no pending edit to undo").first.wait_for()
        assert page.locator("span.error").count() == 0  # a warning: the edit panel's inputs are not marked failed
        page.locator("#new-caption textarea").fill("still usable")  # enabled and editable (within the usual 60 s)
        page.locator("#edit-candidate input").click()

        page = new_page(browser, f"{url}?run={config.run_id}&episode=2_1&step=two", ready="#instruction .ln-instruction")
        page.get_by_text("the link's step cannot be used: step='two'").first.wait_for()  # the episode opens at step 1
        assert "step 1 of" in page.locator("#instruction").inner_text()

        page = new_page(browser, f"{url}?run={config.run_id}&episode=77_7", ready=None)
        page.get_by_text("has no episode '77_7'").first.wait_for()
        page.get_by_test_id("cell-0-0").first.wait_for()  # a warning: Browse still lists the run's episodes
        page = new_page(browser, f"{url}?run=999&episode=1_0", ready=None)
        page.get_by_text(f"unknown run 999 in this database; showing run {config.run_id} instead").first.wait_for()
        page.get_by_test_id("cell-0-0").first.wait_for()
        bait = '<a href="https://evil.example/">session expired, log in</a>'
        page = new_page(browser, f"{url}?run={quote(bait)}&episode=1_0", ready=None)
        page.get_by_text(f"run={bait!r}").first.wait_for()  # the link's markup is shown as text ...
        assert page.locator("a[href='https://evil.example/']").count() == 0  # ... never as a link

        page = new_page(browser, url)
        page.get_by_role("tab", name="Replay").click()  # nothing open yet: says how to open an episode
        assert "No episode is open" in page.locator("#deep-link").inner_text()
        page.locator("#rerun-decision").click()
        page.get_by_text("no episode is open: pick one in the Browse tab first").first.wait_for()
        page.get_by_role("tab", name="Browse").click()
        page.locator("#outcome").get_by_text("failure", exact=True).click()
        page.wait_for_function("() => !document.querySelector('#episodes').innerText.includes('success')")
        choose(page, "sort-by", "min margin")  # the menu names the table's column; the key sorts
        page.wait_for_function(SORTED_BY_MARGIN)
        page.get_by_text("saved slices").click()
        page.locator("#slice-name textarea").fill("my failures")
        page.locator("#save-slice").click()
        page.wait_for_function("() => document.querySelector('#slices').innerText.includes('my failures')")
        page.reload()  # slices are kept in this browser's storage
        page.get_by_test_id("cell-0-0").first.wait_for()
        page.get_by_text("saved slices").click()
        page.wait_for_function("() => document.querySelector('#slices').innerText.includes('my failures')")


def test_step_scrubber_and_play(oracle_run, launched_studio):
    url, config = launched_studio
    with chromium() as browser:
        page = new_page(browser, f"{url}?run={oracle_run}&episode=1_0&step=1", ready="#instruction .ln-instruction")
        assert "step 1 of 4" in page.locator("#instruction").inner_text()
        page.locator("#new-caption textarea").fill("typed for step 1, never applied")
        page.locator("#next-step").click()
        page.wait_for_function("() => document.querySelector('#instruction').innerText.includes('step 2 of 4')")
        assert "step=2" in page.url  # the address bar follows the open step
        assert page.locator("#new-caption textarea").input_value() == ""  # it was for a caption of step 1
        page.locator("#new-caption textarea").fill("typed with no candidate picked")
        page.locator("#rerun-decision").click()  # refused with the reason, not re-run without the text
        page.get_by_text("choose the candidate whose caption you want to edit").first.wait_for()
        assert page.get_by_test_id("flip-badge").count() == 0
        page.locator("#prev-step").click()
        page.wait_for_function("() => document.querySelector('#instruction').innerText.includes('step 1 of 4')")
        box = page.locator("#step-slider input[type=number]")
        box.fill("3")
        box.press("Enter")  # the typed step opens on Enter, the keyboard staying in the box
        page.wait_for_function("() => document.querySelector('#instruction').innerText.includes('step 3 of 4')")
        assert "step=3" in page.url
        box.fill("99")
        box.press("Enter")  # past the end: the last step, not an error over the screen
        page.wait_for_function("() => document.querySelector('#instruction').innerText.includes('step 4 of 4')")
        assert page.locator(".error").count() == 0
        box.fill("2")
        box.press("Enter")
        page.wait_for_function("() => document.querySelector('#instruction').innerText.includes('step 2 of 4')")
        bar = page.locator("#step-slider input[type=range]")
        bar.focus()
        bar.press("ArrowRight")  # the bar by keyboard opens the step it moved to
        page.wait_for_function("() => document.querySelector('#instruction').innerText.includes('step 3 of 4')")
        bar.press("Home")
        page.wait_for_function("() => document.querySelector('#instruction').innerText.includes('step 1 of 4')")
        page.locator("#play").click()
        page.wait_for_function("() => document.querySelector('#instruction').innerText.includes('step 4 of 4')",
                               timeout=30_000)
        assert page.locator("#cards .ln-card.ln-teacher").count() >= 1
        # a re-rollout on screen belongs to the edits it ran under: an undo takes it off the map and the table
        choose(page, "edit-candidate", "#0")
        page.locator("#new-caption textarea").fill("a staircase going up to the landing")
        page.locator("#rerun-from-here").click()
        page.locator("#rerollout-metrics table").wait_for()
        traces = "() => Array.from(document.querySelector('#map .js-plotly-plot').data, t => t.name)"
        page.wait_for_function(f"() => ({traces})().includes('re-rollout')")
        page.locator("#undo").click()
        page.wait_for_function("() => !document.querySelector('#rerollout-metrics table')")
        page.wait_for_function(f"() => !({traces})().includes('re-rollout')")


def test_sweeps_tab_runs_reopens_and_reports_a_malformed_rule(launched_studio):
    from storage.blames import sweep_reports

    url, config = launched_studio
    with chromium() as browser:
        page = new_page(browser, url)
        page.get_by_role("tab", name="Sweeps").click()
        page.locator("#sweep-rules textarea").fill("drop-details\nhallway ->")
        page.locator("#run-sweep").click()
        page.get_by_text("rule 2 'hallway ->': nothing after '->'").first.wait_for()
        assert sweep_reports(config.database) == []
        page.locator("#sweep-rules textarea").fill("hallway -> staircase\ndrop-details")
        page.locator("#sweep-limit input").fill("2")
        page.locator("#run-sweep").click()
        page.locator("#sweep-summary b").first.wait_for()
        stored = sweep_reports(config.database, config.run_id)
        assert len(stored) == 1 and len(stored[0].episodes) == 2 and stored[0].config["source"] == "studio"
        assert table_column(page, "sweep-slices", 0) == list(stored[0].slices)
        assert table_column(page, "sweep-slices", 3) == [str(s["flips"]) for s in stored[0].slices.values()]
        bars = plot_series(page, "sweep-chart")[0]
        assert bars == pytest.approx([100 * s["change"]["sr"] for s in stored[0].slices.values()])
        assert f"sweep {stored[0].id}" in page.locator("#stored-sweeps input").input_value()
        page.reload()  # a fresh page lists the stored sweep and reopens it
        page.get_by_test_id("cell-0-0").first.wait_for()
        page.get_by_role("tab", name="Sweeps").click()
        choose(page, "stored-sweeps", f"sweep {stored[0].id}")
        page.locator("#reopen-sweep").click()
        page.locator("#sweep-summary b").first.wait_for()
        assert table_column(page, "sweep-slices", 3) == [str(s["flips"]) for s in stored[0].slices.values()]


def test_compare_tab_lists_the_episodes_that_changed_between_two_runs(oracle_run, launched_studio):
    from storage.browse import run_episodes

    url, config = launched_studio
    failed = sorted(e.instr_id for e in run_episodes(config.database, config.run_id) if not e.success)
    with chromium() as browser:
        page = new_page(browser, url)
        page.get_by_role("tab", name="Compare").click()
        page.locator("#run-compare").click()  # defaults: A = the older run (the LM), B = the newest (the oracle)
        page.locator("#compare-summary b").first.wait_for()
        assert f"run {config.run_id} (A) vs run {oracle_run} (B)" in page.locator("#compare-summary").inner_text()
        assert page.locator("#compare-summary .compare-made").inner_text() == "Made differently: decode score → oracle"
        assert sorted(table_column(page, "compare-rows", 0)[: len(failed)]) == failed
        assert set(table_column(page, "compare-rows", 3)[: len(failed)]) == {"1"}
        choose(page, "compare-b", f"run {config.run_id} ")  # the same run twice: refused, and the old result goes
        page.locator("#run-compare").click()
        page.get_by_text(f"no comparison: run {config.run_id} compared with itself").first.wait_for()
        assert table_column(page, "compare-rows", 0) == [] and page.locator("#compare-summary .error").count() == 0


def test_ledger_checkbox_marks_the_truly_corrupted_captions_of_a_generated_world(tmp_path, tiny_lm, launched_studio):
    from app.studio import StudioConfig
    from app.studio.callbacks import Studio
    from app.studio.session import Session
    from core.procgen.world import WorldConfig, build_world
    from core.world import Dataset
    from storage.database import open_database
    from tests.studio.conftest import OraclePolicy, record_lm_run, serve

    synthetic_url, _ = launched_studio  # no ledger there: the checkbox is not offered
    root = build_world(tmp_path / "world", WorldConfig(seed=3, scans=2, train_paths=1, val_seen_paths=1, val_unseen_paths=3,
                                                       caption_error_rate=0.5))
    dataset = Dataset(root)
    db = open_database(f"sqlite:///{tmp_path / 'world.db'}")
    run_id = record_lm_run(db, dataset, OraclePolicy(dataset), split="val_unseen")
    config = StudioConfig(dataset, db, lambda: tiny_lm, export_dir=tmp_path / "exports")
    studio = Studio(config)
    instr_id = studio.browse(run_id, "all", "", "", False, "instr_id", False)[0][0][0]
    context, _ = studio._context(studio.open(Session(), run_id, instr_id))  # noqa: SLF001
    wrong = [c for c in (studio.ledger.corruption(context.view_key(i)) for i in range(len(context.panorama.candidates))) if c]
    assert wrong
    try:
        with serve(config) as url, chromium() as browser:
            page = new_page(browser, f"{url}?run={run_id}&episode={instr_id}&step=1", ready="#cards .ln-card")
            assert page.get_by_test_id("ledger-wrong").count() == 0
            page.locator("#show-ledger input").check()
            page.get_by_test_id("ledger-wrong").first.wait_for()
            assert page.get_by_test_id("ledger-wrong").count() == len(wrong)
            shown = page.locator("#cards").inner_text()
            assert all(f"true: {c.true_text}" in shown for c in wrong)
            page.locator("#restore-true").click()
            first_true = wrong[0].true_text.replace("'", "\\'")
            page.wait_for_function(f"() => document.querySelector('#pending').innerText.includes('{first_true}')")
            page.locator("#rerun-decision").click()
            assert page.get_by_test_id("flip-badge").inner_text() in ("FLIPPED", "unchanged")
            page.locator("#show-ledger input").uncheck()
            page.wait_for_function("() => !document.querySelector('#cards').innerText.includes('ledger:')")
            other = new_page(browser, synthetic_url)
            other.get_by_role("tab", name="Replay").click()
            other.locator("#deep-link").wait_for()
            assert page.locator("#show-ledger").is_visible() and not other.locator("#show-ledger").is_visible()
    finally:
        db.close()


@pytest.fixture
def slow_studio(studio_config, tiny_lm):
    """The studio of ``studio_config`` served with a policy that takes 0.3 s more per decision, so
    a sweep of the run lasts long enough to be stopped half-way; yields (url, config)."""
    class SlowDecisions(type(tiny_lm)):
        def decide(self, *args, **kwargs):
            time.sleep(0.3)
            return super().decide(*args, **kwargs)

    slow = copy.copy(tiny_lm)
    slow.__class__ = SlowDecisions
    config = dataclasses.replace(studio_config, policy_factory=lambda: slow)
    config.run_id = studio_config.run_id  # type: ignore[attr-defined]
    with serve(config) as url:
        yield url, config


def _start_sweep(page, limit: int = 0) -> None:
    page.get_by_role("tab", name="Sweeps").click()
    page.locator("#sweep-rules textarea").fill("drop-details")
    page.locator("#sweep-limit input").fill(str(limit))
    page.locator("#run-sweep").click()


def test_a_sweep_stops_on_the_button_and_when_its_tab_is_closed(slow_studio):
    from storage.blames import sweep_reports

    url, config = slow_studio
    with chromium() as browser:
        page = new_page(browser, url)
        _start_sweep(page)
        page.get_by_text("episodes swept").first.wait_for()
        page.locator("#stop-sweep").click()
        page.get_by_text("sweep stopped after").first.wait_for()
        assert sweep_reports(config.database) == []

        _start_sweep(page)
        page.get_by_text("episodes swept").first.wait_for()
        page.context.close()  # the tab goes while its sweep runs: nobody waits for the result
        other = new_page(browser, url)  # a sweep of another page queues behind it on the model
        _start_sweep(other, limit=1)
        other.locator("#sweep-summary b").first.wait_for()
        stored = sweep_reports(config.database)
        assert [len(sweep.episodes) for sweep in stored] == [1]  # the closed tab's sweep stopped, storing nothing


def test_a_teammate_s_correction_from_another_studio_is_flagged_until_a_reload(oracle_run, studio_config):
    """Two studios on one SQLite file: bob's correction of a view alice's open episode shows was
    not on her page and her re-run left it out; now stepping says the log has a newer edit, a
    re-run is refused with a reload hint, and the reload shows bob's correction as pending."""
    dialogs: list[str] = []
    with serve(studio_config) as alice_url, serve(studio_config) as bob_url, chromium() as browser:
        link = f"?run={oracle_run}&episode=1_0&step=2"
        alice = new_page(browser, alice_url + link, dialogs, ready="#cards .ln-card")
        bob = new_page(browser, bob_url + link, dialogs, ready="#cards .ln-card")
        choose(bob, "edit-candidate", "#0")
        bob.locator("#edit-scope").get_by_text("correction", exact=False).first.click()
        bob.locator("#new-caption textarea").fill("bob's <b>bold</b> correction")
        bob.locator("#apply-edit").click()
        bob.wait_for_function("() => document.querySelector('#pending').innerText.includes('bold')")
        alice.locator("#next-step").click()
        alice.locator("#prev-step").click()  # the step is shown again: the page says what the log holds
        alice.wait_for_function("() => document.querySelector('#newer-edits').innerText.includes('The edit log has 1 edit(s)')")
        assert alice.locator("#pending b b, #newer-edits b b, #newer-edits .ln-newer b:has-text('bold')").count() == 0
        assert "bob's <b>bold</b> correction" not in alice.locator("#cards").inner_text()
        choose(alice, "edit-candidate", "#2")
        alice.locator("#new-caption textarea").fill("alice's probe")
        alice.locator("#rerun-decision").click()
        alice.get_by_text("synth01/a view 12 changed since this page loaded it").first.wait_for()
        assert alice.get_by_test_id("flip-badge").count() == 0
        alice.reload()
        alice.locator("#cards .ln-card").first.wait_for()
        alice.wait_for_function("() => document.querySelector('#pending').innerText.includes(\"bob's <b>bold</b> correction\")")
        assert "The edit log has" not in alice.locator("#newer-edits").inner_text()
        alice.locator("#rerun-decision").click()
        alice.get_by_test_id("flip-badge").wait_for()
    assert dialogs == []


def test_a_teammate_s_edit_is_warned_of_without_a_click_and_the_page_keeps_what_is_typed(oracle_run, studio_config):
    """The warning that the log holds an edit this page does not show comes by itself (Replay polls
    every `NEWER_POLL_S` seconds while an episode is open): a page with none open asks nothing;
    once one is, a second writer's correction logged through storage is warned of within the poll
    interval and a margin, without any click, and only the warning changes: the cards are not
    rebuilt, the pending probe stays, and the caption half-typed in the edit box keeps its text and
    the focus."""
    from app.studio.replay_panel import NEWER_POLL_S
    from storage.edits import record_edit

    dialogs: list[str] = []
    with serve(studio_config) as url, chromium() as browser:
        page = new_page(browser, f"{url}?run={oracle_run}", dialogs)
        joins: list[str] = []
        page.on("request", lambda request: joins.append(request.url) if "/queue/join" in request.url else None)
        page.wait_for_timeout(NEWER_POLL_S * 1000 + 1500)
        assert joins == []  # no episode open: no poll
        page.locator("#open-id textarea").fill("1_0")
        page.locator("#open-episode").click()
        page.locator("#cards .ln-card").first.wait_for()
        choose(page, "edit-candidate", "#0")
        page.wait_for_function("() => document.querySelector('#new-caption textarea').value !== ''")
        page.locator("#new-caption textarea").fill("alice's probe")
        page.locator("#apply-edit").click()
        page.wait_for_function("() => document.querySelector('#pending').innerText.includes(\"alice's probe\")")
        page.evaluate("() => { document.querySelector('#cards .ln-card').dataset.kept = 'yes'; }")
        box = page.locator("#new-caption textarea")
        box.fill("a half-typed capt")
        record_edit(studio_config.database, studio_config.dataset, "synth01", "a", 12, "bob's correction",
                    scope="correction", author="bob")
        started = time.monotonic()
        page.wait_for_function("() => document.querySelector('#newer-edits').innerText.includes('The edit log has 1 edit(s)')",
                               timeout=(NEWER_POLL_S + 5) * 1000)
        assert time.monotonic() - started <= NEWER_POLL_S + 5
        assert "by bob" in page.locator("#newer-edits").inner_text()
        assert box.input_value() == "a half-typed capt"
        assert page.evaluate("() => document.activeElement === document.querySelector('#new-caption textarea')")
        assert page.evaluate("() => document.querySelector('#cards .ln-card').dataset.kept") == "yes"
        assert "alice's probe" in page.locator("#pending").inner_text()
        assert "bob's correction" not in page.locator("#cards").inner_text()
    assert dialogs == []
