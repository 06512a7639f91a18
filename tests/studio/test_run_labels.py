"""The studio's run menus: each run's label says how it was made (an adapter, a baseline without a
model, a step cap, true captions, scans, object details, a precision, one stored before runs kept
a precision). Studio callbacks called directly, on a real SQLite file with a run of a tiny real LM."""

from __future__ import annotations

from app.studio.session import Session


def test_run_labels_tell_a_run_with_an_adapter_from_one_without(studio, studio_config, tiny_lm):
    from core.eval import run_rollouts, score_rollouts
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    dataset = studio_config.dataset
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen")[:1], tiny_lm)
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    adapted = record_run(studio_config.database, dataset, ModelInfo("tiny-lm", "/models/tiny", "/adapters/fix-stairs", "test"),
                         "val_seen", "greedy", rollouts, metrics)
    labels = dict((run_id, label) for label, run_id in studio.runs())
    assert labels[adapted].startswith(f"run {adapted} · tiny-lm + fix-stairs · val_seen · greedy")
    assert "+" not in labels[studio_config.run_id]


def test_a_baseline_runs_label_and_re_run_note_say_it_has_no_model(studio, studio_config, tiny_lm, monkeypatch):
    """A random-walk run has no reading ("greedy") to name and no model to start the studio
    with: its re-run note says whose 'before' the badge shows instead of a --model hint."""
    from core.eval import run_rollouts, score_rollouts
    from core.policy.baselines import RandomPolicy
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    dataset = studio_config.dataset
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), RandomPolicy(3))
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    walk = record_run(studio_config.database, dataset, ModelInfo("random", revision="seed=3"), "val_seen", "greedy",
                      rollouts, metrics)
    label = dict((run_id, label) for label, run_id in studio.runs())[walk]
    assert label.startswith(f"run {walk} · random · val_seen · SR ") and "greedy" not in label
    monkeypatch.setattr(tiny_lm, "model_dir", "tiny-lm")  # as a studio started with --model has
    session = studio.open(Session(), walk, "1_0")
    session = studio.apply_edit(session, 0, "a kitchen", "probe", "tester")
    badge = studio.rerun_decision(session)[0]
    assert f"run {walk} was made by the random policy, which has no model" in badge
    assert "--model random" not in badge and "not the run&#x27;s" in badge


def test_run_labels_say_how_a_run_was_made_when_not_as_a_default_evaluation(studio, studio_config, tiny_lm):
    """Runs of one model and split made with eval --true-captions, --max-steps, --scans, object
    details, a loop's corrected captions, an import or --dtype read alike in the run menus before."""
    from core.eval import run_rollouts, score_rollouts
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    dataset = studio_config.dataset
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen")[:1], tiny_lm)
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    made = {"true": {"true_captions": True, "max_steps": 15}, "capped": {"max_steps": 5, "scans": "scanA,scanB"},
            "fixed": {"loop": "captions fixed", "true_captions": True, "correction_set": "stairs"},
            "objects": {"prompt_options": {"object_details": True}, "imported_from": "abc"}, "plain": {"max_steps": 15},
            "half": {"dtype": "bfloat16"}, "float32": {"dtype": "float32"}}
    ids = {name: record_run(studio_config.database, dataset, ModelInfo("tiny-lm", "/models/tiny", "", "test"), "val_seen",
                            "greedy", rollouts, metrics, config=config) for name, config in made.items()}
    labels = dict((run_id, label) for label, run_id in studio.runs())
    assert labels[ids["true"]].endswith("· true captions")
    assert labels[ids["capped"]].endswith("· at most 5 steps · scans scanA,scanB")
    assert labels[ids["fixed"]].endswith("· true captions · corrections of stairs · captions fixed")
    assert labels[ids["objects"]].endswith("· object details · imported")
    assert labels[ids["plain"]].endswith("%")  # a default evaluation: SR last, nothing more
    assert labels[ids["half"]].endswith("% · bfloat16") and labels[ids["float32"]].endswith("%")


def test_a_run_stored_before_runs_kept_a_precision_is_tagged_with_its_weights_saved_one(studio, studio_config, tiny_lm,
                                                                                          tmp_path):
    """Such a run's model loaded its weights as saved (`run_precision`), as Compare says: one of a
    model saved in bfloat16 computed in bfloat16, and its menu label says so (it read as float32)."""
    import json

    from core.eval import run_rollouts, score_rollouts
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    dataset = studio_config.dataset
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen")[:1], tiny_lm)
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    ids = {}
    for saved in ("bfloat16", "float32"):
        (tmp_path / saved).mkdir()
        (tmp_path / saved / "config.json").write_text(json.dumps({"model_type": "llama", "dtype": saved}))
        ids[saved] = record_run(studio_config.database, dataset, ModelInfo("tiny-lm", str(tmp_path / saved), "", saved),
                                "val_seen", "greedy", rollouts, metrics, config={"max_steps": 15})
    labels = dict((run_id, label) for label, run_id in studio.runs())
    assert labels[ids["bfloat16"]].endswith("% · bfloat16") and labels[ids["float32"]].endswith("%")
