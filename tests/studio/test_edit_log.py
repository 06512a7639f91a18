"""The studio's edit log through its callbacks: every edit and undo appended, sessions kept
apart, a reopened episode showing what was logged, and edits made meanwhile by someone else
refused as stale rather than overwritten — on a real SQLite file with a run of a tiny real LM."""

from __future__ import annotations

import pytest

from app.studio.replay_panel import newer_note, pending_html
from app.studio.session import EditError, Session
from storage.edits import StaleEditError, list_edits
from storage.episode_edits import episode_edits
from tests.studio.conftest import HOSTILE, first_prompt


def test_edits_are_logged_undo_appends_and_history_lists_them(studio, studio_config):
    db = studio_config.database
    session = studio.open(Session(), studio_config.run_id, "1_0")
    session = studio.apply_edit(session, 0, "a wooden staircase", "correction", "tester")
    event = episode_edits(db, studio_config.run_id, "1_0")[-1]
    assert (event.action, event.scope, event.old_text, event.new_text) == ("edit", "correction", HOSTILE, "a wooden staircase")
    session = studio.undo(session, "tester")
    assert session.edits == []
    events = episode_edits(db, studio_config.run_id, "1_0")
    assert [e.action for e in events] == ["edit", "undo"] and events[1].parent_id == events[0].id
    history = studio.history(session)
    assert [row[2] for row in history] == ["edit", "undo"] and history[0][6] == "a wooden staircase"
    with pytest.raises(EditError, match="no pending edit"):
        studio.undo(session, "tester")


def test_two_sessions_keep_separate_pending_edits(studio, studio_config):
    first = studio.open(Session(), studio_config.run_id, "1_0")
    second = studio.open(Session(), studio_config.run_id, "1_1")
    studio.apply_edit(first, 0, "first person's caption", "probe", "alice")
    studio.apply_edit(second, 0, "second person's caption", "probe", "bob")
    assert [e.text for e in first.edits] == ["first person's caption"]
    assert [e.text for e in second.edits] == ["second person's caption"]
    assert "second person" not in studio.screen(first).cards_html
    logged = {(e.author, e.new_text) for e in list_edits(studio_config.database)}
    assert {("alice", "first person's caption"), ("bob", "second person's caption")} <= logged


def test_repeated_edits_of_a_view_count_once_and_undo_steps_back(studio, studio_config, studio_world, tiny_lm):
    session = studio.open(Session(), studio_config.run_id, "1_0")
    for text in ("a first try", "a second try"):
        session = studio.apply_edit(session, 0, text, "probe", "tester")
    assert [e.text for e in session.effective()] == ["a second try"]
    assert session.overrides() == {session.edits[0].key: "a second try"}
    _, _, result = studio.rerun_decision(session)
    prompt, panorama = first_prompt(studio_world.dataset(), "1_0", {session.edits[0].key: "a second try"})
    assert result["after"] == pytest.approx([s.probability for s in tiny_lm.decide(prompt, panorama).scores])
    session = studio.undo(session, "tester")
    assert session.overrides() == {session.edits[0].key: "a first try"}


def test_a_reopened_episode_shows_the_logged_edits_and_edits_from_what_it_shows(studio, studio_config):
    """After a reload (a new session) the corrections and probes the log has in effect on the
    episode's views are pending again: shown, re-run, undoable; the next edit's old text is the
    text shown, and an episode sharing the corrected view shows the correction too."""
    db, run_id = studio_config.database, studio_config.run_id
    before = studio.open(Session(), run_id, "1_0")
    studio.apply_edit(before, 0, "a wooden staircase", "correction", "tester")
    studio.apply_edit(studio.goto(before, 2), 0, "a red door", "probe", "tester")
    reopened = studio.open(Session(), run_id, "1_0")
    assert [(e.text, e.scope, e.logged, e.original) for e in reopened.edits] == [
        ("a wooden staircase", "correction", True, HOSTILE), ("a red door", "probe", True, before.edits[1].original)]
    assert "a wooden staircase" in studio.screen(reopened).cards_html and "(from the edit log: edit " in pending_html(reopened)
    with pytest.raises(EditError, match="equals the current one"):
        studio.apply_edit(reopened, 0, "a wooden staircase", "correction", "tester")
    studio.apply_edit(reopened, 0, HOSTILE, "correction", "tester")
    event = episode_edits(db, run_id, "1_0")[-1]
    assert (event.old_text, event.new_text) == ("a wooden staircase", HOSTILE)
    assert reopened.edits[-1].original == "a wooden staircase"
    shared = studio.open(Session(), run_id, "1_1")  # same path: its step 1 offers the same views
    assert [e.text for e in shared.edits] == []  # the correction is back to what the run read; the probe was 1_0's
    studio.undo(reopened, "tester")  # the correction is "a wooden staircase" again
    assert [e.text for e in studio.open(Session(), run_id, "1_1").edits] == ["a wooden staircase"]
    assert studio.undo(studio.open(Session(), run_id, "1_1"), "tester").edits == []
    assert studio.open(Session(), run_id, "1_0").edits[0].text == "a red door"  # the probe stays with its decision


def test_an_edit_made_meanwhile_by_someone_else_is_a_stale_edit_not_overwritten(studio, studio_config):
    run_id = studio_config.run_id
    alice, bob = studio.open(Session(), run_id, "1_0"), studio.open(Session(), run_id, "1_1")  # both see view e/12
    studio.apply_edit(alice, 0, "alice's caption", "correction", "alice")
    with pytest.raises(StaleEditError, match="stale .*by alice.*reload"):
        studio.apply_edit(bob, 0, "bob's caption", "correction", "bob")
    assert [e.new_text for e in list_edits(studio_config.database)] == ["alice's caption"]
    bob = studio.open(Session(), run_id, "1_1")  # a reload shows alice's correction, and bob edits from it
    assert [e.text for e in bob.edits] == ["alice's caption"]
    studio.apply_edit(bob, 0, "bob's caption", "correction", "bob")
    assert list_edits(studio_config.database)[0].old_text == "alice's caption"


def test_a_rerun_with_an_edit_someone_else_undid_meanwhile_is_refused(studio, studio_config):
    run_id = studio_config.run_id
    alice = studio.apply_edit(studio.open(Session(), run_id, "1_0"), 0, "alice's caption", "correction", "alice")
    bob = studio.open(Session(), run_id, "1_1")  # bob's page holds alice's correction as pending, from the log
    assert [e.text for e in bob.edits] == ["alice's caption"]
    studio.undo(alice, "alice")  # alice takes it back
    for rerun in (studio.rerun_decision, studio.rerun_from_here):
        with pytest.raises(StaleEditError, match=r"synth01/e view 12 changed since this page loaded it \(its latest event is now "
                                                 r"edit \d+ by alice, undo\): reload the episode"):
            rerun(bob)
    bob = studio.open(bob, run_id, "1_1")  # the same page opens the same episode again: that is the reload
    assert bob.edits == []  # reloaded: nothing pending, and a re-run is refused only for having no edits
    with pytest.raises(EditError, match="no pending edits"):
        studio.rerun_decision(bob)


def test_undo_steps_back_through_a_chain_to_what_the_run_read(studio, studio_config):
    db, run_id = studio_config.database, studio_config.run_id
    session = studio.open(Session(), run_id, "1_0")
    for text in ("first", "second", "third"):
        studio.apply_edit(session, 0, text, "correction", "tester")
    shown = []
    for _ in range(3):
        studio.undo(session, "tester")
        shown.append([e.text for e in session.effective()])
    assert shown == [["second"], ["first"], []]
    assert studio.open(Session(), run_id, "1_0").edits == []  # the log agrees: nothing in effect
    # a chain made in an earlier session: a reload shows its head, undo goes back step by step
    for text in ("fourth", "fifth"):
        studio.apply_edit(session, 0, text, "correction", "tester")
    later = studio.open(Session(), run_id, "1_0")
    assert [e.text for e in later.edits] == ["fifth"]
    studio.undo(later, "tester")
    assert [e.text for e in later.edits] == ["fourth"] and "fourth" in studio.screen(later).cards_html
    studio.undo(later, "tester")
    assert later.edits == [] and studio.open(Session(), run_id, "1_0").edits == []
    with pytest.raises(EditError, match="no pending edit"):
        studio.undo(later, "tester")
    texts = [e.new_text for e in reversed(list_edits(db))]
    assert texts[-1] == HOSTILE  # the view reads what the run read again


def test_the_edit_box_starts_from_the_caption_the_card_shows(studio, studio_config):
    from app.studio.replay_panel import EditHandlers

    session = studio.open(Session(), studio_config.run_id, "1_0")
    context, _ = studio._context(session)  # noqa: SLF001
    assert studio.shown_caption(session, 0) == context.panorama.candidates[0].answer and studio.shown_caption(session, None) == ""
    session = studio.apply_edit(session, 0, "a kitchen with a sink", "probe", "tester")
    assert studio.shown_caption(session, 0) == "a kitchen with a sink"  # the pending edit, as its card shows it
    handlers = EditHandlers(studio, studio_config, screen=None)
    unchanged = handlers.with_typed_edit(session, 0, "a kitchen with a sink", "probe", None)  # picked, not retyped
    assert [e.text for e in unchanged.edits] == ["a kitchen with a sink"]  # no second edit, no "equals" error


def test_a_pending_edit_from_the_log_says_whose_it_is_and_why(studio, studio_config, studio_world):
    """An episode opened after `blame --propose` shows its drafts as pending edits that every re-run
    applies; "(from the edit log)" alone did not tell an unverified rewrite nobody reviewed from the
    reviewer's own correction. The line names the edit, its author and its reason (escaped)."""
    from storage.edits import record_edit

    session = studio.open(Session(), studio_config.run_id, "1_0")
    key = studio._context(session)[0].view_key(0)  # noqa: SLF001
    event = record_edit(studio_config.database, studio_world.dataset(), *key, "a kitchen", scope="correction",
                        author="langnav-blame", reason="blame 1_0 step 1: rewrite <i>(unverified)</i>")
    html = pending_html(studio.open(Session(), studio_config.run_id, "1_0"))
    assert (f"(from the edit log: edit {event.id} by langnav-blame, blame 1_0 step 1: rewrite "
            "&lt;i&gt;(unverified)&lt;/i&gt;)") in html


def test_the_history_lists_every_edit_of_the_views_the_episode_shows_and_where_each_was_made(studio, studio_config, studio_world):
    """A teammate's correction of a view this episode shows, made from a sibling episode (same
    start), showed in the pending list but not in the history, which listed only edits made from
    this episode's own decisions; now the history lists it too, saying where it was made. A probe
    made on another episode's decision edits only that decision, and is not listed."""
    from tests.studio.conftest import OraclePolicy, record_lm_run

    dataset = studio_world.dataset()
    run_id = record_lm_run(studio_config.database, dataset, OraclePolicy(dataset))  # 1_0 and 1_1: e -> a -> c -> d
    sibling = studio.open(Session(), run_id, "1_0")
    sibling = studio.apply_edit(sibling, 0, "a wooden staircase", "correction", "teammate")
    studio.apply_edit(sibling, 0, "a small red kitchen", "probe", "teammate")
    mine = studio.open(Session(), run_id, "1_1")
    assert [e.text for e in mine.edits] == ["a wooden staircase"]  # pending: the correction in effect here
    mine = studio.apply_edit(studio.goto(mine, 2), 0, "a long hallway", "probe", "tester")
    history = studio.history(mine)
    columns = studio_history_columns()
    assert [(row[columns.index("new caption")], row[columns.index("author")], row[columns.index("made at")]) for row in history] == [
        ("a wooden staircase", "teammate", "1_0 step 1"), ("a long hallway", "tester", "step 2")]


def studio_history_columns():
    from app.studio.tables import HISTORY_COLUMNS

    return list(HISTORY_COLUMNS)


def test_a_probe_of_a_corrected_view_keeps_the_correction_on_every_other_step(studio, oracle_run):
    """A correction of a view, then a probe of it at the same step: the probe shows on that step's
    panorama and the correction everywhere else (the later steps' history included), live and
    after a reload. The view's newest pending edit hid the older whatever its scope, so the
    correction the log holds left the history; once the probe was undone, a reload (whose log
    restores both chains' heads) and the live page re-ran different prompts."""
    session = studio.open(Session(), oracle_run, "1_0")  # e -> a -> c -> d
    studio.apply_edit(session, 0, "a red door", "correction", "tester")
    studio.apply_edit(session, 0, "a wooden staircase", "probe", "tester")
    key = session.edits[0].key
    assert (session.corrections(), session.probes()) == ({key: "a red door"}, {key: "a wooden staircase"})
    assert "a wooden staircase" in studio._shown_context(session).prompt  # noqa: SLF001
    history = studio._shown_context(studio.goto(session, 2)).prompt.rsplit("Step 2:", 1)[0]  # noqa: SLF001
    assert "a red door" in history and "a wooden staircase" not in history
    studio.undo(session, "tester")  # the probe
    for step in (1, 2):
        reopened = studio.open(Session(), oracle_run, "1_0", step)
        assert studio._shown_context(reopened).prompt == studio._shown_context(studio.goto(session, step)).prompt  # noqa: SLF001


def test_undoing_a_probe_of_a_corrected_view_and_then_the_correction_leaves_nothing_pending(studio, oracle_run):
    """Undoing a probe gives its chain back the text the probe replaced, the view's correction of
    then; once the correction was undone too, a reload took that probe chain for a probe still in
    effect, showing a caption no edit holds any more. A probe chain back at its first text holds
    no probe (as the browse marks count it)."""
    session = studio.open(Session(), oracle_run, "1_0")
    studio.apply_edit(session, 0, "a wooden staircase", "correction", "tester")
    studio.apply_edit(session, 0, "a red door", "probe", "tester")
    studio.undo(studio.undo(session, "tester"), "tester")
    reopened = studio.open(Session(), oracle_run, "1_0")
    assert session.edits == [] and reopened.edits == []
    studio.apply_edit(reopened, 0, "a red door", "probe", "tester")  # the reload knows the chain's head: not stale


def test_a_probe_shows_over_its_view_s_correction_whichever_came_first_live_and_after_a_reload(studio, oracle_run):
    """On its own step a probe shows over the view's correction. The newest edit of the view won
    instead, and a reload orders edits by their log ids, where an undo of a later correction comes
    after the probe: undoing it showed the probe live but the older correction after a reload (and
    the live page lost that correction everywhere: an undo brought back the log's state of a view
    only when no pending edit of the view was left, whatever its scope)."""
    session = studio.open(Session(), oracle_run, "1_0")
    for text, scope in (("a wooden staircase", "correction"), ("a red door", "probe"), ("stairs going up", "correction")):
        studio.apply_edit(session, 0, text, scope, "tester")
    assert "a red door" in studio._shown_context(session).prompt  # noqa: SLF001
    session = studio.undo(studio.open(Session(), oracle_run, "1_0"), "tester")  # a reload, then undo "stairs going up"
    for step in (1, 2):
        shown = studio._shown_context(studio.goto(session, step)).prompt  # noqa: SLF001
        assert shown == studio._shown_context(studio.open(Session(), oracle_run, "1_0", step)).prompt  # noqa: SLF001
        assert ("a red door" in shown.rsplit("Step", 1)[1]) == (step == 1) and ("a wooden staircase" in shown) == (step == 2)


def test_a_probe_that_reads_the_text_its_chain_started_from_is_a_probe(studio, oracle_run):
    """A probe chain back at its start holds no probe only when an undo took it there: a probe made
    to read the correction its chain started from, once that correction was undone, is one."""
    session = studio.open(Session(), oracle_run, "1_0")
    studio.apply_edit(session, 0, "a red door", "correction", "tester")
    studio.apply_edit(session, 0, "a wooden staircase", "probe", "tester")
    studio.undo(studio.open(Session(), oracle_run, "1_1"), "tester")  # from a sibling episode: the correction
    session = studio.apply_edit(studio.open(Session(), oracle_run, "1_0"), 0, "a red door", "probe", "tester")
    assert [(e.text, e.scope) for e in studio.open(Session(), oracle_run, "1_0").edits] == [("a red door", "probe")]


def test_the_cards_and_the_edit_box_show_a_probe_over_its_view_s_correction_whichever_came_first(studio, oracle_run):
    """A probe, then a correction of the same view at its step: the step re-runs (and its prompt
    reads) the probe, as the README says, so its card and the edit box show the probe too, live
    and after a reload; the card showed the view's newest edit whatever its scope, the correction."""
    session = studio.open(Session(), oracle_run, "1_0")
    studio.apply_edit(session, 0, "a red door", "probe", "tester")
    studio.apply_edit(session, 0, "a wooden staircase", "correction", "tester")
    for shown in (session, studio.open(Session(), oracle_run, "1_0")):
        assert "a red door" in studio._shown_context(shown).prompt.rsplit("Step 1:", 1)[1]  # noqa: SLF001
        assert studio.shown_caption(shown, 0) == "a red door"
        card = studio.screen(shown, figures=False).cards_html.split('data-candidate="1"')[0]
        assert "a red door" in card and "a wooden staircase" not in card
        assert studio.screen(shown, figures=False).candidate_labels[0][0].endswith("a red door")


def test_the_pending_list_counts_a_view_s_stacked_edits_per_scope(studio, oracle_run):
    """A correction of a view and a probe of it are two chains, each undone on its own: the
    pending list said "newest of 2 edits; undo steps back" on both, as if one stacked on the
    other; it says so only of edits stacked on earlier edits of the view in the same scope."""
    from app.studio.replay_panel import pending_html

    session = studio.open(Session(), oracle_run, "1_0")
    studio.apply_edit(session, 0, "a red door", "correction", "tester")
    studio.apply_edit(session, 0, "a wooden staircase", "probe", "tester")
    assert "newest of" not in pending_html(session)
    studio.apply_edit(session, 0, "a long hallway", "probe", "tester")
    items = pending_html(session).split("<li>")[1:]
    assert ["newest of" in item for item in items] == [False, True] and "newest of 2 edits" in items[1]


def test_a_probe_of_the_text_an_undone_probe_had_replaced_is_made_once_nothing_shows_it(studio, oracle_run):
    """A correction, a probe over it, the probe undone, then the correction: the card shows what
    the run read and nothing is pending, yet a probe reading the correction's text was refused as
    "the new caption equals the current one" (the probe chain's head, back at its start, read it).
    A probe chain an undo took back to its start replaces the view's corrected caption, as its
    first probe did: the probe is made, shown, re-run and restored by a reload."""
    session = studio.open(Session(), oracle_run, "1_0")
    studio.apply_edit(session, 0, "a red door", "correction", "tester")
    studio.apply_edit(session, 0, "a wooden staircase", "probe", "tester")
    studio.undo(studio.undo(session, "tester"), "tester")
    read = studio.shown_caption(session, 0)
    assert session.edits == [] and read != "a red door"
    studio.apply_edit(session, 0, "a red door", "probe", "tester")
    assert [(e.original, e.text, e.scope) for e in session.edits] == [(read, "a red door", "probe")]
    for shown in (session, studio.open(Session(), oracle_run, "1_0")):
        assert studio.shown_caption(shown, 0) == "a red door"
        assert "a red door" in studio._shown_context(shown).prompt.rsplit("Step 1:", 1)[1]  # noqa: SLF001
    assert studio.undo(session, "tester").edits == [] and studio.open(Session(), oracle_run, "1_0").edits == []


def test_probes_of_one_view_at_two_steps_are_each_their_own_decision_s():
    """An episode that comes back to a viewpoint offers its views at two steps, two decisions: a
    probe made at the first visit edits that decision only. The session kept one probe per view
    whatever its step, so the first visit's probe showed (and re-ran) at the second visit, and a
    probe made there replaced it (failing agents often loop back to a viewpoint)."""
    from app.studio.session import PendingEdit

    key = ("synth01", "a", 12)
    session = Session(run_id=1, instr_id="1_0", step=1)
    session.add(PendingEdit(*key, "a chair", "a red door", "probe", 1, event_id=1))
    session.step = 3
    assert session.probes() == {} and session.overrides() == {} and session.probes(1) == {key: "a red door"}
    session.add(PendingEdit(*key, "a chair", "a blue door", "probe", 3, event_id=2))
    assert session.probes() == {key: "a blue door"} and session.probes(1) == {key: "a red door"}
    assert session.probe_count() == 2 and [e.text for e in session.effective()] == ["a red door", "a blue door"]
    session.add(PendingEdit(*key, "a chair", "a green door", "correction", 3, event_id=3))
    assert session.overrides(1) == {key: "a red door"} and session.overrides(2) == {key: "a green door"}
    assert session.overrides() == {key: "a blue door"} and "newest of" not in pending_html(session)


def test_a_teammate_s_edit_of_a_view_this_page_never_saw_edited_is_refused_and_shown_until_a_reload(studio_config, oracle_run):
    """Two studios on one SQLite file: bob's correction of a view alice's open episode shows,
    made after she opened it, was neither pending on her page nor caught by the stale check (she
    had seen no edit of that view), so her re-run left it out and was logged as what the log
    held, while a reload re-ran it with bob's correction. Now her re-runs are refused with a
    reload hint and her pending list says the log has a newer edit, until she reloads."""
    from app.studio.callbacks import Studio

    alice_studio, bob_studio = Studio(studio_config), Studio(studio_config)
    alice = alice_studio.goto(alice_studio.open(Session(), oracle_run, "1_0"), 2)
    bob = bob_studio.goto(bob_studio.open(Session(), oracle_run, "1_0"), 2)
    with pytest.raises(EditError, match="no pending edits"):
        alice_studio.rerun_decision(alice)
    assert alice_studio.newer_edits(alice) == []
    bob_studio.apply_edit(bob, 0, "bob's correction", "correction", "bob")  # view a/12, candidates 0 and 1
    newer = alice_studio.newer_edits(alice)
    assert [(e.author, e.new_text) for e in newer] == [("bob", "bob's correction")]
    assert "edit log has 1 edit" in newer_note(newer) and "by bob" in newer_note(newer)
    for rerun in (alice_studio.rerun_decision, alice_studio.rerun_from_here):  # nothing of her own pending yet
        with pytest.raises(StaleEditError, match=r"synth01/a view 12 changed since this page loaded it \(its latest event is now "
                                                 r"edit \d+ by bob, edit\): reload the episode"):
            rerun(alice)
    alice_studio.apply_edit(alice, 2, "alice's probe", "probe", "alice")  # another view: logged, yet the re-run is refused
    for rerun in (alice_studio.rerun_decision, alice_studio.rerun_from_here):
        with pytest.raises(StaleEditError, match="synth01/a view 12 changed since this page loaded it"):
            rerun(alice)
    assert [e.author for e in alice_studio.newer_edits(alice)] == ["bob"]  # her own edit is no newer edit
    alice = alice_studio.open(alice, oracle_run, "1_0", 2)  # the reload: both pending, nothing newer, re-run allowed
    assert [(e.text, e.scope) for e in alice.edits] == [("bob's correction", "correction"), ("alice's probe", "probe")]
    assert alice_studio.newer_edits(alice) == []
    _, _, result = alice_studio.rerun_decision(alice)
    assert len(result["after"]) == 5


def test_the_poll_tick_warns_of_a_teammate_s_edit_logged_through_storage_and_else_sends_nothing(studio, studio_config, oracle_run):
    """Replay's poll (`poll_newer`, each tick of the page's timer): nothing is sent while the log
    holds nothing the page does not show, and the tick keeps the log's key as its mark; a
    teammate's correction of a view the open episode shows, logged through storage while the page
    is open, comes back as the warning (escaped), once; the session's pending edits are left as
    they were; after a reload the warning is taken away; with no episode open the poll stops."""
    import gradio as gr

    from app.studio.replay_panel import poll_newer
    from storage.edits import record_edit

    skip = gr.skip()
    alice = studio.apply_edit(studio.goto(studio.open(Session(), oracle_run, "1_0"), 2), 2, "alice's probe", "probe", "alice")
    pending, key = list(alice.edits), studio.log_key(alice)
    assert poll_newer(studio, alice, "") == [skip, skip, key] and poll_newer(studio, alice, None, None) == [skip, skip, key]
    event = record_edit(studio_config.database, studio_config.dataset, "synth01", "a", 12, "bob's correction",
                        scope="correction", author="bob <b>b</b>")
    assert studio.log_key(alice) != key
    warning, timer, mark = poll_newer(studio, alice, "", key)
    assert "The edit log has 1 edit(s)" in warning and f"edit {event.id} by bob &lt;b&gt;b&lt;/b&gt;" in warning
    assert timer == skip and mark is None and alice.edits == pending  # while a warning shows, every tick checks in full
    assert poll_newer(studio, alice, warning, mark) == [skip, skip, None]  # shown already: not sent again
    alice = studio.open(alice, oracle_run, "1_0", 2)  # the reload: bob's correction is pending, nothing is newer
    assert poll_newer(studio, alice, warning, mark) == ["", skip, studio.log_key(alice)]
    warning, timer, mark = poll_newer(studio, Session(), "", key)
    assert warning == skip and isinstance(timer, gr.Timer) and timer.active is False and mark is None


def test_the_poll_tick_reads_only_the_log_s_key_while_nothing_was_logged_and_stops_on_a_user_error(studio, oracle_run):
    """A tick whose mark is the log's key of the episode's scan makes no full check (of an episode
    the database does not hold it would fail); without the mark the full check's user error stops
    the poll quietly (no error toast every few seconds), the next click saying what is wrong."""
    import gradio as gr

    from app.studio.replay_panel import poll_newer

    gone = Session(run_id=oracle_run, instr_id="424242_0")
    key = studio.log_key(gone)
    assert key == (0, 0) and poll_newer(studio, gone, "", key) == [gr.skip()] * 3
    warning, timer, mark = poll_newer(studio, gone, "", None)
    assert warning == gr.skip() and timer.active is False and mark is None
