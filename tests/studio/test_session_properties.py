"""A property of the studio's pending edits (hypothesis): after any sequence of corrections,
probes, undos, moves and reloads on an episode, every step re-runs the same prompt on the live
page as on a page that opens the episode afresh from the edit log."""

from __future__ import annotations

import tempfile
from pathlib import Path

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from app.studio.session import Session
from storage.edits import EditError
from tests.studio.conftest import OraclePolicy, record_lm_run

TEXTS = st.sampled_from(["a red door", "a wooden staircase", "stairs going up"])
ACTIONS = st.lists(st.one_of(
    st.tuples(st.just("goto"), st.integers(1, 4)),
    st.tuples(st.just("edit"), st.integers(0, 3), TEXTS, st.sampled_from(["probe", "correction"])),
    st.just(("undo",)), st.just(("reload",))), max_size=6)


def act(studio, session: Session, action: tuple) -> Session:
    """One person's action on the open episode (a refused one changes nothing)."""
    kind, *args = action
    try:
        if kind == "goto":
            return studio.goto(session, args[0])
        if kind == "edit":
            offered = len(studio._context(session)[0].panorama.candidates)  # noqa: SLF001
            return studio.apply_edit(session, args[0] % offered, args[1], args[2], "tester")
        if kind == "undo":
            return studio.undo(session, "tester")
        return studio.open(Session(), session.run_id, session.instr_id, session.step)
    except EditError:
        return session


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(actions=ACTIONS)
@example(actions=[("edit", 0, "a red door", "correction"), ("edit", 0, "a wooden staircase", "probe"), ("undo",)])  # found by it
def test_the_live_page_re_runs_what_a_reload_from_the_log_re_runs(studio_world, tiny_lm, actions):
    from app.studio import StudioConfig
    from app.studio.callbacks import Studio
    from storage.database import open_database

    dataset, folder = studio_world.dataset(), Path(tempfile.mkdtemp(prefix="langnav-session-"))
    db = open_database(f"sqlite:///{folder / 'studio.db'}")
    try:
        run_id = record_lm_run(db, dataset, OraclePolicy(dataset))  # 1_0: e -> a -> c -> d
        studio = Studio(StudioConfig(dataset=dataset, database=db, policy_factory=lambda: tiny_lm, author="tester",
                                     export_dir=folder / "exports"))
        session = studio.open(Session(), run_id, "1_0")
        for action in actions:
            session = act(studio, session, action)
        for step in range(1, studio.step_count(session) + 1):
            live = studio._shown_context(studio.goto(session, step)).prompt  # noqa: SLF001
            assert live == studio._shown_context(studio.open(Session(), run_id, "1_0", step)).prompt, step  # noqa: SLF001
    finally:
        db.close()
