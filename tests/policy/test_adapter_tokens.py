"""An adapter trained after tokens were added to its tokenizer (``add_tokens``, then
``resize_token_embeddings``) saves the grown embedding and head (``modules_to_save``, or peft's
own ``save_embedding_layers``) and, as the recipe goes, the grown tokenizer beside it. It did not
load ("size mismatch for ...embed_tokens"); now the base's embedding is grown to the adapter's
rows before it loads, prompts are read with the adapter folder's tokenizer, and without one a
`LangNavNote` says the added tokens are never read and how to fix it."""

from __future__ import annotations

import math
import warnings

import pytest

torch = pytest.importorskip("torch")

from core.errors import LangNavNote  # noqa: E402
from core.policy.checkpoint import CheckpointError  # noqa: E402
from core.policy.lm import LMPolicy, load_lm_policy  # noqa: E402
from core.prompting import STOP_ANSWER  # noqa: E402
from tests import lm_fixtures  # noqa: E402

ADDED = ["<view>", "<heading>", "<nav>"]


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """The untrained tiny Llama (vocabulary 400) saved with its tokenizer."""
    root = tmp_path_factory.mktemp("base")
    lm_fixtures.untrained(seed=0).save_pretrained(root)
    lm_fixtures.tokenizer().save_pretrained(root)
    return root


def _grown_adapter(base, out, modules_to_save=("embed_tokens", "lm_head")):
    """A LoRA adapter of ``base`` trained (here: moved off its initialisation) after `ADDED` were
    added to the tokenizer and the embeddings resized, saved with its tokenizer as peft's recipe
    does; returns (the peft model in memory, the grown tokenizer)."""
    from peft import LoraConfig, get_peft_model
    from transformers import AutoModelForCausalLM, AutoTokenizer

    tokenizer = AutoTokenizer.from_pretrained(base)
    tokenizer.add_tokens(ADDED)
    model = AutoModelForCausalLM.from_pretrained(base)
    model.resize_token_embeddings(len(tokenizer))
    config = LoraConfig(task_type="CAUSAL_LM", r=4, target_modules=["q_proj", "v_proj"],
                        modules_to_save=list(modules_to_save) or None)
    torch.manual_seed(3)
    peft_model = get_peft_model(model, config)
    with torch.no_grad():
        for name, parameter in peft_model.named_parameters():
            if parameter.requires_grad:
                parameter.add_(0.2 * torch.randn_like(parameter))
    peft_model.save_pretrained(out)
    tokenizer.save_pretrained(out)
    return peft_model.eval(), tokenizer


def _prompt():
    record = lm_fixtures.records()[3]
    return record.prompt.replace("### Trajectory:\n", "### Trajectory:\n<view> <nav>\n"), [record.answer, STOP_ANSWER]


def test_an_adapter_saved_with_added_tokens_loads_with_its_own_tokenizer(base, tmp_path):
    reference, tokenizer = _grown_adapter(base, tmp_path / "grown")
    policy = load_lm_policy(base, tmp_path / "grown", threads=1)
    assert len(policy.tokenizer) == len(tokenizer) == 403
    assert policy.model.get_input_embeddings().weight.shape[0] == 403
    prompt, answers = _prompt()
    ids = policy.engine.encode_prompt(prompt)
    assert tokenizer.convert_tokens_to_ids("<view>") in ids and tokenizer.convert_tokens_to_ids("<nav>") in ids
    expected = LMPolicy(reference, tokenizer).engine.evaluate(prompt, answers).logps
    for (a, _), (b, _) in zip(policy.engine.evaluate(prompt, answers).logps, expected):
        assert a == pytest.approx(b, abs=1e-4)
    kept_apart = load_lm_policy(base, tmp_path / "grown", threads=1, dtype="bfloat16")  # not merged: peft's wrappers
    assert kept_apart.engine.evaluate(prompt, answers).logps[0][1] == expected[0][1]


def test_without_its_tokenizer_it_loads_and_a_note_says_the_added_tokens_are_never_read(base, tmp_path):
    """peft itself saves the grown embedding and head of a resized model (save_embedding_layers)."""
    _grown_adapter(base, tmp_path / "bare", modules_to_save=())
    for name in ("tokenizer.json", "tokenizer_config.json", "special_tokens_map.json"):
        (tmp_path / "bare" / name).unlink(missing_ok=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        policy = load_lm_policy(base, tmp_path / "bare", threads=1)
    notes = [str(w.message) for w in caught if issubclass(w.category, LangNavNote)]
    assert len(policy.tokenizer) == 400 and policy.model.get_input_embeddings().weight.shape[0] == 403
    assert len(notes) == 1 and notes[0].startswith(f"{tmp_path / 'bare' / 'adapter_model.safetensors'}: its embedding has "
                                                   "403 rows, its base's 400, so tokens were added")
    assert f"copy its files (tokenizer.json, tokenizer_config.json) into {tmp_path / 'bare'}" in notes[0]


def test_a_tokenizer_beside_the_adapter_with_more_tokens_than_its_embedding_is_refused(base, tmp_path):
    _grown_adapter(base, tmp_path / "grown")
    from transformers import AutoTokenizer

    other = AutoTokenizer.from_pretrained(tmp_path / "grown")
    other.add_tokens(["<more>", "<still more>"])

    other.save_pretrained(tmp_path / "grown")
    with pytest.raises(CheckpointError, match=r"grown: the tokenizer has 405 tokens but the model's embedding has 403"):
        load_lm_policy(base, tmp_path / "grown", threads=1)


def test_such_an_adapter_trained_further_keeps_its_tokenizer(base, tmp_path):
    """``train --adapter`` reads prompts with the adapter's tokenizer and saves it beside the new
    adapter (which would otherwise read the base's, its added tokens never occurring)."""
    from core.training.recipe import train_from_records
    from core.training.trainer import TrainConfig

    _grown_adapter(base, tmp_path / "grown")
    records = list(lm_fixtures.records())[:8]
    train_from_records(records, tmp_path / "further", TrainConfig(base=str(base), adapter=str(tmp_path / "grown"), epochs=1,
                                                                  val_fraction=0.0, threads=1))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        policy = load_lm_policy(base, tmp_path / "further", threads=1)
    assert [w for w in caught if issubclass(w.category, LangNavNote)] == []
    assert len(policy.tokenizer) == 403 and policy.tokenizer.convert_tokens_to_ids("<nav>") == 402


def _token_rows_adapter(base, out, grow):
    """A LoRA adapter of ``base`` (whose head is tied to its embedding) that also trains some rows
    of the embedding (peft's ``trainable_token_indices``): the `ADDED` tokens' rows after the
    embedding was resized for them (``grow``), else three rows the prompt reads. Returns (the peft
    model in memory, its tokenizer, the prompt, the answers)."""
    from peft import LoraConfig, get_peft_model
    from transformers import AutoModelForCausalLM, AutoTokenizer

    tokenizer = AutoTokenizer.from_pretrained(base)
    model = AutoModelForCausalLM.from_pretrained(base)
    prompt, answers = _prompt()
    if grow:
        tokenizer.add_tokens(ADDED)
        model.resize_token_embeddings(len(tokenizer), mean_resizing=False)
        rows = tokenizer.convert_tokens_to_ids(ADDED)
    else:
        rows = sorted(set(tokenizer(prompt)["input_ids"]))[5:8]
    config = LoraConfig(task_type="CAUSAL_LM", r=4, target_modules=["q_proj", "v_proj"], trainable_token_indices=rows)
    torch.manual_seed(3)
    peft_model = get_peft_model(model, config)
    with torch.no_grad():
        for parameter in peft_model.parameters():
            if parameter.requires_grad:
                parameter.add_(0.5 * torch.randn_like(parameter))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # peft: "Setting `save_embedding_layers` to `True`"
        peft_model.save_pretrained(out)
    tokenizer.save_pretrained(out)
    return peft_model.eval(), tokenizer, prompt, answers


@pytest.mark.parametrize("grow", [False, True], ids=["rows-of-the-base", "rows-of-added-tokens"])
def test_a_lora_with_trainable_token_rows_loads_merged_and_scores_as_peft_s_unmerged_model(base, tmp_path, grow):
    """With a tied head and added tokens peft saves the head's copy of the rows' delta too and, as
    it shares the embedding's, calls it unexpected while loading: no misfit (it was refused as
    'made for another model')."""
    reference, tokenizer, prompt, answers = _token_rows_adapter(base, tmp_path / "rows", grow)
    expected = LMPolicy(reference, tokenizer).engine.evaluate(prompt, answers).logps
    policy = load_lm_policy(base, tmp_path / "rows", threads=1)
    assert not hasattr(policy.model, "peft_config")  # merged
    for (a, n), (b, m) in zip(policy.engine.evaluate(prompt, answers).logps, expected):
        assert a == pytest.approx(b, abs=1e-4) and n == m
    base_only = load_lm_policy(base, threads=1) if not grow else None
    if base_only is not None:  # the rows' delta changes the scores: it was loaded, not dropped
        assert abs(base_only.engine.evaluate(prompt, answers).logps[0][0] - expected[0][0]) > 1e-3


def test_a_lora_with_trainable_token_rows_loads_unmerged_and_trains_further(base, tmp_path):
    """Kept apart (half precision; ``train --adapter``) the input embedding is peft's
    TrainableTokensWrapper, which has a ``weight`` but no ``num_embeddings``: the vocabulary
    check and the trainer's head check failed with an AttributeError."""
    from core.training.recipe import train_from_records
    from core.training.trainer import TrainConfig

    _, tokenizer, prompt, answers = _token_rows_adapter(base, tmp_path / "rows", grow=True)
    half = load_lm_policy(base, tmp_path / "rows", threads=1, dtype="bfloat16")
    assert hasattr(half.model, "peft_config") and len(half.tokenizer) == len(tokenizer) == 403
    assert all(math.isfinite(logp) for logp, _ in half.engine.evaluate(prompt, answers).logps)
    train_from_records(list(lm_fixtures.records())[:8], tmp_path / "further",
                       TrainConfig(base=str(base), adapter=str(tmp_path / "rows"), epochs=1, val_fraction=0.0, threads=1))
    further = load_lm_policy(base, tmp_path / "further", threads=1)
    assert len(further.tokenizer) == 403 and further.model.get_input_embeddings().weight.shape[0] == 403
