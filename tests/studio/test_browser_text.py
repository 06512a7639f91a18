"""Real-browser tests of text that could show as other than typed: a caption's quotes in the
charts, a 300-letter word and an instruction's line breaks in Replay, a caption holding markup in
the token attributions and their summary, and untrusted names holding markup or markdown (an author, a reason, a set
name, a run's model name) in every tab.

Split from test_browser.py (same markers and Chromium fixtures) to keep files under ~500 lines.
"""

from __future__ import annotations

import dataclasses

import pytest

from tests.studio.browser import chromium, choose, explain_step, export_accepted_set, new_page, skip_without_chromium
from tests.studio.conftest import HOSTILE, serve

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(autouse=True)
def _needs_chromium():
    skip_without_chromium()


QUOTED = 'a "quoted" hallway'
LONG_WORD = "z" * 300
LINES = "walk to the stairs\r\ngo down one floor\r\nstop by the door. "  # as R2R writes 56 of its instructions


@pytest.fixture
def awkward_text_studio(tmp_path, tiny_lm):
    """The studio on a synthetic world whose viewpoint b reads QUOTED in every view and whose
    instruction 2_0 holds a 300-letter word and 2_1 three lines (episode 2 starts at b); yields (url, run id)."""
    from app.studio import StudioConfig
    from storage.database import open_database
    from tests.conftest import SyntheticWorld
    from tests.studio.conftest import record_lm_run

    world = SyntheticWorld(tmp_path / "r2r").write()
    captions = world.load(world.captions_file)
    for entry in captions["b"].values():
        entry["global_cap"] = QUOTED
    world.save(world.captions_file, captions)
    episodes = world.load("annotations/R2R_val_seen.json")
    episodes[1]["instructions"][0] = f"Turn {LONG_WORD} right and stop."
    episodes[1]["instructions"][1] = LINES
    world.save("annotations/R2R_val_seen.json", episodes)
    dataset = world.dataset()
    db = open_database(f"sqlite:///{tmp_path / 'awkward.db'}")
    run_id = record_lm_run(db, dataset, tiny_lm)
    try:
        with serve(StudioConfig(dataset, db, lambda: tiny_lm, export_dir=tmp_path / "exports")) as url:
            yield url, run_id
    finally:
        db.close()


def _tick_labels(page, elem_id: str) -> list[str]:
    page.locator(f"#{elem_id} .js-plotly-plot .ytick text").first.wait_for()
    return page.evaluate(f"() => Array.from(document.querySelectorAll('#{elem_id} .ytick text'), t => t.textContent)")


def test_plot_labels_show_a_caption_s_quotes_as_typed(awkward_text_studio):
    """Plotly decodes &lt; but not &quot;: a caption with a quote showed as &quot; in the charts."""
    url, run_id = awkward_text_studio
    with chromium() as browser:
        page = new_page(browser, f"{url}?run={run_id}&episode=2_0&step=1", ready="#cards .ln-card")
        labels_before = labels = _tick_labels(page, "probabilities")
        assert any(QUOTED in label for label in labels) and not any("&quot;" in label for label in labels)
        choose(page, "edit-candidate", "#0")
        page.locator("#new-caption textarea").fill('a door marked "exit" <b>here</b>')
        page.locator("#rerun-decision").click()
        page.get_by_test_id("flip-badge").wait_for()
        labels = _tick_labels(page, "comparison")
        assert '#0 a door marked "exit" <b>here</b> (edited)' in labels and not any("&quot;" in label for label in labels)
        # the chart of the recorded decision keeps the caption it read, marked: not the edited panorama's bars
        page.wait_for_function("() => document.querySelector('#probabilities').textContent.includes('edited since')")
        recorded = _tick_labels(page, "probabilities")
        read = next(label for label in labels_before if label.startswith("#0 "))
        assert read + " (as recorded; edited since)" in recorded


def test_a_long_word_in_an_instruction_or_an_edit_wraps_inside_its_box(awkward_text_studio):
    url, run_id = awkward_text_studio
    overflow = "(sel) => { const e = document.querySelector(sel); return e.scrollWidth - e.clientWidth; }"
    with chromium() as browser:
        page = new_page(browser, f"{url}?run={run_id}&episode=2_0&step=1", ready="#cards .ln-card")
        assert LONG_WORD in page.locator("#instruction").inner_text()
        assert page.evaluate(overflow, "#instruction .ln-instruction") <= 1
        choose(page, "edit-candidate", "#0")
        page.locator("#new-caption textarea").fill(f"a {LONG_WORD} hall")
        page.locator("#apply-edit").click()
        page.wait_for_function(f"() => document.querySelector('#pending').innerText.includes('{LONG_WORD}')")
        assert page.evaluate(overflow, "#pending li") <= 1


def test_an_instruction_s_line_breaks_show_as_the_model_reads_them(awkward_text_studio):
    """The prompt holds an instruction raw, line breaks included (LANGNAV_FORMAT §6): Replay showed
    them as spaces, one run-on line."""
    url, run_id = awkward_text_studio
    with chromium() as browser:
        page = new_page(browser, f"{url}?run={run_id}&episode=2_1&step=1", ready="#cards .ln-card")
        shown = page.locator("#instruction .ln-instruction").inner_text()
        assert "walk to the stairs\ngo down one floor\nstop by the door." in shown


HOSTILE_AUTHOR = '<script>alert("author")</script><img src=y onerror=alert(2)>'
HOSTILE_SET = '**bold** [click](https://evil.example/s) <img src=z onerror=alert(3)>'
HOSTILE_REASON = '<b id=injected>reason</b> [evil](https://evil.example/r) _em_'
HOSTILE_MODEL = '</script><img src=m onerror=alert(4)> **model**'
#: what an injection would have made: elements from the strings' markup or markdown, or a script holding their alerts
_INJECTED = """() => [
  ...document.querySelectorAll("img[src='x'], img[src='y'], img[src='z'], img[src='m'], #injected, a[href^='https://evil']"),
  ...Array.from(document.querySelectorAll('strong, em')).filter(e => ['bold', 'model', 'em'].includes(e.textContent)),
  ...Array.from(document.querySelectorAll('script')).filter(s => /alert\\((2|3|4|"author")\\)/.test(s.textContent)
                                                           && !s.textContent.startsWith('window.gradio_config')),
].map(e => e.outerHTML.slice(0, 120))"""


def test_an_author_set_name_reason_and_model_name_with_markup_show_as_text_in_every_tab(studio_config):
    """Untrusted names (a teammate's author and reason, a set's name, a run's model name) are shown
    escaped wherever they appear — Browse's run menu, Replay's pending list and history, the edit log,
    the set, its status line and its export manifest, Compare's summary — never as HTML or markdown."""
    from core.eval import run_rollouts, score_rollouts
    from storage.browse import stored_episode
    from storage.edits import record_edit
    from storage.provenance import ModelInfo
    from storage.runs import record_run
    from tests.studio.conftest import OraclePolicy

    dataset, db = studio_config.dataset, studio_config.database
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), OraclePolicy(dataset))
    record_run(db, dataset, ModelInfo(HOSTILE_MODEL, revision="r"), "val_seen", "oracle", rollouts,
               score_rollouts(dataset, "val_seen", rollouts)[0])
    record_edit(db, dataset, "synth01", "e", 12, "a corrected hall", scope="correction", author=HOSTILE_AUTHOR,
                reason=HOSTILE_REASON, decision_id=stored_episode(db, studio_config.run_id, "1_0").decision_id(1))
    dialogs: list[str] = []
    with serve(dataclasses.replace(studio_config, author=HOSTILE_AUTHOR)) as url, chromium() as browser:
        page = new_page(browser, f"{url}?run={studio_config.run_id}&episode=1_0&step=1", dialogs, ready="#cards .ln-card")
        assert HOSTILE_AUTHOR in page.locator("#pending").inner_text() and HOSTILE_REASON in page.locator("#pending").inner_text()
        assert HOSTILE_AUTHOR in page.locator("#history").inner_text()
        assert page.evaluate(_INJECTED) == []
        page.get_by_role("tab", name="Browse").click()
        page.locator("#run-choice input").click()
        assert any(HOSTILE_MODEL in option for option in page.get_by_role("option").all_inner_texts())
        page.keyboard.press("Escape")
        page.get_by_role("tab", name="Corrections").click()
        page.wait_for_function("(a) => document.querySelector('#edit-log').innerText.includes(a)", arg=HOSTILE_AUTHOR)
        export_accepted_set(page, HOSTILE_SET)
        page.wait_for_function("(s) => document.querySelector('#export-manifest').innerText.includes(s)", arg=HOSTILE_SET)
        assert HOSTILE_SET in page.locator("#curation-status").inner_text()
        page.locator("#chosen-set input").click()
        assert any(HOSTILE_SET in option for option in page.get_by_role("option").all_inner_texts())
        page.keyboard.press("Escape")
        assert page.evaluate(_INJECTED) == []
        page.get_by_role("tab", name="Compare").click()
        page.locator("#run-compare").click()
        page.locator("#compare-summary b").first.wait_for()
        assert HOSTILE_MODEL in page.locator("#compare-summary").inner_text()
        assert page.evaluate(_INJECTED) == []
    assert dialogs == []


def test_a_caption_holding_markup_shows_as_text_in_the_token_attributions(launched_studio):
    """The hostile caption of episode 1's first view (tests/studio/conftest.py), cut into tokens,
    each a HighlightedText span: their texts read back as the caption, no element made of it, no
    script run (nor escaped twice: ``&lt;`` on screen); the summary in words under it names the
    candidate by that caption, as text too, with its summed score's sign in words."""
    url, config = launched_studio
    dialogs: list[str] = []
    with chromium() as browser:
        page = new_page(browser, f"{url}?run={config.run_id}&episode=1_0&step=1", dialogs, ready="#cards .ln-card")
        explain_step(page)
        shown = page.evaluate("() => Array.from(document.querySelectorAll('#attributions .token .text'), t => t.textContent).join('')")
        assert HOSTILE in shown and "&lt;" not in shown
        assert page.locator("#attributions img").count() == 0
        summary = page.locator("#attribution-summary").inner_text()
        assert f"#0 “{HOSTILE}”: " in summary and "&lt;" not in summary
        assert "for the choice" in summary or "against" in summary
        assert page.locator("#attribution-summary li").count() == 1  # one candidate at this step
        assert page.locator("#attribution-summary img").count() == 0
    assert dialogs == []
