"""Studio callbacks on input they cannot act on (real SQLite file, tiny real LM): a re-run whose
pending edits cannot reach the open step says so (it showed "not flipped" as if an edit had been
tried there); an altered saved slice from the browser is reported in its own row."""

from __future__ import annotations

import gradio as gr
import pytest

from app.studio.callbacks import Studio
from app.studio.errors import shown_as_gr_error
from app.studio.session import EditError, Session
from tests.studio.conftest import OraclePolicy, record_lm_run


def test_a_rerun_at_a_step_no_pending_edit_reaches_is_a_user_error(studio_config, studio_world):
    studio = Studio(studio_config)
    dataset = studio_world.dataset()
    run_id = record_lm_run(studio_config.database, dataset, OraclePolicy(dataset))
    session = studio.goto(studio.open(Session(), run_id, "1_0"), 3)  # e -> a -> c: at c
    session = studio.apply_edit(session, 0, "a staircase going up", "correction", "tester")
    studio.rerun_decision(session)  # at c the edit is offered: the re-run runs
    at_start = studio.goto(session, 1)  # at e: c lies ahead, its view is neither offered nor in the history
    assert at_start.edits == session.edits
    with pytest.raises(gr.Error, match="no edited view is, so the decision could not change"):
        shown_as_gr_error(studio.rerun_decision)(at_start)


def test_an_altered_saved_slice_is_one_unreadable_row_and_the_others_still_show(studio_config):
    """Saved slices come back from the browser (untrusted): a tampered entry is reported in its
    own row instead of failing the whole table with an AttributeError or KeyError."""
    studio = Studio(studio_config)
    good = {"name": "failures", "filter": {"outcome": "failure", "text": "", "scan": "", "edited_only": False}}
    altered = [{"name": "t", "filter": {"outcome": "all", "text": 3, "scan": "", "edited_only": False}},
               {"name": "b", "filter": {"outcome": "all", "text": "", "scan": "", "edited_only": "yes"}},
               {"name": "l", "filter": ["all"]}, {"filter": {}}, "failures", {"name": "n"}]
    table = studio.slice_table(studio_config.run_id, altered + [good])
    assert [row[0] for row in table[:-1]] == [f"saved slice {i}: unreadable" for i in range(1, len(altered) + 1)]
    assert "text=3: text" in table[0][1] and "edited_only='yes'" in table[1][1] and "a mapping" in table[2][1]
    assert table[-1][:2] == ["failures", "failure"]


def test_applying_a_blame_that_found_no_fix_says_so(studio_config):
    """After a blame that found no fixing edit ("no single caption edit tried here makes the
    teacher's choice win"), 'apply the best fix' said "no blame with a fixing edit yet: click
    'blame this failure' first", asking for the blame just shown; now it says the blame found none."""
    studio = Studio(studio_config)
    session = studio.open(Session(), studio_config.run_id, "1_0")
    with pytest.raises(EditError, match=r"^no blame yet: click 'blame this failure' first$"):
        studio.apply_blame_fix(session, None, "tester")
    with pytest.raises(EditError, match=r"^this failure's blame found no fixing edit at step 2 \(no single caption edit "
                                        r"tried there makes the teacher's choice win\): nothing to apply$"):
        studio.apply_blame_fix(session, {"step": 2, "best_edit": None}, "tester")
    assert session.step == 1 and session.edits == []


def test_a_fix_with_one_bad_replacement_logs_none_of_them(studio_config):
    """Applying a blame fix checks every replacement before it logs the first: one view the step
    does not show (or a text no caption may hold) leaves no half-applied fix behind."""
    from storage.edits import list_edits

    studio = Studio(studio_config)
    session = studio.open(Session(), studio_config.run_id, "1_0")
    context, _ = studio._context(session)  # noqa: SLF001
    scan, viewpoint, view = context.view_key(0)
    good = {"scan": scan, "viewpoint": viewpoint, "view": view, "text": "a staircase going up"}
    for bad in ({**good, "view": view + 40}, {**good, "text": "A Kitchen"}):  # not shown here; capitals
        blame = {"step": 1, "best_edit": {"overrides": [good, bad]}}
        with pytest.raises(EditError):
            studio.apply_blame_fix(session, blame, "tester")
        assert session.edits == [] and list_edits(studio_config.database) == []


def test_a_fix_whose_view_already_reads_its_text_skips_that_view_and_a_refused_fix_stays_put(studio_config, studio_world):
    """A replacement whose view already shows its text (a pending edit made it so) is left out
    instead of failing half-way ("the new caption equals the current one" after the first was
    logged); a refused fix leaves the session at its step."""
    from storage.edits import list_edits

    studio = Studio(studio_config)
    dataset = studio_world.dataset()
    run_id = record_lm_run(studio_config.database, dataset, OraclePolicy(dataset))  # e -> a -> c -> d
    session = studio.open(Session(), run_id, "1_0")
    context, _ = studio._context(session)  # noqa: SLF001
    key = context.view_key(0)
    session = studio.apply_edit(session, 0, "a staircase going up", "probe", "tester")
    logged = len(list_edits(studio_config.database))
    item = {"scan": key[0], "viewpoint": key[1], "view": key[2], "text": "a staircase going up"}
    with pytest.raises(EditError, match="already shows every one of these captions"):
        studio.apply_blame_fix(session, {"step": 1, "best_edit": {"overrides": [item]}}, "tester")
    assert len(list_edits(studio_config.database)) == logged
    at_two = studio.goto(session, 2)
    with pytest.raises(EditError, match="does not show"):
        studio.apply_blame_fix(at_two, {"step": 1, "best_edit": {"overrides": [{**item, "view": key[2] + 40}]}}, "tester")
    assert at_two.step == 2 and len(list_edits(studio_config.database)) == logged


def test_corrections_keep_their_history_effect_while_probes_are_pending(studio_config, studio_world):
    """A correction changes every step that shows its view, history included; a probe only its
    own step's panorama. With both pending, a re-run at a later step reads the correction in its
    history and not the probe (the session took one scope for all: 'decision' as soon as any
    probe was pending, so the correction was dropped, or the re-run refused as unreachable)."""
    studio = Studio(studio_config)
    dataset = studio_world.dataset()
    run_id = record_lm_run(studio_config.database, dataset, OraclePolicy(dataset))  # e -> a -> c -> d
    session = studio.apply_edit(studio.open(Session(), run_id, "1_0"), 0, "a staircase going up", "correction", "tester")
    session = studio.apply_edit(studio.goto(session, 2), 0, "a small red kitchen", "probe", "tester")
    reopened = studio.goto(studio.open(Session(), run_id, "1_0"), 3)  # both come back as pending edits
    assert reopened.corrections() and reopened.probes(2) and not reopened.probes()  # the probe is step 2's
    shown = studio._shown_context(reopened).prompt  # noqa: SLF001
    assert "a staircase going up" in shown and "a small red kitchen" not in shown
    studio.rerun_decision(reopened)  # reaches the step through its history: runs (it was refused as unreachable)
    at_two = studio._shown_context(studio.goto(reopened, 2)).prompt  # noqa: SLF001
    assert "a staircase going up" in at_two and "a small red kitchen" in at_two  # history: correction; panorama: probe


@pytest.mark.parametrize("kind, scope", [("rule", "correction"), ("restore", "correction"), ("swap", "probe"), ("neutralise", "probe")])
def test_a_blame_fix_is_pending_as_blame_re_rolled_it(studio_config, studio_world, kind, scope):
    """A fix that could be the view's caption becomes a pending correction, a neutral or swapped
    caption a probe (blame's re-rollout applies them so: `core.counterfactual.blame._rerolled`)."""
    studio = Studio(studio_config)
    dataset = studio_world.dataset()
    run_id = record_lm_run(studio_config.database, dataset, OraclePolicy(dataset))
    session = studio.open(Session(), run_id, "1_0")
    key = studio._context(session)[0].view_key(0)  # noqa: SLF001
    item = {"scan": key[0], "viewpoint": key[1], "view": key[2], "text": "a staircase going up"}
    session = studio.apply_blame_fix(session, {"step": 1, "best_edit": {"kind": kind, "overrides": [item]}}, "tester")
    assert [(e.scope, e.text) for e in session.edits] == [(scope, "a staircase going up")]


def test_a_fix_of_two_views_one_edited_meanwhile_by_a_teammate_logs_neither(studio_config, studio_world):
    """The fix's edits are logged in one transaction: when a teammate edited the second view after
    this page loaded it, the fix is refused as stale and the first view's edit is not left logged
    (it was: half a fix, in the log and on every teammate's page, while this page showed none)."""
    from storage.edits import StaleEditError, list_edits, record_edit

    studio = Studio(studio_config)
    dataset = studio_world.dataset()
    run_id = record_lm_run(studio_config.database, dataset, OraclePolicy(dataset))
    session = studio.open(Session(), run_id, "1_0")
    step = next(s for s in range(1, studio.step_count(session) + 1)
                if len(set(studio._context(studio.goto(session, s))[0].view_keys())) > 1)  # noqa: SLF001
    first, second = list(dict.fromkeys(studio._context(session)[0].view_keys()))[:2]  # noqa: SLF001
    session = studio.goto(session, 1)
    record_edit(studio_config.database, dataset, *second, "a room with a red door", scope="correction", author="teammate")
    items = [{"scan": k[0], "viewpoint": k[1], "view": k[2], "text": "a staircase going up"} for k in (first, second)]
    with pytest.raises(StaleEditError, match=f"{second[1]} view {second[2]}: parent edit None is stale"):
        studio.apply_blame_fix(session, {"step": step, "best_edit": {"kind": "rule", "overrides": items}}, "tester")
    assert [(e.author, e.key) for e in list_edits(studio_config.database)] == [("teammate", second)]
    assert session.edits == [] and session.step == 1
