"""The Compare tab's callback on a real SQLite file: the tiny LM's run (A) against the oracle (B).

Expectations come from what was stored, read back through `storage.browse.run_episodes`, and
from the oracle's definition (it succeeds everywhere), not
from the comparison code under test.
"""

from __future__ import annotations

import gradio as gr
import pytest

from app.studio.callbacks import Studio
from app.studio.compare import COMPARE_COLUMNS, Compare
from app.studio.errors import shown_as_gr_error
from core.eval.significance import format_p, path_of
from storage.browse import run_episodes
from tests.studio.conftest import OraclePolicy, record_lm_run

COLUMN = {name: i for i, name in enumerate(COMPARE_COLUMNS)}


@pytest.fixture
def compare(studio_config):
    return Compare(Studio(studio_config))


def test_lm_run_against_the_oracle_lists_its_failures_first(compare, studio_config, oracle_run):
    episodes = run_episodes(studio_config.database, studio_config.run_id)
    failed = sorted(e.instr_id for e in episodes if not e.success)
    assert failed, "the tiny LM fails some val_seen episodes of the synthetic world"
    view = compare.compare(studio_config.run_id, oracle_run, "sr")
    rows = view.table()
    assert len(rows) == len(episodes)
    assert sorted(r[COLUMN["instr_id"]] for r in rows[: len(failed)]) == failed
    assert all(r[COLUMN["Δ"]] == 1 and r[COLUMN["SR A"]] == 0 and r[COLUMN["SR B"]] == 1 for r in rows[: len(failed)])
    assert all(r[COLUMN["Δ"]] == 0 for r in rows[len(failed):])
    html = view.summary_html()
    assert f"<b>{len(failed)}</b> improved, <b>0</b> worsened by SR" in html
    sr_a = sum(e.success for e in episodes) / len(episodes)
    assert f"SR {100 * sr_a:.1f} → 100.0, {100 * (1 - sr_a):+.1f}" in html and "val_seen" in html
    assert "also differ by training seed" in html  # what the paired test does not cover
    # every failure became a success, none the other way: of the paths' 2^n sign patterns only all-plus
    # and all-minus are as extreme, so p = 2 / 2^(paths with a failure)
    paths_failed = {path_of(i) for i in failed}
    assert f"sign-flip {format_p(min(1.0, 2.0 ** (1 - len(paths_failed))))}" in html


def test_sorting_by_ne_puts_the_largest_error_change_first(compare, studio_config, oracle_run):
    rows = compare.compare(studio_config.run_id, oracle_run, "ne").table()
    deltas = [abs(r[COLUMN["Δ"]]) for r in rows]
    assert deltas == sorted(deltas, reverse=True)
    assert all(r[COLUMN["NE B (m)"]] == 0 for r in rows)  # the oracle stops on the goal


def test_user_errors_reach_the_browser_as_messages(compare, studio_config, oracle_run):
    call = shown_as_gr_error(compare.compare)
    with pytest.raises(gr.Error, match="choose two runs"):
        call(studio_config.run_id, None, "sr")
    with pytest.raises(gr.Error, match="unknown run 999"):
        call(studio_config.run_id, 999, "sr")
    with pytest.raises(gr.Error, match="metric"):
        call(studio_config.run_id, oracle_run, "accuracy")
    other_split = record_lm_run(studio_config.database, studio_config.dataset, OraclePolicy(studio_config.dataset),
                                split="train")
    with pytest.raises(gr.Error, match="compare runs of one split"):
        call(studio_config.run_id, other_split, "sr")


def test_the_proposed_pair_is_the_newest_run_and_its_predecessor_on_the_same_split(compare, studio_config, oracle_run):
    assert compare.choices()[1:] == (studio_config.run_id, oracle_run)
    newest = record_lm_run(studio_config.database, studio_config.dataset, OraclePolicy(studio_config.dataset), split="train")
    assert compare.choices()[1:] == (None, newest)  # no earlier run on train



def test_the_summary_says_how_the_runs_were_made_differently_escaped(compare, studio_config):
    """A run of the same model made in bfloat16, with a step cap, over a correction set whose
    name is markup: the summary names those three aspects, the name shown as text."""
    from core.eval import run_rollouts, score_rollouts
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    dataset, db = studio_config.dataset, studio_config.database
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), OraclePolicy(dataset))
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    made = record_run(db, dataset, ModelInfo("tiny-lm", revision="test"), "val_seen", "score", rollouts, metrics,
                      config={"dtype": "bfloat16", "max_steps": 4, "correction_set": "<img src=x onerror=alert(1)>"})
    view = compare.compare(studio_config.run_id, made, "sr")
    assert [d.aspect for d in view.differences] == ["precision", "step cap", "captions"]
    html = view.summary_html()
    assert ("<p class='compare-made'>Made differently: precision float32 → bfloat16; step cap 15 → 4; captions the "
            "dataset&#x27;s → corrections of &lt;img src=x onerror=alert(1)&gt;</p>") in html
    assert "<img" not in html
    alike = record_run(db, dataset, ModelInfo("tiny-lm", revision="test"), "val_seen", "score", rollouts, metrics)
    view = compare.compare(studio_config.run_id, alike, "sr")
    assert view.differences == () and "compare-made" not in view.summary_html()


def test_one_model_path_retrained_in_place_is_named_by_its_weights_digests(compare, studio_config):
    from core.eval import run_rollouts, score_rollouts
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    dataset, db = studio_config.dataset, studio_config.database
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), OraclePolicy(dataset))
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    first, second = (record_run(db, dataset, ModelInfo("tiny-lm", revision="sha256:" + digit * 64), "val_seen", "score",
                                rollouts, metrics) for digit in "ab")
    assert [d.as_dict() for d in compare.compare(first, second, "sr").differences] == [
        {"aspect": "weights", "a": "sha256:" + "a" * 12, "b": "sha256:" + "b" * 12}]
    assert compare.compare(studio_config.run_id, first, "sr").differences == ()  # "test" is no digest: not compared
    copy = record_run(db, dataset, ModelInfo("copy", "/elsewhere/tiny-lm", revision="sha256:" + "a" * 64), "val_seen",
                      "score", rollouts, metrics)  # the same weights loaded from another folder: no difference
    assert compare.compare(first, copy, "sr").differences == ()
    moved = record_run(db, dataset, ModelInfo("moved", "/elsewhere/tiny-lm", revision="sha256:" + "c" * 64), "val_seen",
                       "score", rollouts, metrics)  # other weights in another folder: the model, not a digest, is named
    assert [d.aspect for d in compare.compare(first, moved, "sr").differences] == ["model"]
