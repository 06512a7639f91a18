"""Loading model and adapter directories: round trip, bad directories, adapters, the default."""

from __future__ import annotations

import json
import shlex
import shutil

import pytest

torch = pytest.importorskip("torch")

from core.errors import LangNavError  # noqa: E402
from core.policy import lm as lm_module  # noqa: E402
from core.policy.checkpoint import CheckpointError, read_manifest  # noqa: E402
from core.policy.weights_identity import base_fingerprint
from core.policy.factory import make_policy  # noqa: E402
from core.policy.lm import LMPolicy, load_lm_policy  # noqa: E402
from core.prompting import STOP_ANSWER  # noqa: E402
from tests import lm_fixtures  # noqa: E402


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """The trained tiny model saved in HF format (safetensors + tokenizer.json)."""
    return lm_fixtures.save_trained(tmp_path_factory.mktemp("model"))


def _scores(policy, record):
    return policy.engine.evaluate(record.prompt, [record.answer, STOP_ANSWER]).logps


def test_save_load_round_trip_gives_the_same_scores(saved):
    assert (saved / "model.safetensors").is_file() and (saved / "tokenizer.json").is_file()
    loaded = load_lm_policy(saved, decode="score")
    memory = LMPolicy(lm_fixtures.trained(), lm_fixtures.tokenizer())
    for record in lm_fixtures.records()[:6]:
        for (a, _), (b, _) in zip(_scores(loaded, record), _scores(memory, record)):
            assert a == pytest.approx(b, abs=1e-5)
    assert loaded.describe()["decode"] == "score" and loaded.describe()["context"] == 4096


def _copy_without(saved, tmp_path, *names):
    target = tmp_path / "broken"
    shutil.copytree(saved, target)
    for name in names:
        (target / name).unlink()
    return target


def test_missing_weights_tokenizer_or_config_are_clear_errors(saved, tmp_path):
    with pytest.raises(CheckpointError, match="model directory not found"):
        load_lm_policy(tmp_path / "nowhere")
    no_weights = _copy_without(saved, tmp_path, "model.safetensors")
    with pytest.raises(CheckpointError, match="no weights"):
        load_lm_policy(no_weights)
    shutil.rmtree(no_weights)
    no_tokenizer = _copy_without(saved, tmp_path, "tokenizer.json")
    with pytest.raises(CheckpointError, match="no tokenizer"):
        load_lm_policy(no_tokenizer)
    shutil.rmtree(no_tokenizer)
    with pytest.raises(CheckpointError, match="no config.json"):
        load_lm_policy(_copy_without(saved, tmp_path, "config.json"))


def test_corrupt_weights_a_config_that_does_not_fit_and_broken_json_are_clear_errors(saved, tmp_path):
    truncated = _copy_without(saved, tmp_path)
    weights = (truncated / "model.safetensors").read_bytes()
    (truncated / "model.safetensors").write_bytes(weights[:1000])
    with pytest.raises(CheckpointError, match=r"broken: the weights cannot be read \(.*\): a truncated or corrupt"):
        load_lm_policy(truncated)
    (truncated / "model.safetensors").write_bytes(weights)
    config = json.loads((truncated / "config.json").read_text())
    (truncated / "config.json").write_text(json.dumps({**config, "intermediate_size": 2 * config["intermediate_size"]}))
    wider = [2 * config["intermediate_size"], config["hidden_size"]]
    with pytest.raises(CheckpointError, match=(r"config.json does not match the weights: model.layers.0.mlp.\w+_proj.weight "
                                               r"is \[.*\] in model.safetensors but \[.*\] by config.json")) as found:
        load_lm_policy(truncated)
    assert str(wider) in str(found.value) or str(wider[::-1]) in str(found.value)
    (truncated / "config.json").write_text(json.dumps({**config, "model_type": "foobar", "architectures": ["FooBarForCausalLM"]}))
    with pytest.raises(CheckpointError, match=r"broken/config.json: model_type 'foobar' is not a causal LM architecture "
                                              r"transformers [0-9.]+ knows") as unknown:
        load_lm_policy(truncated)
    assert "\n" not in str(unknown.value) and "pip install" not in str(unknown.value)  # one line, no upgrade advice
    remote = {"AutoConfig": "configuration_foobar.FooBarConfig", "AutoModelForCausalLM": "modeling_foobar.FooBarForCausalLM"}
    (truncated / "config.json").write_text(json.dumps({**config, "model_type": "foobar", "auto_map": remote}))
    with pytest.raises(CheckpointError, match=r"broken/config.json: model_type 'foobar' is not a causal LM architecture "
                                              r"transformers [0-9.]+ knows: key 'auto_map' names the model's own code "
                                              r"\(modeling_foobar.FooBarForCausalLM\), which would need trust_remote_code"):
        load_lm_policy(truncated)  # a trust_remote_code model: what it needs, not a list of architectures
    (truncated / "config.json").write_text(json.dumps({**config, "model_type": "gpt2", "architectures": ["GPT2LMHeadModel"],
                                                      "n_embd": config["hidden_size"], "n_layer": 1, "n_head": 2}))
    with pytest.raises(CheckpointError, match=r"config.json \(model_type 'gpt2'\) does not match the weights: \d+ tensor\(s\) "
                                              r"of the architecture missing .*unused .*partly random"):
        load_lm_policy(truncated)  # another known architecture: not loaded half random
    (truncated / "config.json").write_text('{"model_type": "llama",')
    with pytest.raises(CheckpointError, match=r"broken/config.json: not valid JSON"):
        load_lm_policy(truncated)
    with pytest.raises(CheckpointError, match="adapter directory not found"):
        load_lm_policy(saved, tmp_path / "no-adapter")


def test_a_known_model_type_with_an_auto_map_says_its_code_is_not_run_and_which_class_loads(saved, tmp_path, capsys):
    """A config.json of a known model_type that also names its own code in ``auto_map`` (remote
    code, never run) loaded as transformers' built-in class without a word; now a `LangNavNote`
    says so, and the CLI shows it as one ``note:`` line."""
    from app.errors import run_reporting_errors
    from core.errors import LangNavNote

    remote = _copy_without(saved, tmp_path)
    config = json.loads((remote / "config.json").read_text())
    auto_map = {"AutoConfig": "configuration_mine.MyConfig", "AutoModelForCausalLM": "modeling_mine.MyLlamaForCausalLM"}
    (remote / "config.json").write_text(json.dumps({**config, "auto_map": auto_map}))
    said = (r"broken/config.json: key 'auto_map' names the model's own code \(modeling_mine.MyLlamaForCausalLM\), which is "
            r"not run \(trust_remote_code=False\): it loads as transformers' built-in LlamaForCausalLM \(model_type 'llama'\)")
    with pytest.warns(LangNavNote, match=said):
        assert load_lm_policy(remote, threads=1).model.__class__.__name__ == "LlamaForCausalLM"
    assert run_reporting_errors(lambda: load_lm_policy(remote, threads=1) and 0) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note: ")]
    assert len(notes) == 1 and "modeling_mine.MyLlamaForCausalLM" in notes[0]


def test_pickle_only_checkpoint_is_refused_with_the_conversion_recipe(saved, tmp_path):
    target = _copy_without(saved, tmp_path, "model.safetensors")
    torch.save(lm_fixtures.trained().state_dict(), target / "pytorch_model.bin")
    with pytest.raises(CheckpointError, match=r"only pickle weights \(pytorch_model.bin\).*safe_serialization=True"):
        load_lm_policy(target)


def test_pickle_weights_larger_than_the_memory_left_get_a_conversion_that_fits(saved, tmp_path, monkeypatch):
    """The recipe loaded the whole model in its own precision: for a float32 LLaMA-2-7B (27 GB
    of .bin shards, as 2023 finetunes were saved) on a 24 GiB machine it could not run."""
    import core.policy.precision as precision

    target = _copy_without(saved, tmp_path, "model.safetensors")
    torch.save(lm_fixtures.trained().state_dict(), target / "pytorch_model.bin")
    monkeypatch.setattr(precision, "available_memory", lambda: (target / "pytorch_model.bin").stat().st_size - 1)
    with pytest.raises(CheckpointError, match=r"more than the 0.0 GiB of memory available, so in bfloat16 into another "
                                              r"folder: .*dtype=torch.bfloat16\).save_pretrained\(OUT\)"):
        load_lm_policy(target)


def _adapter(base_model, out, seed=0):
    """A LoRA adapter with non-zero (random) weights so that it changes the model."""
    from peft import LoraConfig, get_peft_model

    torch.manual_seed(seed)
    peft_model = get_peft_model(base_model, LoraConfig(r=4, lora_alpha=8, target_modules="all-linear", task_type="CAUSAL_LM"))
    with torch.no_grad():
        for name, parameter in peft_model.named_parameters():
            if "lora_B" in name:
                parameter.normal_(0, 0.2)
    peft_model.save_pretrained(out)
    return peft_model


def test_adapter_loads_onto_its_base_and_changes_the_scores(saved, tmp_path):
    from transformers import AutoModelForCausalLM

    reference = _adapter(AutoModelForCausalLM.from_pretrained(saved), tmp_path / "adapter").eval()
    adapted = load_lm_policy(saved, tmp_path / "adapter")
    plain = load_lm_policy(saved)
    record = lm_fixtures.records()[3]
    with_adapter, without = _scores(adapted, record), _scores(plain, record)
    assert abs(with_adapter[0][0] - without[0][0]) > 1e-3
    expected = LMPolicy(reference, lm_fixtures.tokenizer()).engine.evaluate(record.prompt, [record.answer, STOP_ANSWER]).logps
    for (a, _), (b, _) in zip(with_adapter, expected):
        assert a == pytest.approx(b, abs=1e-4)


def test_adapter_for_another_base_is_refused(saved, tmp_path):
    other = lm_fixtures.untrained(seed=5, preset="small")  # hidden 128, not 32: shapes differ
    _adapter(other, tmp_path / "foreign")
    with pytest.raises(CheckpointError, match=r"adapter does not fit the base model .*: Error\(s\) in loading state_dict "
                                              r"for PeftModelForCausalLM: size mismatch for .*lora_A.*torch.Size"):
        load_lm_policy(saved, tmp_path / "foreign")  # one line, naming the first tensor whose shape differs
    with pytest.raises(CheckpointError, match="no adapter_config.json"):
        load_lm_policy(saved, tmp_path)
    # same shapes, but our manifest says it was trained on other weights
    from transformers import AutoModelForCausalLM

    _adapter(AutoModelForCausalLM.from_pretrained(saved), tmp_path / "stale")
    (tmp_path / "stale" / "manifest.json").write_text(json.dumps({"base_fingerprint": "0" * 64}))
    with pytest.raises(CheckpointError, match="trained for another base model"):
        load_lm_policy(saved, tmp_path / "stale")
    (tmp_path / "stale" / "manifest.json").write_text(json.dumps({"base_fingerprint": base_fingerprint(saved)}))
    assert load_lm_policy(saved, tmp_path / "stale").name == "lm"
    # another tool's adapter (no manifest) made on a same-shaped twin with other weights: its config names the twin
    import torch

    twin = AutoModelForCausalLM.from_pretrained(saved)
    with torch.no_grad():
        next(twin.parameters()).add_(0.5)
    twin.save_pretrained(tmp_path / "twin")
    for name in ("tokenizer.json", "tokenizer_config.json", "special_tokens_map.json"):
        if (saved / name).is_file():
            shutil.copy(saved / name, tmp_path / "twin" / name)
    _adapter(AutoModelForCausalLM.from_pretrained(tmp_path / "twin"), tmp_path / "twins")
    with pytest.raises(CheckpointError, match=r"names its base model .*twin, whose weights differ from .*: the adapter was made"):
        load_lm_policy(saved, tmp_path / "twins")
    assert load_lm_policy(tmp_path / "twin", tmp_path / "twins").name == "lm"  # on its own base it loads


def test_an_adapter_named_for_its_base_saved_again_in_bfloat16_says_how_to_point_it_there(saved, tmp_path):
    """A base saved again in another precision (the conversion recipe's bfloat16 copy) has other
    weights files: the adapter is refused, and the message says which key to set if it is the
    same model; set so, it loads."""
    from transformers import AutoModelForCausalLM

    _adapter(AutoModelForCausalLM.from_pretrained(saved), tmp_path / "adapter")
    copy = tmp_path / "bf16"
    AutoModelForCausalLM.from_pretrained(saved, dtype=torch.bfloat16).save_pretrained(copy)
    for name in ("tokenizer.json", "tokenizer_config.json", "special_tokens_map.json"):
        if (saved / name).is_file():
            shutil.copy(saved / name, copy / name)
    with pytest.raises(CheckpointError, match=rf"the adapter was made for another model \(if .*bf16 holds that model saved "
                                              rf"again, .* set key 'base_model_name_or_path' to '{copy.resolve()}'\)"):
        load_lm_policy(copy, tmp_path / "adapter")
    config = json.loads((tmp_path / "adapter" / "adapter_config.json").read_text())
    (tmp_path / "adapter" / "adapter_config.json").write_text(json.dumps({**config, "base_model_name_or_path": str(copy.resolve())}))
    assert load_lm_policy(copy, tmp_path / "adapter").dtype == "bfloat16"


def test_a_tokenizer_of_another_model_an_encoder_and_an_adapter_without_weights_are_refused(saved, tmp_path):
    from transformers import BertConfig, BertLMHeadModel, GPT2Config, GPT2LMHeadModel

    tokens = len(lm_fixtures.tokenizer())
    small = tmp_path / "small_vocab"
    GPT2LMHeadModel(GPT2Config(vocab_size=100, n_layer=1, n_head=2, n_embd=16)).save_pretrained(small)
    lm_fixtures.tokenizer().save_pretrained(small)
    with pytest.raises(CheckpointError, match=rf"small_vocab: the tokenizer has {tokens} tokens but the model's embedding "
                                              r"has 100 \(config.json vocab_size\)"):
        load_lm_policy(small)  # an index error mid-prompt before
    encoder = tmp_path / "bert"
    BertLMHeadModel(BertConfig(vocab_size=tokens, hidden_size=16, num_hidden_layers=1, num_attention_heads=2,
                               intermediate_size=32)).save_pretrained(encoder)
    lm_fixtures.tokenizer().save_pretrained(encoder)
    with pytest.raises(CheckpointError, match=r"bert/config.json: the model attends to later tokens: it is not a causal LM"):
        load_lm_policy(encoder)  # it "navigated" before, reading the prompt both ways
    from transformers import AutoModelForCausalLM

    _adapter(AutoModelForCausalLM.from_pretrained(saved), tmp_path / "adapter")
    (tmp_path / "adapter" / "adapter_model.safetensors").rename(tmp_path / "adapter" / "kept.safetensors")
    with pytest.raises(CheckpointError, match=r"adapter: no adapter weights \(adapter_model.safetensors\)"):
        load_lm_policy(saved, tmp_path / "adapter")  # "None: None" before
    (tmp_path / "adapter" / "adapter_model.bin").write_bytes(b"pickle")
    with pytest.raises(CheckpointError, match=r"only pickle weights \(adapter_model.bin\)"):
        load_lm_policy(saved, tmp_path / "adapter")
    with pytest.raises(CheckpointError, match=r"no config.json: not a Hugging Face model directory: it is a PEFT adapter "
                                              r"\(pass it as --adapter, with its base as --model\)"):
        load_lm_policy(tmp_path / "adapter")
    with pytest.raises(CheckpointError, match=r"model.safetensors: a file, not a model directory"):
        load_lm_policy(saved / "model.safetensors")


def test_default_model_dir_missing_says_how_to_train_it(monkeypatch, tmp_path):
    monkeypatch.setattr(lm_module, "default_model_dir", lambda: tmp_path / "default_model")
    with pytest.raises(LangNavError, match="no default model at .*langnav train"):
        load_lm_policy()
    with pytest.raises(LangNavError, match="no default model"):
        make_policy("lm", dataset=None)


def test_default_model_command_is_the_shipped_recipe_written_where_it_is_looked_for(monkeypatch, tmp_path):
    """The command the missing-model error gives trains the shipped checkpoint (the flags of its
    manifest's command, less where it ran) into the folder the default is read from."""
    shipped = shlex.split(read_manifest(lm_module.default_model_dir())["command"])
    monkeypatch.setattr(lm_module, "default_model_dir", lambda: tmp_path / "default_model")
    with pytest.raises(LangNavError) as raised:
        load_lm_policy()
    told = shlex.split(str(raised.value).split("&& ", 1)[1])

    def flags(argv: list[str]) -> dict[str, str]:
        pairs = dict(zip(argv[2::2], argv[3::2]))
        return {k: v for k, v in pairs.items() if k not in ("--data", "--out", "--json")}

    assert told[:2] == shipped[:2] == ["langnav", "train"]
    assert flags(told) == flags(shipped[:-1] if shipped[-1] == "--json" else shipped)
    assert told[told.index("--out") + 1] == str(tmp_path / "default_model")


def test_factory_builds_lm_and_rejects_lm_options_for_baselines(saved):
    dataset = lm_fixtures.world().dataset()
    assert make_policy("lm", dataset, model_dir=saved, decode="score").decode == "score"
    assert make_policy("random", dataset).name == "random"
    with pytest.raises(LangNavError, match="apply to --policy lm only"):
        make_policy("shortest", dataset, model_dir=saved)
    with pytest.raises(LangNavError, match="decode='beam'"):
        make_policy("lm", dataset, model_dir=saved, decode="beam")


def test_trained_object_details_reads_the_adapter_manifest_first_then_the_base(tmp_path):
    from core.policy.checkpoint import trained_object_details
    from core.prompting.template import PromptOptions

    base, adapter, bare = tmp_path / "base", tmp_path / "adapter", tmp_path / "bare"
    for root, data in ((base, {"objects": True}), (adapter, {"correction_set": "x"}), (bare, None)):
        root.mkdir()
        if data is not None:
            (root / "manifest.json").write_text(json.dumps({"data": data}))
    assert trained_object_details(base) is True
    assert trained_object_details(base, adapter) is True  # the adapter does not say: its base does
    (adapter / "manifest.json").write_text(json.dumps({"data": {"objects": False}}))
    assert trained_object_details(base, adapter) is False
    assert trained_object_details(bare) is None
    for data, key in ((None, "key 'data': expected an object, got null"), ({"objects": "yes"}, "key 'data.objects'")):
        (bare / "manifest.json").write_text(json.dumps({"data": data}))  # hand-edited: an error naming file and key
        with pytest.raises(CheckpointError, match=f"manifest.json.*{key}"):
            trained_object_details(bare)
    options = PromptOptions(object_details=True, object_fields=("obj_class",))
    assert PromptOptions.from_dict(options.as_dict()) == options and PromptOptions.from_dict(None) == PromptOptions()


def test_the_lm_policy_carries_the_prompt_layout_its_manifest_says_it_was_trained_with(saved, tmp_path):
    """`load_lm_policy` reads ``data.objects`` (as `langnav eval` does), so `run_rollouts` lays
    out prompts as the model was trained without being told; ``describe()`` says which."""
    from core.prompting.template import PromptOptions

    assert load_lm_policy(saved).prompt_options == PromptOptions()  # no manifest: the default
    target = tmp_path / "objects"
    shutil.copytree(saved, target)
    (target / "manifest.json").write_text(json.dumps({"data": {"objects": True}}))
    policy = load_lm_policy(target)
    assert policy.prompt_options == PromptOptions(object_details=True)
    assert policy.with_decode("score").prompt_options == policy.prompt_options
    assert policy.describe()["prompt_options"]["object_details"] is True


@pytest.mark.parametrize("threads", [0, -2, True, 1.5])
def test_threads_below_one_or_not_a_number_are_refused_before_loading(saved, threads):
    """``threads`` 0 has no meaning (torch's own count is ``None``, the size rule): a
    `ConfigError` naming it, before any weights load, and torch's thread count left as it was."""
    from core.errors import ConfigError

    before = torch.get_num_threads()
    with pytest.raises(ConfigError, match=r"^threads=.*: at least 1 CPU thread"):
        load_lm_policy(saved, threads=threads)
    with pytest.raises(ConfigError, match="at least 1 CPU thread"):
        LMPolicy(lm_fixtures.trained(), lm_fixtures.tokenizer(), threads=threads)
    assert torch.get_num_threads() == before
