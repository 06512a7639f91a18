"""JSON columns refuse NaN and infinities the same on every backend, naming the column and the key.

SQLAlchemy's default serializer writes ``NaN`` / ``Infinity``: PostgreSQL's JSONB refused the
row with a driver error quoting the SQL, SQLite kept it (and an export then wrote it as null).
No value the product stores is non-finite (the decision engine refuses infinite log-probabilities,
`core.policy.lm.check_finite`; metrics are distances over connected paths), so one is a bug of
the code that made it, refused before anything is written.
"""

from __future__ import annotations

import dataclasses
import math
import re

import pytest

from core.eval import run_rollouts, score_rollouts
from core.policy import RandomPolicy
from storage import ModelInfo, StorageError, list_runs, record_counterfactual, record_run
from storage.runs import decision_id
from storage.schema import CounterfactualRow


def _rollouts(dataset):
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), RandomPolicy(3))
    return rollouts, score_rollouts(dataset, "val_seen", rollouts)[0]


def _with_details(rollouts, details):
    return [dataclasses.replace(r, steps=[dataclasses.replace(s, details=details) for s in r.steps]) for r in rollouts]


@pytest.mark.parametrize("change, where", [
    (lambda rollouts, metrics: (rollouts, {**metrics, "ne": math.inf}, None), r"runs\.metrics: ne: Infinity"),
    (lambda rollouts, metrics: (rollouts, metrics, {"limit": math.nan}), r"runs\.config: limit: NaN"),
    (lambda rollouts, metrics: (_with_details(rollouts, {"scores": [{"probability": 1.0, "logp_sum": -math.inf}]}), metrics, None),
     r"step_decisions\.details: scores\[0\]\.logp_sum: -Infinity"),
])
def test_a_run_holding_a_non_finite_number_is_refused_naming_the_column_and_key_and_nothing_is_stored(
        db, synthetic_world, change, where):
    dataset = synthetic_world.dataset()
    rollouts, metrics, config = change(*_rollouts(dataset))
    with pytest.raises(StorageError, match=rf"^{re.escape(db.url)}: {where} is not a JSON number: not stored"):
        record_run(db, dataset, ModelInfo("random"), "val_seen", "greedy", rollouts, metrics, config=config)
    assert list_runs(db) == []


def test_a_counterfactual_holding_a_non_finite_number_is_refused_and_a_finite_one_reads_back_equal(recorded):
    db, dataset, run_id = recorded
    decision = decision_id(db, run_id, "1_0", 1)
    scores = [{"index": None, "answer": "Stop", "logp_sum": -1.5, "probability": 1.0}]
    with pytest.raises(StorageError, match=r"counterfactual_results\.metrics: ne: NaN is not a JSON number"):
        record_counterfactual(db, decision, [], {"choice": None, "scores": scores}, metrics={"ne": math.nan})
    with db.read() as session:
        assert session.query(CounterfactualRow).count() == 0
    stored = record_counterfactual(db, decision, [], {"choice": None, "scores": scores}, metrics={"ne": 1.25})
    with db.read() as session:
        row = session.get(CounterfactualRow, stored)
        assert (row.details["scores"], row.metrics) == (scores, {"ne": 1.25})


def test_none_in_a_json_column_is_stored_as_json_null_as_the_json_type_stores_it(recorded):
    """The JSON columns' own type keeps SQLAlchemy's JSON rule: Python None is JSON ``null``, not
    SQL NULL, in a bulk insert (a run's decisions) as in an ORM one."""
    from sqlalchemy import text

    db, _, _ = recorded  # a random policy's decisions have no probabilities
    with db.read() as session:
        assert session.execute(text("SELECT COUNT(*) FROM step_decisions WHERE probabilities IS NULL")).scalar() == 0
        assert session.execute(text("SELECT COUNT(*) FROM step_decisions")).scalar() > 0
