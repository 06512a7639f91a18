"""The loss mask, packing (LANGNAV_FORMAT §8) and the tokenizer trained in-process."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from core.policy.engine import DecisionEngine  # noqa: E402
from core.training.demonstrations import demonstrations  # noqa: E402
from core.training.sequences import IGNORE, build_sequences, chains  # noqa: E402
from core.training.trainer import answer_logits, collate  # noqa: E402
from tests import lm_fixtures  # noqa: E402


def test_tokenizer_is_a_fast_tokenizer_that_round_trips(tmp_path):
    from transformers import AutoTokenizer

    tokenizer = lm_fixtures.tokenizer()
    tokenizer.save_pretrained(tmp_path)
    assert (tmp_path / "tokenizer.json").is_file()
    loaded = AutoTokenizer.from_pretrained(tmp_path, local_files_only=True)
    assert loaded.is_fast
    prompt = lm_fixtures.records()[0].prompt
    ids = loaded(prompt)["input_ids"]
    assert ids[0] == loaded.bos_token_id and ids == tokenizer(prompt)["input_ids"]
    assert loaded.decode(ids, skip_special_tokens=True) == prompt
    assert (loaded.eos_token, loaded.pad_token) == ("</s>", "<pad>")


def test_loss_mask_is_exactly_the_answer_tokens_and_end_of_answer():
    tokenizer = lm_fixtures.tokenizer()
    engine = DecisionEngine(lm_fixtures.untrained(), tokenizer)
    records = lm_fixtures.records()
    sequences, stats = build_sequences(records, tokenizer, pack=False)
    assert stats == {"sequences": len(records), "steps": len(records), "unpacked": 0, "dropped": 0}
    for record, row in zip(records, sequences):
        prompt = engine.encode_prompt(record.prompt)
        answer = engine.answer_ids(record.answer)  # answer tokens + EOS, as scored at inference
        assert list(row.ids) == prompt + answer[:-1]
        expected = [IGNORE] * (len(prompt) - 1) + answer
        assert list(row.labels) == expected
        assert row.supervised == len(answer)


def test_packed_runs_equal_the_per_step_examples():
    tokenizer = lm_fixtures.tokenizer()
    records = lm_fixtures.records()
    runs = chains(records)
    assert len(runs) == len({r.instr_id for r in records})  # rho = 0: one run per instruction
    packed, stats = build_sequences(records, tokenizer, pack=True)
    single, _ = build_sequences(records, tokenizer, pack=False)
    assert stats["unpacked"] == 0 and len(packed) == len(runs) and sum(s.steps for s in packed) == len(records)
    assert sum(len(s.ids) for s in packed) < sum(len(s.ids) for s in single) / 1.5
    model = lm_fixtures.untrained(seed=4)

    def total_loss(rows):
        total, count = 0.0, 0
        with torch.no_grad():
            for row in rows:
                ids, labels = collate([row], tokenizer.pad_token_id)
                logits, targets = answer_logits(model, ids, labels)
                total += float(torch.nn.functional.cross_entropy(logits, targets, reduction="sum"))
                count += len(targets)
        return total, count

    (packed_loss, packed_count), (single_loss, single_count) = total_loss(packed), total_loss(single)
    assert packed_count == single_count
    assert packed_loss == pytest.approx(single_loss, rel=1e-5)


def test_runs_break_at_random_actions_and_still_cover_every_step(synthetic_world):
    records = list(demonstrations(synthetic_world.dataset(), "val_seen", rho=0.5, seed=7, max_steps=5))
    runs = chains(records)
    assert sum(len(run) for run in runs) == len(records)
    assert len(runs) > len({r.instr_id for r in records})  # some random action broke a run
    sequences, stats = build_sequences(records, lm_fixtures.tokenizer())
    assert stats["steps"] == len(records) and stats["sequences"] == len(runs)


def test_too_long_examples_are_dropped_and_counted():
    records = lm_fixtures.records()
    sequences, stats = build_sequences(records, lm_fixtures.tokenizer(), pack=False, max_length=150)
    assert stats["dropped"] > 0 and stats["dropped"] + stats["steps"] == len(records)
    assert all(len(s.ids) <= 150 for s in sequences)
