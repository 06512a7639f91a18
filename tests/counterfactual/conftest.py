"""The shared setup of the counterfactual CLI tests: a generated world, a tiny LM saved to a real
folder, and a database holding its run and the oracle's on val_unseen."""

from __future__ import annotations

from typing import Any

import pytest

from core.eval import run_rollouts, score_rollouts
from core.policy import ShortestPathPolicy
from core.procgen.world import WorldConfig, build_world
from core.world import Dataset
from storage import ModelInfo, open_database, record_run
from tests.counterfactual.test_context import RecordingPolicy


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    from core.policy.lm import load_lm_policy
    from core.training.presets import build_model
    from core.training.tokenizer import train_tokenizer

    root = tmp_path_factory.mktemp("cli")
    build_world(root / "world", WorldConfig(scans=2, train_paths=2, val_seen_paths=1, val_unseen_paths=6,
                                            caption_error_rate=0.3))
    dataset = Dataset(root / "world")
    oracle = RecordingPolicy(ShortestPathPolicy(dataset))
    run_rollouts(dataset, dataset.instructions("val_unseen"), oracle)
    tokenizer = train_tokenizer([o.prompt for o in oracle.seen] * 2, vocab_size=400)
    model_dir = root / "model"
    build_model("tiny", tokenizer, seed=0).save_pretrained(model_dir, safe_serialization=True)
    tokenizer.save_pretrained(model_dir)
    lm = load_lm_policy(model_dir, decode="score")
    url = f"sqlite:///{root / 'studio.db'}"
    db = open_database(url)
    rollouts = run_rollouts(dataset, dataset.instructions("val_unseen"), lm)
    metrics, _ = score_rollouts(dataset, "val_unseen", rollouts)
    lm_run = record_run(db, dataset, ModelInfo("tiny", str(model_dir)), "val_unseen", "score", rollouts, metrics)
    oracle_rollouts = run_rollouts(dataset, dataset.instructions("val_unseen"), ShortestPathPolicy(dataset))
    oracle_run = record_run(db, dataset, ModelInfo("shortest"), "val_unseen", "shortest", oracle_rollouts,
                            score_rollouts(dataset, "val_unseen", oracle_rollouts)[0])
    db.close()
    return {"url": url, "lm_run": lm_run, "oracle_run": oracle_run, "root": root, "failures": sum(m == 0 for m in
            [score_rollouts(dataset, "val_unseen", [r])[0]["sr"] for r in rollouts])}


def accepted_set(db, name: str, edit_ids: list[int], author: str = "ann", reviewer: str = "bob") -> None:
    """A correction set ``name`` by ``author`` holding ``edit_ids``, submitted, every item accepted
    by ``reviewer`` (what `langnav loop` and `export` read)."""
    from storage import add_items, create_set, review_item, submit_set

    create_set(db, name, author)
    add_items(db, name, edit_ids)
    submit_set(db, name)
    for edit_id in edit_ids:
        review_item(db, name, edit_id, "accepted", reviewer)


def imported_run(setup, tmp_path, capsys, pick=lambda episodes: episodes[0], step_index: int = 0) -> tuple[str, int, Any]:
    """A run imported into a second SQLite file: one correction of the first candidate's view at
    step ``step_index`` of the setup's LM-run episode ``pick`` chooses (a list of
    `storage.browse.run_episodes` rows → one), logged by ann from that decision, accepted in set
    "fix", exported from a copy of the setup's database and imported: (target url, imported run
    id, the picked episode row)."""
    import shutil

    from app.cli import main
    from storage import episode_steps, list_runs, record_edit
    from storage.browse import run_episodes

    source = f"sqlite:///{tmp_path / 'source.db'}"
    shutil.copy(setup["root"] / "studio.db", tmp_path / "source.db")
    dataset = Dataset(setup["root"] / "world")
    db = open_database(source)
    try:
        episode = pick(run_episodes(db, setup["lm_run"]))
        step = episode_steps(db, setup["lm_run"], episode.instr_id)[step_index]
        scan = dataset.episode("val_unseen", episode.instr_id)[0].scan
        edit = record_edit(db, dataset, scan, step["viewpoint"], step["candidates"][0]["view"], "a red kitchen with a stove",
                           scope="correction", author="ann", decision_id=step["id"])
        accepted_set(db, "fix", [edit.id])
    finally:
        db.close()
    assert main(["export", "--set", "fix", "--out", str(tmp_path / "export"), "--db", source]) == 0
    target = f"sqlite:///{tmp_path / 'target.db'}"
    assert main(["import", str(tmp_path / "export" / "records.jsonl"), "--db", target]) == 0
    capsys.readouterr()
    db = open_database(target)
    try:
        (imported,) = [r.id for r in list_runs(db)]
    finally:
        db.close()
    return target, imported, episode
