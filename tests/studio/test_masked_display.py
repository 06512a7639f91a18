"""How the studio shows an option the model masks (its answer needs a token whose logit is -inf:
probability exactly 0, ``logp_sum`` stored as `core.policy.decision.MASKED_LOGP`): "masked (p = 0)"
on its card, its bar in the probability chart and the before/after bars, not "p=0.000" (which a
probability under 0.0005 shows too); the axes stay 0..1 (the stored -1e300 is never plotted)."""

from __future__ import annotations

import math
import re
from typing import Any

import pytest

from app.studio.figures import comparison_figure, probability_figure
from app.studio.views import CandidateCard, candidate_cards

MASKED_TEXT = "masked (p = 0)"  # what a researcher reads


def test_cards_and_bars_say_masked_where_the_option_is_masked():
    html = candidate_cards([CandidateCard(0, "ahead, ", "a hall", chosen=True, probability=1.0, occlusion_delta=-math.inf),
                            CandidateCard(1, "left, ", "a door", probability=0.0002)],
                           stop_chosen=False, stop_teacher=True, stop_probability=0.0, stop_masked=True)
    assert re.findall(r'ln-t-occ"(?: title="[^"]*")?>([^<]*)<', html) == [
        "p=1.000", "Δlog p −∞: the choice is masked (p = 0)", "p=0.000", MASKED_TEXT]
    chart = probability_figure(["a hall", "a door"], [1.0, 0.0002, 0.0], chosen=0, teacher=None, masked={2})
    assert list(chart.data[0].text) == ["1.000", "0.000", MASKED_TEXT] and tuple(chart.layout.xaxis.range) == (0, 1)
    bars = comparison_figure(["a hall", "a door"], [0.5, 0.5, 0.0], [0.0, 1.0, 0.0], masked=({2}, {0, 2}))
    assert [list(t.text) for t in bars.data] == [["", "", MASKED_TEXT], [MASKED_TEXT, "", MASKED_TEXT]]


def test_a_run_of_a_model_masking_stop_shows_stop_masked_in_the_studio(tmp_path):
    pytest.importorskip("torch")
    from app.studio import StudioConfig
    from app.studio.callbacks import Studio
    from app.studio.session import Session
    from core.policy.lm import load_lm_policy
    from core.prompting import STOP_ANSWER
    from storage.database import open_database
    from tests import lm_fixtures
    from tests.policy.test_masked_logits import _masking_model
    from tests.studio.conftest import record_lm_run

    stop_token = lm_fixtures.tokenizer()(STOP_ANSWER, add_special_tokens=False)["input_ids"][-1]
    with pytest.warns(Warning):  # the LangNavNote naming the masked token
        policy = load_lm_policy(_masking_model(tmp_path / "masked", stop_token), decode="score", threads=1)
        dataset = lm_fixtures.world().dataset()
        db = open_database(f"sqlite:///{tmp_path / 'studio.db'}")
        run_id = record_lm_run(db, dataset, policy)
    studio = Studio(StudioConfig(dataset=dataset, database=db, policy_factory=lambda: policy, author="tester",
                                 export_dir=tmp_path / "exports"))
    session = studio.open(Session(), run_id, "1_0", 1)
    screen = studio.screen(session)
    stop_card = screen.cards_html.split('data-candidate="stop"')[1]
    assert MASKED_TEXT in stop_card and "p=0.000" not in stop_card and screen.cards_html.count(MASKED_TEXT) == 1
    assert list(screen.probabilities.data[0].text)[-1] == MASKED_TEXT
    assert tuple(screen.probabilities.layout.xaxis.range) == (0, 1) and max(screen.probabilities.data[0].x) <= 1
    session = studio.apply_edit(session, 0, "a hallway", "correction", "tester")
    _, figure, result = studio.rerun_decision(session)
    assert result["before"][-1] == result["after"][-1] == 0.0
    assert [list(t.text)[-1] for t in figure.data] == [MASKED_TEXT, MASKED_TEXT]
    db.close()


def _masked_teacher_blame(tmp_path) -> tuple[dict, tuple, Any]:
    """Blame (as stored) of a scripted rollout a -> b of 1_0 decided by a tiny Phi that masks the
    last token of the teacher's answer 'a hallway with a door' at the first wrong step; with the
    teacher's view and whether a text needs the masked token."""
    from core.counterfactual import blame_episode, step_context
    from core.eval import rollout
    from core.policy.lm import load_lm_policy
    from core.world import Simulator
    from tests import lm_fixtures
    from tests.counterfactual.scripted import ScriptedPolicy
    from tests.policy.test_masked_logits import _masking_model

    dataset = lm_fixtures.world().dataset()
    episode, k = dataset.episode("val_seen", "1_0")  # e -> a -> c -> d; this rollout goes a -> b
    recorded = rollout(Simulator(dataset), ScriptedPolicy(["a", "b"]), episode, k)
    context = step_context(dataset, episode, k, recorded, recorded.first_wrong_step)
    teacher = context.panorama.candidates[context.teacher_choice].answer
    assert teacher == "a hallway with a door"
    tokenizer = lm_fixtures.tokenizer()
    door = tokenizer(teacher, add_special_tokens=False)["input_ids"][-1]  # its last token: in no other option's answer, nor Stop's
    with pytest.warns(Warning):  # the LangNavNote naming the masked token
        policy = load_lm_policy(_masking_model(tmp_path / "masked", door), decode="score", threads=1)
        data = blame_episode(dataset, policy, policy, episode, k, recorded).as_dict()
    return data, context.view_key(context.teacher_choice), lambda text: door in tokenizer(text, add_special_tokens=False)["input_ids"]


def test_a_blame_whose_teacher_option_is_masked_says_masked_not_p_0(tmp_path):
    """A model masking a token of the teacher's answer at the first wrong step: blame's summary
    read "p(teacher) 0.000" (what p < 0.0005 reads too). The blame records that the teacher's option
    is masked (``p_teacher_before_masked``, ``p_teacher_after_masked``), the summary reads masked,
    and the best fix, a truncation dropping the masked word, says it is scored from masked."""
    pytest.importorskip("torch")
    from app.studio.views import blame_summary

    data = _masked_teacher_blame(tmp_path)[0]
    assert data["p_teacher_before"] == 0.0 and data["p_teacher_before_masked"] is True
    assert data["best_edit"]["overrides"][0]["text"] == "a hallway" and data["p_teacher_after_masked"] is False
    html = blame_summary(data)
    headline, best = html.split("<br>")[:2]
    assert MASKED_TEXT in headline and "p(teacher) 0.000" not in html
    assert best.endswith(f" (from {MASKED_TEXT}: the edited answer needs no masked token); re-rolled from there it "
                         + ("succeeds" if data["rerollout_success"] else "still fails"))
    assert f"→ p(teacher) {data['p_teacher_after']:.3f} (from" in best
    older = {k: v for k, v in data.items() if not k.endswith("_masked")}  # a blame stored before these keys
    assert "p(teacher) 0.000" in blame_summary(older) and MASKED_TEXT not in blame_summary(older)


def test_each_search_outcome_of_blame_says_whether_the_teacher_s_option_is_masked(tmp_path):
    """Blame's search outcomes each carried ``p_teacher_after`` 0.0 where the edited decision still
    masks the teacher's option, what a probability under 1e-300 reads too, with no flag saying
    which (only the episode's best fix had one). Each outcome now says it, before and after."""
    pytest.importorskip("torch")
    data, teacher_view, needs_masked = _masked_teacher_blame(tmp_path)
    search = data["search"]
    outcomes = [search["best"], *search["outcomes"]]
    assert all(o["p_teacher_before_masked"] is True for o in outcomes)
    for o in outcomes:  # masked exactly where the teacher's answer, edited or not, still needs the masked token
        texts = {(v["scan"], v["viewpoint"], v["view"]): v["text"] for v in o["edit"]["overrides"]}
        assert o["p_teacher_after_masked"] is needs_masked(texts.get(teacher_view, "a hallway with a door")), o["edit"]
    still = [o for o in search["outcomes"] if o["p_teacher_after_masked"]]
    assert still and all(o["p_teacher_after"] == 0.0 and not o["fixed"] for o in still)
    assert search["best"]["p_teacher_after_masked"] is False and search["best"]["p_teacher_after"] > 0
