"""A tokenizer that closes every text with its end-of-sequence token (a LLaMA tokenizer_config.json
with ``add_eos_token`` true, as some finetuning recipes save it; a tokenizer.json post-processor
``<s> $A </s>``) reads prompts as one that writes only BOS does: ``</s>`` never stands between
``You chose:\\n`` and the answer, at inference, in training or in token attributions."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from core.counterfactual.attribution import token_attributions  # noqa: E402
from core.policy.engine import DecisionEngine  # noqa: E402
from core.policy.lm import LMPolicy, load_lm_policy  # noqa: E402
from core.policy.tokens import appended_specials  # noqa: E402
from core.training.sequences import build_sequences  # noqa: E402
from tests import lm_fixtures  # noqa: E402
from tests.counterfactual.test_attribution import context  # noqa: E402,F401  (fixture)
from tests.policy.test_engine import plain_logp  # noqa: E402
from tests.policy.test_llama_tokenizer import llama_dir  # noqa: E402,F401  (fixture)


def _closing_tokenizer(root: Path):
    """`lm_fixtures.tokenizer` saved, its tokenizer.json post-processor made ``<s> $A </s>``."""
    from transformers import PreTrainedTokenizerFast

    tokenizer = lm_fixtures.tokenizer()
    tokenizer.save_pretrained(root)
    data = json.loads((root / "tokenizer.json").read_text(encoding="utf-8"))
    bos, eos = tokenizer.bos_token, tokenizer.eos_token
    specials = {t: {"id": t, "ids": [tokenizer.convert_tokens_to_ids(t)], "tokens": [t]} for t in (bos, eos)}
    data["post_processor"] = {"type": "TemplateProcessing", "special_tokens": specials,
                              "single": [{"SpecialToken": {"id": bos, "type_id": 0}}, {"Sequence": {"id": "A", "type_id": 0}},
                                         {"SpecialToken": {"id": eos, "type_id": 0}}],
                              "pair": [{"Sequence": {"id": "A", "type_id": 0}}, {"Sequence": {"id": "B", "type_id": 0}}]}
    (root / "tokenizer.json").write_text(json.dumps(data), encoding="utf-8")
    closing = PreTrainedTokenizerFast.from_pretrained(str(root))
    assert closing("a view")["input_ids"][-1] == closing.eos_token_id  # the tokenizer does close texts
    return closing


def test_a_closing_tokenizer_json_reads_prompts_and_trains_as_a_bos_only_one(tmp_path):
    plain, closing = lm_fixtures.tokenizer(), _closing_tokenizer(tmp_path)
    assert (appended_specials(plain), appended_specials(closing)) == (0, 1)
    model = lm_fixtures.untrained()
    ours, theirs = DecisionEngine(model, plain), DecisionEngine(model, closing)
    record = lm_fixtures.records()[1]
    assert theirs.encode_prompt(record.prompt) == ours.encode_prompt(record.prompt)
    answers = [record.answer, "stop"]
    assert theirs.evaluate(record.prompt, answers).logps == ours.evaluate(record.prompt, answers).logps
    records = lm_fixtures.records()[:12]
    assert build_sequences(records, closing) == build_sequences(records, plain)  # packed alike, no </s> mid-run


def test_a_llama_tokenizer_with_add_eos_token_scores_as_plain_passes_over_bos_and_the_prompt(llama_dir, tmp_path):  # noqa: F811
    import shutil

    closing = tmp_path / "add-eos"
    shutil.copytree(llama_dir, closing)
    config = json.loads((closing / "tokenizer_config.json").read_text(encoding="utf-8"))
    (closing / "tokenizer_config.json").write_text(json.dumps({**config, "add_eos_token": True}), encoding="utf-8")
    policy, reference = load_lm_policy(closing, threads=1), load_lm_policy(llama_dir, threads=1)
    record = lm_fixtures.records()[2]
    ids = policy.engine.encode_prompt(record.prompt)
    assert ids == reference.engine.encode_prompt(record.prompt) and ids[0] == 1 and ids[-1] != 2
    result = policy.engine.evaluate(record.prompt, [record.answer])
    assert result.logps[0][0] == pytest.approx(plain_logp(policy.model, policy.engine, ids, record.answer)[0], abs=1e-4)


def test_token_attributions_read_the_prompt_without_the_appended_end(context, tmp_path):  # noqa: F811
    world, ctx = context
    model = lm_fixtures.untrained()
    ours = LMPolicy(model, lm_fixtures.tokenizer(), decode="score")
    theirs = LMPolicy(model, _closing_tokenizer(tmp_path), decode="score")
    a, b = (token_attributions(p, ctx, candidate=0, method="input_x_gradient") for p in (ours, theirs))
    assert b.target == pytest.approx(a.target, abs=1e-5)
    assert b.pieces == a.pieces


def test_a_tokenizer_s_shorter_model_max_length_raises_no_indexing_error_warning(tmp_path):
    """The model's config gives the context (4096 here); a tokenizer_config.json whose
    ``model_max_length`` is shorter made transformers print, on every first long prompt, that
    running it "will result in indexing errors", which the engine's context rule contradicts."""
    import logging

    from transformers import PreTrainedTokenizerFast
    from transformers.utils import logging as hf_logging

    lm_fixtures.tokenizer().save_pretrained(tmp_path)
    config = json.loads((tmp_path / "tokenizer_config.json").read_text(encoding="utf-8"))
    (tmp_path / "tokenizer_config.json").write_text(json.dumps({**config, "model_max_length": 16}), encoding="utf-8")
    short = PreTrainedTokenizerFast.from_pretrained(str(tmp_path))
    engine = DecisionEngine(lm_fixtures.untrained(), short)
    record = lm_fixtures.records()[1]
    heard: list[str] = []
    handler = logging.Handler()
    handler.emit = lambda entry: heard.append(entry.getMessage())
    logger, verbosity = logging.getLogger("transformers"), hf_logging.get_verbosity()
    logger.addHandler(handler)
    hf_logging.set_verbosity_warning()  # as a command runs (other tests may have left it quieter)
    try:
        assert engine.context == 4096 and len(engine.encode_prompt(record.prompt)) > 16
        engine.evaluate(record.prompt, [record.answer])
        build_sequences(lm_fixtures.records()[:3], short)
        assert not [m for m in heard if "indexing errors" in m]
        short(record.prompt)  # the tokenizer on its own does warn
        assert [m for m in heard if "indexing errors" in m]
    finally:
        logger.removeHandler(handler)
        hf_logging.set_verbosity(verbosity)
