"""How the studio shows an option the model masks (its answer needs a token whose logit is -inf:
probability exactly 0, ``logp_sum`` stored as `core.policy.decision.MASKED_LOGP`): "masked (p = 0)"
on its card, its bar in the probability chart and the before/after bars, not "p=0.000" (which a
probability under 0.0005 shows too); the axes stay 0..1 (the stored -1e300 is never plotted)."""

from __future__ import annotations

import math
import re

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
