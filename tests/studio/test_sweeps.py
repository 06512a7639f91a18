"""The Sweeps tab's callbacks called directly, on a real SQLite file with a run of a tiny real LM.

Expectations come from core and storage independently of the studio: ``sweep_run`` on the run's
stored rollouts with the same LM and rules, ``sweep_reports`` read back from the database.
"""

from __future__ import annotations

from dataclasses import replace

import gradio as gr
import pytest

from app.studio.callbacks import Studio
from app.studio.errors import shown_as_gr_error
from app.studio.sweeps import (SWEEP_COLUMNS, RunningSweeps, SweepControl, Sweeps, SweepStopped, checked_progress,
                               parse_limit)
from core.counterfactual import parse_rules, sweep_run
from core.errors import ConfigError, LangNavError
from core.eval.rollout import MAX_STEPS
from core.policy import ShortestPathPolicy
from storage.blames import run_rollouts, sweep_reports
from storage.provenance import ModelInfo
from storage.runs import record_run
from tests.studio.conftest import HOSTILE

# "view" is in every synthetic caption but the two hallway views of a; "hallway" is in those two
RULES = "hallway -> staircase\n# a comment line\nview -> kitchen\ndrop-details"
COLUMN = {name: i for i, name in enumerate(SWEEP_COLUMNS)}


@pytest.fixture
def sweeps(studio_config):
    return Sweeps(Studio(studio_config))


def _expected(studio_config, tiny_lm, rules_text, rerollout=True, limit=None):
    rollouts = run_rollouts(studio_config.database, studio_config.run_id)[:limit]
    rules = parse_rules(rules_text.splitlines())
    return sweep_run(studio_config.dataset, "val_seen", rollouts, tiny_lm, rules,
                     tiny_lm if rerollout else None).as_dict()


def test_sweep_shown_equals_core_sweep_and_is_stored(sweeps, studio_config, tiny_lm):
    progress: list[tuple[int, int]] = []
    view = sweeps.run(studio_config.run_id, RULES, True, None, on_done=lambda d, t: progress.append((d, t)))
    expected = _expected(studio_config, tiny_lm, RULES)
    assert list(view.rules) == expected["rules"] == ["hallway -> staircase", "view -> kitchen", "drop-details"]
    assert view.slices == expected["slices"] and list(view.episodes) == expected["episodes"]
    total = len(expected["episodes"])
    assert progress == [(i, total) for i in range(1, total + 1)]
    assert expected["slices"]["all"]["decisions"] > 0  # the rules change the prompts: decisions were re-made

    table = view.table()
    assert [row[0] for row in table] == list(expected["slices"])
    for row, summary in zip(table, expected["slices"].values()):
        assert row[COLUMN["flips"]] == summary["flips"] and row[COLUMN["decisions"]] == summary["decisions"]
        assert row[COLUMN["SR before %"]] == round(100 * summary["before"]["sr"], 1)
        assert row[COLUMN["SR after %"]] == round(100 * summary["after"]["sr"], 1)
        assert row[COLUMN["ΔSR pp"]] == round(100 * summary["change"]["sr"], 1)
    bars = view.figure().data[0]
    assert list(bars.x) == pytest.approx([100 * s["change"]["sr"] for s in expected["slices"].values()])
    assert len(bars.y) == len(expected["slices"])

    stored = sweep_reports(studio_config.database, studio_config.run_id)
    assert [s.id for s in stored] == [view.sweep_id]
    assert stored[0].slices == expected["slices"] and list(stored[0].episodes) == expected["episodes"]
    assert sweeps.stored(studio_config.run_id) == [(sweeps.stored(studio_config.run_id)[0][0], view.sweep_id)]
    reopened = sweeps.reopen(view.sweep_id)
    assert reopened.slices == view.slices and reopened.table() == table and reopened.episode_table() == view.episode_table()
    # the studio's model (built in memory here: no folder), precision and settings re-decided it
    assert stored[0].config == {"model": "", "adapter": "", "dtype": "float32", "limit": None, "max_steps": MAX_STEPS,
                                "rerollout": True, "source": "studio"} == reopened.config


def test_a_stored_sweep_says_which_model_re_decided_it_escaped(sweeps, studio_config):
    from app.studio.sweeps import decided_by_html, sweep_label

    config = {"model": f"/models/{HOSTILE}", "adapter": "/a/<b>", "dtype": "bfloat16"}
    html = decided_by_html(config)
    assert html.startswith("<p class='sweep-decided-by'>re-decided by <code>/models/") and "+ adapter <code>/a/&lt;b&gt;</code>" in html
    assert html.endswith(" in bfloat16</p>") and "<b>" not in html and "<script" not in html.lower()
    assert decided_by_html({}) == ""  # a sweep stored before sweeps kept their config
    view = sweeps.run(studio_config.run_id, "drop-details", False, 1)
    stored = next(s for s in sweep_reports(studio_config.database, studio_config.run_id) if s.id == view.sweep_id)
    assert sweep_label(stored).endswith("1 episode(s)")  # float32: no tag
    assert sweep_label(replace(stored, config={"dtype": "bfloat16"})).endswith("1 episode(s) · bfloat16")


def test_sweep_without_rerollout_and_with_a_limit(sweeps, studio_config, tiny_lm):
    view = sweeps.run(studio_config.run_id, "truncate\nhallway -> staircase", False, 1)
    expected = _expected(studio_config, tiny_lm, "truncate\nhallway -> staircase", rerollout=False, limit=1)
    assert view.slices == expected["slices"] and len(view.episodes) == 1 and not view.rerolled
    assert all(row[COLUMN["SR after %"]] == "" for row in view.table())
    assert "no re-rollout" in view.summary_html() and "flip rate" in view.figure().layout.title.text
    first = sweeps.run(studio_config.run_id, "drop-details", True, None)
    assert [choice[1] for choice in sweeps.stored(studio_config.run_id)] == [first.sweep_id, view.sweep_id]


def test_malformed_rule_is_a_gr_error_naming_it_and_nothing_is_stored(sweeps, studio_config):
    run = shown_as_gr_error(sweeps.run)
    # the toast's HTML (a browser shows "rule 2 'hallway ->': ..."; API clients get the text itself)
    with pytest.raises(gr.Error, match=r"rule 2 'hallway -&gt;': nothing after '-&gt;'"):
        run(studio_config.run_id, "drop-details\nhallway ->", True, None)
    with pytest.raises(gr.Error, match="at least one rule"):
        run(studio_config.run_id, "  \n# only a comment", True, None)
    with pytest.raises(gr.Error, match="episode limit"):
        run(studio_config.run_id, "drop-details", True, -2)
    with pytest.raises(gr.Error, match="unknown run 999"):
        run(999, "drop-details", True, None)
    with pytest.raises(gr.Error, match="unknown sweep 42"):
        shown_as_gr_error(sweeps.reopen)(42)
    assert sweep_reports(studio_config.database) == []


def test_runs_and_studios_without_a_model_are_user_errors(sweeps, studio_config, studio_world):
    dataset = studio_world.dataset()
    baseline = ShortestPathPolicy(dataset)
    from core.eval import run_rollouts as evaluate

    rollouts = evaluate(dataset, dataset.instructions("val_seen"), baseline)
    baseline_run = record_run(studio_config.database, dataset, ModelInfo("shortest"), "val_seen", "greedy", rollouts)
    with pytest.raises(LangNavError, match="'shortest' baseline, not a model"):
        sweeps.run(baseline_run, "drop-details", True, None)
    config = type(studio_config)(dataset=dataset, database=studio_config.database, policy_factory=lambda: baseline)
    without_lm = Sweeps(Studio(config))
    with pytest.raises(gr.Error, match="gives no scores.*--model DIR"):
        shown_as_gr_error(without_lm.run)(studio_config.run_id, "drop-details", True, None)
    assert sweep_reports(studio_config.database) == []


def test_rule_text_is_escaped_in_the_summary(sweeps, studio_config):
    view = sweeps.run(studio_config.run_id, f"view -> {HOSTILE}", False, 1)
    html = view.summary_html()
    assert HOSTILE not in html and "&lt;img src=x onerror=alert(1)&gt;" in html


def test_the_tab_opens_on_the_run_browse_opens_on_not_the_newest(studio_config, oracle_run):
    """A loop stores newer runs (its arms) than the one the studio was launched on: the Sweeps tab
    shows the launch run, as Browse does, and falls back to it on a page load whose run is gone."""
    from app.studio.sweeps import build_sweeps_tab

    studio = Studio(replace(studio_config, launch_run=studio_config.run_id))
    assert studio.runs()[0][1] == oracle_run != studio_config.run_id  # the newest is another run
    with gr.Blocks():
        c = build_sweeps_tab(studio, "model")
    assert c["run"].value == studio_config.run_id
    handlers = c["refresh_on"].__self__
    assert handlers.do_refresh(424242)[0]["value"] == studio_config.run_id


def test_parse_limit():
    assert parse_limit(None) is None and parse_limit("") is None and parse_limit(3.0) == 3
    for bad in (-1, 2.5, "many"):
        with pytest.raises(ConfigError, match="episode limit"):
            parse_limit(bad)


def test_a_note_says_when_the_studio_model_is_not_the_runs(sweeps, studio_config, tiny_lm, tmp_path, monkeypatch):
    monkeypatch.setattr(tiny_lm, "model_dir", "tiny-lm")  # the path the fixture's run records
    assert sweeps.run(studio_config.run_id, "drop-details", False, 1).note == ""
    monkeypatch.setattr(tiny_lm, "model_dir", str(tmp_path / "other-model"))
    view = sweeps.run(studio_config.run_id, "drop-details", False, 1)
    assert "was made by tiny-lm" in view.note and "other-model" in view.note and "other-model" in view.summary_html()


def test_a_rule_that_matches_nothing_changes_nothing_whatever_the_studio_decodes(studio_config, tiny_lm):
    """The run (decoded by score) is swept by its own reading though the studio decodes greedily."""
    greedy_studio = Sweeps(Studio(replace(studio_config, policy_factory=lambda: tiny_lm.with_decode("greedy"))))
    view = greedy_studio.run(studio_config.run_id, "zzzz -> yyyy", True, None)
    whole = view.slices["all"]
    assert whole["flips"] == 0 and whole["after"] == whole["before"]
    stored = {r.instr_id: r.path for r in run_rollouts(studio_config.database, studio_config.run_id)}
    assert {e["instr_id"]: e["path_after"] for e in view.episodes} == stored
    assert all(e["metrics_after"] == e["metrics_before"] for e in view.episodes)


def test_a_stopped_sweep_ends_after_the_episode_in_hand_and_stores_nothing(sweeps, studio_config):
    control, seen = SweepControl(), []

    def report(done, total):
        seen.append(done)
        control.stop_requested = True  # as the stop button does, while the sweep runs

    with pytest.raises(SweepStopped, match=r"stopped after 2 of \d+ episode\(s\); nothing was stored"):
        sweeps.run(studio_config.run_id, "drop-details", True, None, on_done=checked_progress(control, report))
    assert seen == [1] and sweep_reports(studio_config.database, studio_config.run_id) == []
    control.stop_requested = False  # a new sweep starts with the switch reset (the tab's start button does)
    assert sweeps.run(studio_config.run_id, "drop-details", False, 1, on_done=checked_progress(control)).sweep_id


def test_running_sweeps_keep_one_switch_per_session():
    running = RunningSweeps()
    assert running.stop("a") is False  # nothing running: nothing to stop
    first = running.start("a")
    other = running.start("b")
    assert running.stop("a") is True and first.stop_requested and not other.stop_requested
    newer = running.start("a")  # the session starts another sweep: a fresh switch
    assert not newer.stop_requested
    running.finish("a", first)  # the old sweep ending does not forget the newer one
    assert running.stop("a") is True and newer.stop_requested
    running.finish("a", newer)
    running.finish("b", other)
    assert running.running() == 0 and running.stop("a") is False
