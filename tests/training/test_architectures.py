"""Training on bases of other architectures than Llama: the loss is the engine's, checkpoints load."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from core.errors import LangNavError  # noqa: E402
from core.policy.checkpoint import CheckpointError  # noqa: E402
from core.policy.lm import load_lm_policy  # noqa: E402
from core.prompting import STOP_ANSWER  # noqa: E402
from core.training.recipe import train_from_records  # noqa: E402
from core.training.sequences import IGNORE, build_sequences  # noqa: E402
from core.training.trainer import TrainConfig, collate, evaluate  # noqa: E402
from tests import lm_fixtures  # noqa: E402


def _reference_loss(model, sequences, pad_id):
    """Mean cross-entropy over supervised tokens from the model's own logits (a plain forward)."""
    total, count = 0.0, 0
    with torch.no_grad():
        for sequence in sequences:
            ids, labels = collate([sequence], pad_id)
            logits = model(input_ids=ids).logits[0]
            keep = labels[0] != IGNORE
            total += float(torch.nn.functional.cross_entropy(logits[keep], labels[0][keep], reduction="sum"))
            count += int(keep.sum())
    return total / count


@pytest.mark.parametrize("name", ["cohere", "granite", "gpt2", "opt"])
def test_the_training_loss_is_that_of_the_logits_the_engine_reads(name):
    """Cohere's logit_scale and Granite's logits_scaling act in the head's forward, after the
    output embedding: a loss of the output embedding alone trained another distribution."""
    model = lm_fixtures.other_architecture(name)
    tokenizer = lm_fixtures.tokenizer()
    sequences, _ = build_sequences(lm_fixtures.records()[:12], tokenizer)
    got = evaluate(model, sequences, tokenizer.pad_token_id, 4096)["val_loss"]
    assert got == pytest.approx(_reference_loss(model.eval(), sequences, tokenizer.pad_token_id), rel=1e-4)


@pytest.mark.parametrize("name", ["gpt2", "opt", "phi", "gpt_neox", "qwen2"])
def test_lora_and_a_full_finetune_of_another_architecture_load_as_the_agent(name, tmp_path):
    """GPT-2's Conv1D layers, OPT's and GPT-2's tied embeddings, Phi, GPT-NeoX, Qwen2: a LoRA and a
    full finetune train, save and load back as the model that was trained."""
    base = lm_fixtures.save_other_architecture(name, tmp_path / name)
    records = list(lm_fixtures.records()[:20])
    record = records[0]
    scores = {}
    for kind, extra in (("lora", {"lora_rank": 4}), ("full", {})):
        out = tmp_path / kind
        manifest = train_from_records(records, out, TrainConfig(base=str(base), epochs=1, lr=1e-2, val_fraction=0.0, **extra))
        assert manifest["data"]["packing"]["dropped"] == 0
        policy = load_lm_policy(base, out) if kind == "lora" else load_lm_policy(out)
        scores[kind] = policy.engine.evaluate(record.prompt, [record.answer, STOP_ANSWER]).logps
    before = load_lm_policy(base).engine.evaluate(record.prompt, [record.answer, STOP_ANSWER]).logps
    assert scores["lora"] != before and scores["full"] != before


def test_a_base_whose_tokenizer_has_no_end_of_sequence_token_is_refused_before_training(tmp_path):
    base = lm_fixtures.save_other_architecture("gpt2", tmp_path / "gpt2")
    config = json.loads((base / "tokenizer_config.json").read_text())
    (base / "tokenizer_config.json").write_text(json.dumps({k: v for k, v in config.items() if k not in ("eos_token", "pad_token")}))
    with pytest.raises(CheckpointError, match=r"tokenizer_config.json: key 'eos_token'"):
        train_from_records(list(lm_fixtures.records()[:4]), tmp_path / "out", TrainConfig(base=str(base), val_fraction=0.0))


def test_a_base_the_engine_cannot_evaluate_exactly_is_refused_before_training(tmp_path):
    """MPT (ALiBi) scored 0.015 off plain passes through the engine's tree mask, and trained
    before failing (or, with a model_max_length set, evaluating inexactly): refused at load."""
    base = lm_fixtures.save_other_architecture("mpt", tmp_path / "mpt", max_seq_len=200)
    with pytest.raises(LangNavError, match=r"mpt/config.json: attn_config.alibi: ALiBi position biases are not supported"):
        train_from_records(list(lm_fixtures.records()), tmp_path / "out", TrainConfig(base=str(base), epochs=1, val_fraction=0.0))
    assert not (tmp_path / "out").exists()


def test_a_lora_on_gpt2s_conv1d_layers_says_nothing_on_stderr(tmp_path):
    """PEFT warned 'fan_in_fan_out is set to False but the target module is Conv1D' on every
    ``langnav train --lora`` of a GPT-2 base (and corrected it itself): the config now says so."""
    import warnings

    base = lm_fixtures.save_other_architecture("gpt2", tmp_path / "gpt2")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        train_from_records(list(lm_fixtures.records()[:4]), tmp_path / "lora",
                           TrainConfig(base=str(base), lora_rank=4, epochs=1, val_fraction=0.0))
    assert not [w for w in caught if "fan_in_fan_out" in str(w.message)]
    assert json.loads((tmp_path / "lora" / "adapter_config.json").read_text())["fan_in_fan_out"] is True
