"""PEFT adapters made by peft itself, of other kinds than LoRA: weight adapters (DoRA, IA3, LoHa)
load and score as peft's own unmerged model does; prompt-learning adapters (prefix and prompt
tuning: learnt virtual tokens, no weight to merge, invisible to the engine's cached prompts) are
refused naming adapter_config.json and its ``peft_type``, by eval and ``train --adapter`` alike,
not a traceback."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from core.policy.adapters import check_adapter_dir  # noqa: E402
from core.policy.checkpoint import CheckpointError  # noqa: E402
from core.policy.lm import LMPolicy, load_lm_policy  # noqa: E402
from core.prompting import STOP_ANSWER  # noqa: E402
from tests import lm_fixtures  # noqa: E402


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    return lm_fixtures.save_trained(tmp_path_factory.mktemp("model"))


def _save_adapter(base, config, out):
    """A peft model of ``config`` over the model at ``base``, its trainable weights moved off
    their (often neutral) initialisation, saved with save_pretrained; returns the unmerged model."""
    from peft import get_peft_model
    from transformers import AutoModelForCausalLM

    torch.manual_seed(1)
    model = get_peft_model(AutoModelForCausalLM.from_pretrained(base), config)
    with torch.no_grad():
        for parameter in model.parameters():
            if parameter.requires_grad:
                parameter.add_(0.1 * torch.randn_like(parameter))
    model.save_pretrained(out)
    return model.eval()


def _weight_adapters():
    from peft import IA3Config, LoHaConfig, LoraConfig

    return {"dora": LoraConfig(task_type="CAUSAL_LM", r=4, use_dora=True, target_modules=["q_proj", "v_proj"]),
            "ia3": IA3Config(task_type="CAUSAL_LM", target_modules=["k_proj", "v_proj", "down_proj"],
                             feedforward_modules=["down_proj"]),
            "loha": LoHaConfig(task_type="CAUSAL_LM", r=4, target_modules=["q_proj", "v_proj"])}


@pytest.mark.parametrize("kind", ["dora", "ia3", "loha"])
def test_weight_adapters_of_other_kinds_score_as_peft_s_unmerged_model(saved, tmp_path, kind):
    reference = _save_adapter(saved, _weight_adapters()[kind], tmp_path / kind)
    policy = load_lm_policy(saved, tmp_path / kind, threads=1)
    record = lm_fixtures.records()[3]
    answers = [record.answer, STOP_ANSWER]
    expected = LMPolicy(reference, lm_fixtures.tokenizer()).engine.evaluate(record.prompt, answers).logps
    for (a, _), (b, _) in zip(policy.engine.evaluate(record.prompt, answers).logps, expected):
        assert a == pytest.approx(b, abs=1e-4)


@pytest.mark.parametrize("kind", ["PREFIX_TUNING", "PROMPT_TUNING"])
def test_prompt_learning_adapters_are_refused_naming_the_key(saved, tmp_path, kind):
    from peft import PrefixTuningConfig, PromptTuningConfig

    config = (PrefixTuningConfig if kind == "PREFIX_TUNING" else PromptTuningConfig)(task_type="CAUSAL_LM", num_virtual_tokens=4)
    _save_adapter(saved, config, tmp_path / "virtual")
    pattern = rf"virtual/adapter_config.json: key 'peft_type': {kind} learns virtual prompt tokens, which cannot be merged"
    with pytest.raises(CheckpointError, match=pattern):
        load_lm_policy(saved, tmp_path / "virtual")
    with pytest.raises(CheckpointError, match=pattern):
        check_adapter_dir(tmp_path / "virtual")  # what train --adapter and the studio check first
