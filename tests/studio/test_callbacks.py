"""Studio callbacks called directly, on a real SQLite file with a run of a tiny real LM.

Expectations are computed independently of the studio: failures from the stored rollouts'
metrics, edited prompts rebuilt with a `CaptionOverlay` and the templater, decisions by calling
the LM on them, edit events read back from storage.
"""

from __future__ import annotations

from dataclasses import replace
import html

import gradio as gr
import pytest

from app.studio.callbacks import Studio
from app.studio.tables import BROWSE_COLUMNS
from app.studio.errors import shown_as_gr_error
from app.studio.layout import SLICE_COLUMNS
from app.studio.session import EditError, Session
from core.errors import UnknownIdError
from core.eval.browse import slice_sr_interval
from core.eval.metrics import score_path
from storage.counterfactuals import decision_counterfactuals
from storage.browse import run_episodes
from storage.runs import episode_steps
from tests.conftest import SyntheticWorld
from tests.studio.conftest import HOSTILE, OraclePolicy, first_prompt, record_lm_run

RUN_COLUMNS = {name: i for i, name in enumerate(BROWSE_COLUMNS)}


def test_browse_filters_failures_and_search(studio, studio_config, studio_world):
    dataset = studio_world.dataset()
    run_id = studio_config.run_id
    table, summary, scans = studio.browse(run_id, "failure", "", "", False, "instr_id", False)
    stored = {row[0]: row for row in studio.browse(run_id, "all", "", "", False, "instr_id", False)[0]}
    expected_failures = []
    for instr_id in stored:
        rollout = studio._stored(run_id, instr_id).rollout  # noqa: SLF001 (read back what storage holds)
        episode, _ = dataset.episode("val_seen", instr_id)
        if score_path(dataset.graph(episode.scan), rollout.path, episode.path).sr == 0:
            expected_failures.append(instr_id)
    assert [row[0] for row in table] == sorted(expected_failures, key=lambda i: tuple(map(int, i.split("_"))))
    assert all(row[1] == "failure" for row in table)
    assert f"<b>{len(expected_failures)}</b> of {len(stored)}" in summary and scans == ["synth01"]
    everything = studio.browse(run_id, "all", "", "", False, "instr_id", False)[1]
    low, high = slice_sr_interval(studio.episode_rows(run_id))
    assert f"(95 % CI {100 * low:.1f}–{100 * high:.1f})" in everything
    found, _, _ = studio.browse(run_id, "all", "stairs", "", False, "instr_id", False)
    assert [row[0] for row in found] == ["1_0"]


def test_the_search_finds_a_caption_an_episodes_stored_decisions_offered(studio_config, tmp_path):
    """Browse's text search also reads the captions the run's stored decisions offered (as the run
    read them): a word only such a caption holds lists exactly the episodes offered it, each
    instruction cell naming the caption; its bidirectional control is found raw or as the
    ``⟨U+202E⟩`` mark; a word in no caption and no instruction lists nothing."""
    from sqlalchemy import select

    from app.studio import StudioConfig
    from storage.schema import EpisodeResultRow, StepDecisionRow

    world = SyntheticWorld(tmp_path / "captioned" / "r2r").write()
    captions = world.load(world.captions_file)
    caption = "a spiral staircase by the \u202eroolf\u202c window"
    captions["e"]["12"]["global_cap"] = caption  # offered at e (a is straight ahead)
    world.save(world.captions_file, captions)
    dataset = world.dataset()
    db = studio_config.database
    run_id = record_lm_run(db, dataset, OraclePolicy(dataset))
    studio = Studio(StudioConfig(dataset=dataset, database=db, policy_factory=studio_config.policy_factory,
                                 export_dir=tmp_path / "exports"))
    with db.read() as session:
        stored = session.execute(select(EpisodeResultRow.instr_id, StepDecisionRow.candidates)
                                 .join(StepDecisionRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
                                 .where(EpisodeResultRow.run_id == run_id)).all()
    offered = sorted({instr_id for instr_id, candidates in stored if any(c["caption"] == caption for c in candidates)},
                     key=lambda i: tuple(map(int, i.split("_"))))
    assert offered, "the edited caption is offered by some stored decision"
    rows = {r.instr_id: r for r in studio.episode_rows(run_id)}
    assert not any("staircase" in r.instruction.lower() for r in rows.values())  # found by the caption only
    for typed in ("Staircase", "\u202eroolf", "⟨U+202E⟩roolf⟨U+202C⟩ window"):
        table, _, _ = studio.browse(run_id, "all", typed, "", False, "instr_id", False)
        assert [row[0] for row in table] == offered, typed
        for row in table:
            assert row[RUN_COLUMNS["instruction"]] == f'caption: "a spiral staircase by the ⟨U+202E⟩roolf⟨U+202C⟩ window" — {rows[row[0]].instruction}'
    assert studio.browse(run_id, "all", "trampoline", "", False, "instr_id", False)[0] == []
    by_instruction, _, _ = studio.browse(run_id, "all", "stairs", "", False, "instr_id", False)
    assert [row[0] for row in by_instruction] == ["1_0"] and by_instruction[0][RUN_COLUMNS["instruction"]] == rows["1_0"].instruction


def test_open_unknown_episode_is_a_user_error(studio, studio_config):
    with pytest.raises(UnknownIdError, match="9_9"):
        studio.open(Session(), studio_config.run_id, "9_9")
    count = len(studio._stored(studio_config.run_id, "1_0").rollout.steps)  # noqa: SLF001
    with pytest.raises(UnknownIdError, match=f"steps 1..{count}, not {count + 1}"):
        studio.open(Session(), studio_config.run_id, "1_0", count + 1)
    wrapped = shown_as_gr_error(studio.open)
    with pytest.raises(gr.Error, match="unknown run 999") as shown:
        wrapped(Session(), 999, "1_0")
    assert shown.value.print_exception is False  # the person's message, not a traceback on the console


def test_screen_marks_choices_and_escapes_captions(studio, studio_config):
    session = studio.open(Session(), studio_config.run_id, "1_0")
    screen = studio.screen(session)
    stored = studio._stored(studio_config.run_id, "1_0").rollout.steps[0]  # noqa: SLF001
    assert HOSTILE not in screen.cards_html and "&lt;img src=x onerror=alert(1)&gt;" in screen.cards_html
    assert screen.candidate_labels[0][1] == 0 and HOSTILE in screen.candidate_labels[0][0]  # dropdowns show text
    teacher_card = f'data-candidate="{stored.teacher_choice}"' if stored.teacher_choice is not None else 'data-candidate="stop"'
    assert "ln-teacher" in screen.cards_html.split(teacher_card)[0].rsplit("<div", 1)[-1]
    probabilities = list(screen.probabilities.data[0].x)
    assert probabilities == pytest.approx([s["probability"] for s in stored.details["scores"]])
    assert sum(probabilities) == pytest.approx(1.0)
    labels = list(screen.probabilities.data[0].y)
    assert all("<img" not in label for label in labels) and labels[-1] == "Stop"
    assert {trace.name for trace in screen.map.data} >= {"reference", "predicted", "start", "goal", "current"}


def test_the_probability_chart_stays_the_recorded_decision_s_and_marks_the_options_edited_since(studio, studio_config):
    """With a pending edit the cards show the edited caption, and the chart (the recorded
    decision's bars) kept the recorded labels unmarked, as if it were the edited panorama's: its
    title and the edited option's label now say so; applying and undoing refresh it."""
    from app.studio.replay_panel import EditHandlers

    handlers = EditHandlers(studio, studio_config, screen=None)
    session = studio.open(Session(), studio_config.run_id, "1_0")
    recorded = studio.screen(session).probabilities
    labels = list(recorded.data[0].y)
    assert recorded.layout.title.text == "Step 1: scored probabilities"
    outputs = handlers.do_apply(session, 0, "a staircase going up", "probe", None)
    session, chart = outputs[0], outputs[5]
    assert "a staircase going up" in outputs[1]  # the card shows the edit
    assert list(chart.data[0].x) == list(recorded.data[0].x)  # the bars are still the recorded decision's
    assert list(chart.data[0].y) == [labels[0] + " (as recorded; edited since)", *labels[1:]]  # its recorded caption, marked
    assert chart.layout.title.text == "Step 1: recorded probabilities, before the pending edits"
    assert studio.screen(session, figures=False).probabilities.to_dict() == chart.to_dict()
    chart = handlers.do_undo(session, None)[5]
    assert list(chart.data[0].y) == labels and chart.layout.title.text == "Step 1: scored probabilities"


def test_the_identical_caption_tag_follows_the_pending_edits(studio, studio_config, studio_world):
    """At ``a`` views 14 and 18 share "a hallway with a door": an edit that makes one unique
    takes the tag off both cards; an edit that copies another caption puts it on."""
    db, dataset = studio_config.database, studio_world.dataset()
    session = studio.goto(studio.open(Session(), record_lm_run(db, dataset, OraclePolicy(dataset)), "1_0"), 2)
    context, _ = studio._context(session)  # noqa: SLF001
    views = [c.candidate.view for c in context.panorama.candidates]

    def tagged(session):
        cards = studio.screen(session).cards_html.split('data-candidate="')[1:len(views) + 1]
        return {views[i] for i, card in enumerate(cards) if "identical caption" in card}

    assert tagged(session) == {14, 18}
    unique = studio.apply_edit(session, views.index(14), "a hallway with a red door", "probe", "tester")
    assert tagged(unique) == set()
    copied = studio.apply_edit(unique, views.index(14), context.panorama.candidates[views.index(12)].answer, "probe", "tester")
    assert tagged(copied) == {12, 14}


def test_empty_caption_and_missing_candidate_are_user_errors(studio, studio_config):
    session = studio.open(Session(), studio_config.run_id, "1_0")
    with pytest.raises(EditError, match="empty"):
        studio.apply_edit(session, 0, "   ", "probe", "tester")
    with pytest.raises(EditError, match="choose the candidate"):
        studio.apply_edit(session, None, "a kitchen", "probe", "tester")
    with pytest.raises(gr.Error, match="no episode is open"):
        shown_as_gr_error(studio.rerun_decision)(Session())
    with pytest.raises(EditError, match="no pending edits"):
        studio.rerun_decision(session)


def test_an_edit_holding_a_special_token_of_the_loaded_model_is_refused_naming_it(studio, studio_config):
    """The studio's model reads ``<pad>`` in a caption as its padding token and never writes it
    in an answer (decoding skips special tokens): such an edit is refused, naming the token; a
    text only another tokenizer holds as special (``<unk>``, which this one lacks) is not."""
    from storage.edits import check_caption

    session = studio.open(Session(), studio_config.run_id, "1_0")
    for token in ("<pad>", "<s>"):
        with pytest.raises(EditError, match=f"holds '{token}', the text of a special token of the model's tokenizer"):
            studio.apply_edit(session, 0, f"a {token} chair", "probe", "tester")
    assert not session.edits
    session = studio.apply_edit(session, 0, "a <unk> chair", "probe", "tester")
    assert session.edits[-1].text == "a <unk> chair"
    assert check_caption("a <pad> chair") == "a <pad> chair"  # no model loaded: nothing to refuse it by


def test_rerun_decision_equals_the_lm_on_the_edited_prompt(studio, studio_config, studio_world, tiny_lm):
    dataset = studio_world.dataset()
    session = studio.open(Session(), studio_config.run_id, "1_0")
    session = studio.apply_edit(session, 0, "a staircase going up", "probe", "tester")
    badge, figure, result = studio.rerun_decision(session)
    key = session.edits[0].key
    prompt, panorama = first_prompt(dataset, "1_0", {key: "a staircase going up"})
    direct = tiny_lm.decide(prompt, panorama)
    assert result["after"] == pytest.approx([s.probability for s in direct.scores])
    original_prompt, original_panorama = first_prompt(dataset, "1_0", {})
    before = tiny_lm.decide(original_prompt, original_panorama)
    assert result["before"] == pytest.approx([s.probability for s in before.scores])
    assert result["flipped"] == (direct.choice != before.choice)
    assert ("FLIPPED" in badge) == result["flipped"] and ("unchanged" in badge) != result["flipped"]
    assert [trace.name for trace in figure.data] == ["before", "after"]
    assert figure.data[1].y[0] == "#0 a staircase going up (edited)"  # labelled with what the re-run read, marked edited
    assert not any(label.endswith("(edited)") for label in figure.data[1].y[1:])  # the options the edit left alone
    if direct.choice == 0:
        assert "after: <b>#0 a staircase going up</b>" in badge
    assert 'data-testid="rerun-greedy">after the edit, greedy text:' in badge  # the text that decides a greedy run
    assert html.escape(direct.greedy_text.strip() or "(empty)") in badge.replace("<i>(empty)</i>", "(empty)")
    decision_id = studio._stored(studio_config.run_id, "1_0").decision_id(1)  # noqa: SLF001
    stored = decision_counterfactuals(studio_config.database, decision_id)
    assert len(stored) == 1 and stored[0].edit_ids == (session.edits[0].event_id,)
    assert stored[0].probabilities == pytest.approx(result["after"])


def test_rerun_from_here_stores_the_new_trajectory(studio, studio_config, studio_world, tiny_lm):
    db, dataset = studio_config.database, studio_world.dataset()
    oracle_run = record_lm_run(db, dataset, OraclePolicy(dataset))
    session = studio.open(Session(), oracle_run, "1_0", 2)
    session = studio.apply_edit(session, 0, "the top of the stairs", "correction", "tester")
    session, table, figure = studio.rerun_from_here(session)
    assert session.rerollout_path[:2] == ["e", "a"]  # step 1 replayed, then the LM decides from a
    assert "original" in table and "re-run from step 2" in table
    assert "re-rollout" in {trace.name for trace in figure.data}
    decision_id = studio._stored(oracle_run, "1_0").decision_id(2)  # noqa: SLF001
    stored = decision_counterfactuals(db, decision_id)[-1]
    assert [entry[0] for entry in stored.trajectory] == session.rerollout_path
    assert "re-rollout" in {trace.name for trace in studio.screen(session).map.data}


def test_rerun_from_here_applies_its_steps_probes_and_not_other_steps(studio, studio_config, studio_world, tiny_lm):
    """A probe is its own step's: re-run from step 2 leaves out step 1's probe (and says so, and
    does not log it as applied); step 2's probe and a correction decide step 2 as the re-run does."""
    db, dataset = studio_config.database, studio_world.dataset()
    oracle_run = record_lm_run(db, dataset, OraclePolicy(dataset))
    session = studio.apply_edit(studio.open(Session(), oracle_run, "1_0", 1), 0, "a probe of step one", "probe", "tester")
    session = studio.goto(session, 2)
    context, _ = studio._context(session)  # noqa: SLF001
    other = next(i for i in range(len(context.panorama.candidates)) if context.view_key(i) != context.view_key(0))
    session = studio.apply_edit(session, 0, "a probe of step two", "probe", "tester")
    session = studio.apply_edit(session, other, "the top of the stairs", "correction", "tester")
    rerun = studio.rerun_decision(session)[2]
    session, table, _ = studio.rerun_from_here(session)
    assert "Probes of other steps are not applied" in table
    decision_id = studio._stored(oracle_run, "1_0").decision_id(2)  # noqa: SLF001
    stored = decision_counterfactuals(db, decision_id)
    step_one_probe = session.edits[0].event_id
    assert all(step_one_probe not in result.edit_ids and len(result.edit_ids) == 2 for result in stored)
    assert stored[-1].choice == stored[0].choice == rerun["choice_after"]

def test_step_navigation_and_explain(studio, studio_config, studio_world):
    db, dataset = studio_config.database, studio_world.dataset()
    oracle_run = record_lm_run(db, dataset, OraclePolicy(dataset))
    session = studio.open(Session(), oracle_run, "1_0")
    assert studio.screen(session).steps == 4  # e -> a -> c -> d, then stop
    assert studio.goto(session, 99).step == 4 and studio.goto(session, 0).step == 1
    session = studio.goto(session, 2)
    deltas = studio.explain(session)
    context, _ = studio._context(session)  # noqa: SLF001
    assert set(deltas) == set(range(len(context.panorama.candidates)))
    assert "Δlog p" in studio.screen(session, deltas).cards_html


def test_token_attributions_cover_the_step_text(studio, studio_config):
    session = studio.open(Session(), studio_config.run_id, "1_0")
    pieces = studio.attributions(session)
    context, _ = studio._context(session)  # noqa: SLF001
    cut = pieces.index(("\n…\n", None))
    told, step = pieces[1:cut], pieces[cut + 1:]
    assert pieces[0] == ("Instruction: ", None)
    assert "".join(t for t, _ in told).strip() == context.observation.instruction.strip()  # the instruction, token by token
    assert step and context.prompt.endswith("".join(t for t, _ in step).lstrip())  # the step section, token by token
    assert max(abs(score) for _, score in told + step) == pytest.approx(1.0)


def test_explanations_explain_the_step_as_its_cards_show_it_with_pending_edits(studio, studio_config, studio_world, tiny_lm):
    """Occlusion and token attributions read the pending edits, as the cards and a re-run do
    (they explained the captions before the edit, unsaid)."""
    from core.counterfactual.attribution import token_attributions

    session = studio.open(Session(), studio_config.run_id, "1_0")
    session = studio.apply_edit(session, 0, "a staircase going up to the landing", "probe", "tester")
    pieces = studio.attributions(session)
    assert pieces[:2] == [("With your 1 pending edit(s). ", None), ("Instruction: ", None)]
    step = "".join(text for text, _ in pieces[pieces.index(("\n…\n", None)) + 1:])
    assert "a staircase going up to the landing" in step
    prompt, panorama = first_prompt(studio_world.dataset(), "1_0", {session.edits[0].key: "a staircase going up to the landing"})
    assert prompt.endswith(step.lstrip())  # the edited prompt, token by token
    context, _ = studio._context(session)  # noqa: SLF001
    unedited = token_attributions(tiny_lm, context)
    assert "a staircase going up" not in "".join(text for text, _ in unedited.pieces)
    deltas = studio.explain(session)
    assert set(deltas) == set(range(len(panorama.candidates)))
    from core.counterfactual.occlusion import occlusion
    from core.counterfactual.redecision import edited_context

    expected = occlusion(tiny_lm, edited_context(context, session.corrections(), "episode", session.probes()))
    assert deltas == {i: inf.delta_logp for inf in expected.influences for i in inf.candidates}
    assert deltas != {i: inf.delta_logp for inf in occlusion(tiny_lm, context).influences for i in inf.candidates}


def test_browse_shows_and_sorts_by_each_episodes_smallest_margin_and_unmatched_answers(studio, studio_config):
    steps = {e.instr_id: episode_steps(studio_config.database, studio_config.run_id, e.instr_id)
             for e in run_episodes(studio_config.database, studio_config.run_id)}
    margins = {i: min(s["details"]["margin"] for s in ss) for i, ss in steps.items()}
    unmatched = {i: sum(s["details"]["greedy_kind"] == "unmatched" for s in ss) for i, ss in steps.items()}
    table, _, _ = studio.browse(studio_config.run_id, "all", "", "", False, "min_margin", False)
    # least certain first (the sort itself, on varied margins: tests/eval/test_browse.py)
    assert [row[RUN_COLUMNS["instr_id"]] for row in table] == sorted(margins, key=margins.get)
    for row in table:
        assert row[RUN_COLUMNS["min margin"]] == round(margins[row[0]], 3) and row[RUN_COLUMNS["unmatched"]] == unmatched[row[0]]
    by_unmatched, _, _ = studio.browse(studio_config.run_id, "all", "", "", False, "unmatched", True)
    assert [row[RUN_COLUMNS["unmatched"]] for row in by_unmatched] == sorted(unmatched.values(), reverse=True)


def test_browse_keeps_a_slice_s_sr_interval_for_another_sort_and_shows_the_same_figures(studio, studio_config):
    """The SR interval (a 9,999-resample bootstrap) is computed once per slice: a sort change or a
    re-render of the same rows shows the kept one, which equals a fresh `slice_sr_interval`."""
    run_id = studio_config.run_id
    summaries = {studio.browse(run_id, "all", "", "", False, sort, descending)[1]
                 for sort in ("instr_id", "ne", "success") for descending in (False, True)}
    low, high = slice_sr_interval(studio.episode_rows(run_id))
    assert len(summaries) == 1 and f"(95 % CI {100 * low:.1f}–{100 * high:.1f})" in summaries.pop()
    assert studio._sr_interval.cache_info().misses == 1  # noqa: SLF001 (computed once for the six sorts)


def test_saved_slices_report_metrics_on_the_run(studio, studio_config):
    rows = studio.episode_rows(studio_config.run_id)
    slices = [{"name": "failures", "filter": {"outcome": "failure", "text": "", "scan": "", "edited_only": False}},
              {"name": "stairs", "filter": {"outcome": "all", "text": "stairs", "scan": "", "edited_only": False}}]
    table = studio.slice_table(studio_config.run_id, slices)
    failures = [r for r in rows if not r.success]
    assert table[0][:3] == ["failures", "failure", len(failures)] and table[0][3] == 0.0
    assert table[0][4] == "0.0–0.0" and len(table[0]) == len(SLICE_COLUMNS)  # every failure fails on any draw
    assert table[1][0] == "stairs" and table[1][2] == 1 and "text~'stairs'" in table[1][1]
    assert table[1][4] == ""  # one episode, one path: no interval
    stairs = [r for r in rows if "stairs" in r.instruction.lower()]
    assert table[1][5] == round(100 * stairs[0].spl, 1)  # SPL in percent, as SR


def test_blame_of_a_failure_and_applying_its_fix(studio, studio_config):
    failed = [r for r in studio.episode_rows(studio_config.run_id) if not r.success][0]
    session = studio.open(Session(), studio_config.run_id, failed.instr_id)
    blame = studio.blame(session)
    assert blame["stored"] is False and blame["instr_id"] == failed.instr_id
    assert blame["step"] == failed.first_wrong_step
    stored = studio._stored(studio_config.run_id, failed.instr_id).rollout.steps[blame["step"] - 1]  # noqa: SLF001
    assert (blame["choice"], blame["teacher_choice"]) == (stored.choice, stored.teacher_choice)
    if blame["best_edit"] is None:
        with pytest.raises(EditError, match="blame found no fixing edit at step"):
            studio.apply_blame_fix(session, blame, "tester")
        return
    session = studio.apply_blame_fix(session, blame, "tester")
    expected = {(o["scan"], o["viewpoint"], o["view"]): o["text"] for o in blame["best_edit"]["overrides"]}
    assert session.step == blame["step"] and session.overrides() == expected
    _, _, result = studio.rerun_decision(session)
    assert result["choice_after"] == blame["teacher_choice"]  # the fix makes the teacher's choice win


def test_blame_of_a_success_is_a_user_error(studio, studio_config, studio_world):
    oracle_run = record_lm_run(studio_config.database, studio_world.dataset(), OraclePolicy(studio_world.dataset()))
    session = studio.open(Session(), oracle_run, "1_0")
    with pytest.raises(gr.Error, match="nothing to blame"):
        shown_as_gr_error(studio.blame)(session)


@pytest.mark.parametrize("studio_decode", ["greedy", "score"])
def test_rerun_without_edits_gives_back_the_run_whatever_the_studio_decodes(studio_config, studio_world, tiny_lm,
                                                                             studio_decode):
    """A run is re-decided and re-rolled by its own reading (greedy or score), not the studio's
    ``--decode``: with nothing edited, every episode re-rolled from step 1 retraces its stored path."""
    dataset, db = studio_world.dataset(), studio_config.database
    runs = {"score": studio_config.run_id, "greedy": record_lm_run(db, dataset, tiny_lm.with_decode("greedy"))}
    studio = Studio(replace(studio_config, policy_factory=lambda: tiny_lm.with_decode(studio_decode)))
    for decode, run_id in runs.items():
        stored_paths = {e.instr_id: studio._stored(run_id, e.instr_id).rollout.path for e in run_episodes(db, run_id)}  # noqa: SLF001
        for instr_id, path in stored_paths.items():
            session, _, _ = studio.rerun_from_here(studio.open(Session(), run_id, instr_id, 1))
            assert session.rerollout_path == path, (decode, instr_id)
    greedy_paths = [studio._stored(runs["greedy"], i).rollout.path for i in stored_paths]  # noqa: SLF001
    score_paths = [studio._stored(runs["score"], i).rollout.path for i in stored_paths]  # noqa: SLF001
    assert greedy_paths != score_paths  # the two readings differ here, so a mixed-up mode would show


def test_lm_policy_with_decode_shares_the_model_and_engine(tiny_lm):
    greedy = tiny_lm.with_decode("greedy")
    assert greedy.decode == "greedy" and tiny_lm.decode == "score" and tiny_lm.with_decode("score") is tiny_lm
    assert greedy.model is tiny_lm.model and greedy.engine is tiny_lm.engine


def test_runs_of_another_dataset_are_not_listed_and_say_where_they_belong(studio, studio_config, tmp_path):
    other = SyntheticWorld(tmp_path / "other" / "r2r").write()
    captions = other.load(other.captions_file)
    captions["e"]["12"]["global_cap"] = "another world's caption"
    other.save(other.captions_file, captions)
    foreign = record_lm_run(studio_config.database, other.dataset(), OraclePolicy(other.dataset()))
    assert foreign not in [run_id for _, run_id in studio.runs()] and studio_config.run_id in [r for _, r in studio.runs()]
    for call in (lambda: studio.open(Session(), foreign, "1_0"), lambda: studio.episode_rows(foreign),
                 lambda: studio.check_run(foreign)):
        with pytest.raises(UnknownIdError, match=f"run {foreign} was made on another dataset .*--data {other.root}"):
            call()


def test_browse_marks_episodes_offering_a_view_corrected_elsewhere(studio, studio_config):
    db, run_id = studio_config.database, studio_config.run_id
    session = studio.open(Session(), run_id, "1_0")
    context, _ = studio._context(session)  # noqa: SLF001
    scan, viewpoint, view = context.view_key(0)
    studio.apply_edit(session, 0, "a wooden staircase", "correction", "tester")
    offering = {e.instr_id for e in run_episodes(db, run_id)
                if any(s["viewpoint"] == viewpoint and any(c["view"] == view for c in s["candidates"])
                       for s in episode_steps(db, run_id, e.instr_id))}
    assert {"1_0", "1_1"} <= offering  # the same path: its first step offers the same views
    cells = {row[0]: row[RUN_COLUMNS["edits"]] for row in studio.browse(run_id, "all", "", "", False, "instr_id", False)[0]}
    assert cells == {i: "yes" if i == "1_0" else "view" if i in offering else "" for i in cells}
    only = studio.browse(run_id, "all", "", "", True, "instr_id", False)[0]
    assert {row[0] for row in only} == offering
    studio.undo(session, "tester")  # the correction no longer in effect: 1_0 says its edit was undone, the rest nothing
    cells = {row[0]: row[RUN_COLUMNS["edits"]] for row in studio.browse(run_id, "all", "", "", False, "instr_id", False)[0]}
    assert {i for i, cell in cells.items() if cell} == {"1_0"} and cells["1_0"] == "undone"
    assert studio.browse(run_id, "all", "", "", True, "instr_id", False)[0] == []  # "has edits only": none in effect
    studio.apply_edit(studio.open(Session(), run_id, "1_1"), 0, "a stone staircase", "correction", "tester")
    cells = {row[0]: row[RUN_COLUMNS["edits"]] for row in studio.browse(run_id, "all", "", "", False, "instr_id", False)[0]}
    assert cells["1_1"] == "yes" and cells["1_0"] == "view"  # the view's correction in effect was made on 1_1


def test_browse_rows_kept_between_filters_follow_edits_made_elsewhere(studio, studio_config):
    """The rows Browse keeps between filter changes are read again once the log grows, also when
    another page (another studio on the database) made the edit or undid it."""
    run_id = studio_config.run_id
    before = {row[0]: row[RUN_COLUMNS["edits"]] for row in studio.browse(run_id, "all", "", "", False, "instr_id", False)[0]}
    assert before["1_0"] == ""
    other = Studio(studio_config)
    session = other.apply_edit(other.open(Session(), run_id, "1_0"), 0, "a marble staircase", "probe", "someone else")
    assert studio.browse(run_id, "all", "", "", True, "ne", True)[0][0][0] == "1_0"  # another sort: the edit shows
    other.undo(session, "someone else")
    cells = {row[0]: row[RUN_COLUMNS["edits"]] for row in studio.browse(run_id, "all", "", "", False, "instr_id", False)[0]}
    assert cells["1_0"] == "undone" and studio.episode_rows(run_id) is not studio.episode_rows(run_id)  # a fresh list each call


def test_rows_rebuilt_after_edits_are_what_a_fresh_studio_builds(studio, studio_config):
    """The rows rebuilt after an edit from the kept fold of the edit log (`storage.chains.ChainLog`:
    only the events since the last rebuild read) equal a fresh studio's, whose fold reads the
    whole log: after a correction, a probe, an undo and an edit made by another page."""
    run_id = studio_config.run_id
    studio.episode_rows(run_id)  # the fold made once, before any edit
    session = studio.open(Session(), run_id, "1_0")
    other = Studio(studio_config)
    changes = [lambda s: studio.apply_edit(s, 0, "a wooden staircase", "correction", "tester"),
               lambda s: studio.apply_edit(s, 0, "a marble hall", "probe", "tester"),
               lambda s: studio.undo(s, "tester"),
               lambda s: (other.apply_edit(other.open(Session(), run_id, "1_1"), 0, "a stone staircase", "correction",
                                           "someone else"), s)[1]]
    for change in changes:
        session = change(session)
        assert studio.episode_rows(run_id) == Studio(studio_config).episode_rows(run_id)
    cells = {row[0]: row[RUN_COLUMNS["edits"]] for row in studio.browse(run_id, "all", "", "", False, "instr_id", False)[0]}
    assert cells["1_1"] == "yes" and cells["1_0"] in ("yes", "view")


def test_replay_re_runs_say_when_the_studio_model_is_not_the_runs(studio, studio_config, tiny_lm, tmp_path, monkeypatch):
    monkeypatch.setattr(tiny_lm, "model_dir", "tiny-lm")  # the path the fixture's run records
    session = studio.apply_edit(studio.open(Session(), studio_config.run_id, "1_0"), 0, "a kitchen", "probe", "tester")
    assert "was made by" not in studio.rerun_decision(session)[0]
    monkeypatch.setattr(tiny_lm, "model_dir", str(tmp_path / "other-model"))
    badge = studio.rerun_decision(session)[0]
    _, table, _ = studio.rerun_from_here(session)
    for shown in (badge, table):
        assert "run 1 was made by tiny-lm" in shown.replace(f"run {studio_config.run_id} ", "run 1 ")
        assert "other-model" in shown and "--model tiny-lm" in shown


def test_a_fresh_page_shows_the_launch_run_while_the_database_has_it(studio_config, oracle_run):
    assert Studio(studio_config).default_run() == oracle_run  # no launch run: the newest
    launched = Studio(replace(studio_config, launch_run=studio_config.run_id))
    assert launched.default_run() == studio_config.run_id  # e.g. after a loop stored newer runs
    assert Studio(replace(studio_config, launch_run=424242)).default_run() == oracle_run


def test_cards_of_a_run_with_object_details_show_the_details_it_read(studio, studio_config, studio_world):
    from core.eval import run_rollouts, score_rollouts
    from core.prompting import PromptOptions
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    db, dataset = studio_config.database, studio_world.dataset()
    options = PromptOptions(object_details=True)
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen")[:1], OraclePolicy(dataset), options=options)
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    with_details = record_run(db, dataset, ModelInfo("oracle"), "val_seen", "oracle", rollouts, metrics, options=options)
    cards = studio.screen(studio.goto(studio.open(Session(), with_details, "1_0"), 2)).cards_html  # at a: view 12 has objects
    assert cards.count('data-testid="details"') == len(studio._context(studio.goto(studio.open(Session(), with_details, "1_0"), 2))[0]
                                                        .panorama.candidates)  # noqa: SLF001
    assert "a wooden table" in cards and "a small cup" not in cards  # the prompt's rule: small and unconfident dropped
    plain = studio.screen(studio.goto(studio.open(Session(), record_lm_run(db, dataset, OraclePolicy(dataset)), "1_0"), 2))
    assert 'data-testid="details"' not in plain.cards_html and "no picture: the model reads the caption" in plain.cards_html
