"""Adapters from other tools name their base by a hub id (``meta-llama/Llama-2-7b-hf``), which
cannot be compared with a local base's weights offline: what can be compared is. The adapter's
tensors must each have a module of that name in the base, and every module its config targets
must get its weights (peft only warned, and the adapter then computed something else than it
learnt); shapes were checked already. The base's name, where its config.json or folder gives
one, is compared with the hub id, and a `LangNavNote` says when the base cannot be checked."""

from __future__ import annotations

import json
import shutil
import warnings

import pytest

torch = pytest.importorskip("torch")

from core.errors import LangNavNote  # noqa: E402
from core.policy.checkpoint import CheckpointError  # noqa: E402
from core.policy.lm import load_lm_policy  # noqa: E402
from tests import lm_fixtures  # noqa: E402

HUB_ID = "meta-llama/Llama-2-7b-hf"


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """The untrained tiny Llama (2 layers, hidden 32) saved with its tokenizer."""
    root = tmp_path_factory.mktemp("base") / "tiny-llama"
    lm_fixtures.untrained(seed=0).save_pretrained(root)
    lm_fixtures.tokenizer().save_pretrained(root)
    return root


def _hub_adapter(model, out, target_modules=("q_proj", "v_proj")):
    """A LoRA adapter of ``model`` saved in ``out`` (its lora_B moved off zero), its config naming
    its base by `HUB_ID` as an adapter downloaded from the hub does."""
    from peft import LoraConfig, get_peft_model

    peft_model = get_peft_model(model, LoraConfig(task_type="CAUSAL_LM", r=4, target_modules=list(target_modules)))
    with torch.no_grad():
        for name, parameter in peft_model.named_parameters():
            if "lora_B" in name:
                parameter.normal_(0, 0.2)
    peft_model.save_pretrained(out)
    config = json.loads((out / "adapter_config.json").read_text())
    (out / "adapter_config.json").write_text(json.dumps({**config, "base_model_name_or_path": HUB_ID}))
    return out


def _notes(load):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = load()
    return result, [str(w.message) for w in caught if issubclass(w.category, LangNavNote)]


def test_an_adapter_for_a_deeper_model_of_the_same_width_is_refused(base, tmp_path):
    """Made on a 4-layer twin (the same shapes per layer), its layers 2 and 3 have no module in the
    2-layer base: it loaded with peft's warning and half its update thrown away."""
    from transformers import LlamaForCausalLM

    torch.manual_seed(2)
    deeper = LlamaForCausalLM(type(lm_fixtures.untrained().config)(**{**lm_fixtures.untrained().config.to_dict(),
                                                                      "num_hidden_layers": 4}))
    adapter = _hub_adapter(deeper, tmp_path / "deeper")
    with pytest.raises(CheckpointError, match=r"deeper: adapter does not fit the base model .*tiny-llama: 8 tensor\(s\) in "
                                              r"adapter_model.safetensors have no module of that name in the base \(e.g. "
                                              r"base_model.model.model.layers.2.self_attn.q_proj.lora_A.weight\): it was made "
                                              r"for another model"):
        load_lm_policy(base, adapter, threads=1)


def test_an_adapter_whose_weights_miss_modules_its_config_targets_is_refused(base, tmp_path):
    """Its tensors name k_proj where its config targets q_proj (renamed keys): q_proj's LoRA
    kept its initialisation (no update at all) and the adapter loaded with peft's warning."""
    import safetensors.torch

    adapter = _hub_adapter(lm_fixtures.untrained(seed=0), tmp_path / "renamed", target_modules=("q_proj",))
    weights = adapter / "adapter_model.safetensors"
    tensors = safetensors.torch.load_file(weights)
    safetensors.torch.save_file({k.replace("q_proj", "k_proj"): v for k, v in tensors.items()}, weights)
    with pytest.raises(CheckpointError, match=r"renamed: adapter does not fit .*: 4 tensor\(s\) the base's targeted modules "
                                              r"expect are not in adapter_model.safetensors \(e.g. .*q_proj.lora_A.*\); 4 "
                                              r"tensor\(s\) in adapter_model.safetensors have no module"):
        load_lm_policy(base, adapter, threads=1)


def test_a_hub_named_adapter_that_fits_loads_with_a_note_unless_the_base_bears_that_name(base, tmp_path):
    adapter = _hub_adapter(lm_fixtures.untrained(seed=0), tmp_path / "fits")
    policy, notes = _notes(lambda: load_lm_policy(base, adapter, threads=1))
    assert policy.adapter_dir == str(adapter)
    assert len(notes) == 1 and notes[0] == (
        f"{adapter / 'adapter_config.json'}: key 'base_model_name_or_path' names '{HUB_ID}', which is not a model folder on "
        f"this machine, so the adapter cannot be checked to be made for {base}'s weights: only that its tensors fit the "
        f"base's modules and shapes is; if it is that model, set the key to '{base.resolve()}' and it is checked")
    said = shutil.copytree(base, tmp_path / "saved-from")  # an older save whose config.json names where it came from
    config = json.loads((said / "config.json").read_text())
    (said / "config.json").write_text(json.dumps({**config, "_name_or_path": "lmsys/vicuna-7b-v1.5"}))
    _, notes = _notes(lambda: load_lm_policy(said, adapter, threads=1))
    assert len(notes) == 1 and "says that base was saved from 'lmsys/vicuna-7b-v1.5' (key '_name_or_path')" in notes[0]
    (said / "config.json").write_text(json.dumps({**config, "_name_or_path": "NousResearch/Llama-2-7b-hf"}))
    assert _notes(lambda: load_lm_policy(said, adapter, threads=1))[1] == []  # the same model's name
    named = shutil.copytree(base, tmp_path / "Llama-2-7b-hf")
    assert _notes(lambda: load_lm_policy(named, adapter, threads=1))[1] == []  # the folder bears its name
    config = json.loads((adapter / "adapter_config.json").read_text())
    (adapter / "adapter_config.json").write_text(json.dumps({**config, "base_model_name_or_path": str(base.resolve())}))
    assert _notes(lambda: load_lm_policy(base, adapter, threads=1))[1] == []  # pointed at its base: checked, nothing to say
