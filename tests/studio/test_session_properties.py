"""Properties of the studio's pending edits (hypothesis): after any sequence of corrections,
probes, undos, moves and reloads on an episode and its sibling, every step re-runs the same prompt on the live
page as on a page that opens the episode afresh from the edit log; and undoing every pending
edit (reloading between undos or not) gives every step back the prompt the run read, with
nothing pending after a reload."""

from __future__ import annotations

import tempfile
from contextlib import contextmanager
from pathlib import Path

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from app.studio.session import Session
from storage.edits import EditError, StaleEditError
from tests.studio.conftest import OraclePolicy, record_lm_run

TEXTS = st.sampled_from(["a red door", "a wooden staircase", "stairs going up"])
ACTIONS = st.lists(st.one_of(
    st.tuples(st.just("goto"), st.integers(1, 4)),
    st.tuples(st.just("edit"), st.integers(0, 3), TEXTS, st.sampled_from(["probe", "correction"])),
    st.just(("undo",)), st.just(("reload",)), st.just(("switch",))), max_size=6)


def act(studio, session: Session, action: tuple) -> Session:
    """One person's action on the open episode (a refused one changes nothing; alone, nothing they
    do is ever stale)."""
    kind, *args = action
    try:
        if kind == "goto":
            return studio.goto(session, args[0])
        if kind == "edit":
            offered = len(studio._context(session)[0].panorama.candidates)  # noqa: SLF001
            return studio.apply_edit(session, args[0] % offered, args[1], args[2], "tester")
        if kind == "undo":
            return studio.undo(session, "tester")
        if kind == "switch":  # to the sibling episode: the same path, so the same views at every step
            return studio.open(Session(), session.run_id, "1_1" if session.instr_id == "1_0" else "1_0")
        return studio.open(Session(), session.run_id, session.instr_id, session.step)
    except StaleEditError:
        raise
    except EditError:
        return session


SETTINGS = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@contextmanager
def oracle_studio(studio_world, tiny_lm):
    """A studio on a fresh SQLite file holding the oracle's run of val_seen, and the run's id."""
    from app.studio import StudioConfig
    from app.studio.callbacks import Studio
    from storage.database import open_database

    dataset, folder = studio_world.dataset(), Path(tempfile.mkdtemp(prefix="langnav-session-"))
    db = open_database(f"sqlite:///{folder / 'studio.db'}")
    try:
        run_id = record_lm_run(db, dataset, OraclePolicy(dataset))  # 1_0: e -> a -> c -> d
        yield Studio(StudioConfig(dataset=dataset, database=db, policy_factory=lambda: tiny_lm, author="tester",
                                  export_dir=folder / "exports")), run_id
    finally:
        db.close()


def prompts(studio, session: Session) -> list[str]:
    """The prompt a re-run shows at every step of the open episode."""
    return [studio._shown_context(studio.goto(session, step)).prompt for step in range(1, studio.step_count(session) + 1)]  # noqa: SLF001


@SETTINGS
@given(actions=ACTIONS)
@example(actions=[("edit", 0, "a red door", "correction"), ("edit", 0, "a wooden staircase", "probe"), ("undo",)])  # found by it
def test_the_live_page_re_runs_what_a_reload_from_the_log_re_runs(studio_world, tiny_lm, actions):
    with oracle_studio(studio_world, tiny_lm) as (studio, run_id):
        session = studio.open(Session(), run_id, "1_0")
        for action in actions:
            session = act(studio, session, action)
        for step, live in enumerate(prompts(studio, session), start=1):
            assert live == studio._shown_context(studio.open(Session(), run_id, session.instr_id, step)).prompt, step  # noqa: SLF001


@SETTINGS
@given(actions=st.lists(st.tuples(st.just("edit"), st.integers(0, 3), TEXTS, st.sampled_from(["probe", "correction"])), max_size=4),
       moves=st.lists(st.integers(1, 4), min_size=4, max_size=4), reloads=st.lists(st.booleans(), min_size=5, max_size=5))
@example(actions=[("edit", 0, "a wooden staircase", "correction"), ("edit", 0, "a red door", "probe")], moves=[1] * 4,
         reloads=[False] * 5)  # found by it
def test_undoing_every_pending_edit_gives_back_what_the_run_read(studio_world, tiny_lm, actions, moves, reloads):
    with oracle_studio(studio_world, tiny_lm) as (studio, run_id):
        session = studio.open(Session(), run_id, "1_0")
        read = prompts(studio, session)
        for action, step in zip(actions, moves):
            session = act(studio, studio.goto(session, step), action)
        for undos in range(20):
            if not session.edits:
                break
            session = act(studio, studio.undo(session, "tester"), ("reload",)) if reloads[undos % 5] else studio.undo(session, "tester")
        assert prompts(studio, session) == read and studio.open(Session(), run_id, "1_0").edits == []
        for action in actions:  # and the reloaded page edits on from the log's heads
            act(studio, session, action)
