"""A re-run whose pending edits cannot reach the open step says so (studio callbacks, real SQLite
file, tiny real LM): it used to show "not flipped" as if an edit had been tried there."""

from __future__ import annotations

import gradio as gr
import pytest

from app.studio.callbacks import Studio
from app.studio.errors import shown_as_gr_error
from app.studio.session import Session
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
