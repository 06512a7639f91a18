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
from core.policy.tokens import appended_specials, special_texts  # noqa: E402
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


def test_special_texts_are_the_tokenizer_s_own_and_a_caption_holding_one_is_noted(llama_dir, synthetic_world, capsys):  # noqa: F811
    """A caption holding a special token's text is read as that token and never matched (decoding
    skips it): `warn_unmatchable` names it with the model's tokenizer; nothing without one, and
    nothing for a token the tokenizer lacks (the tiny tokenizer has no ``<unk>`` nor ``[PAD]``)."""
    from app.data import warn_unmatchable
    from core.policy.tokenizer_files import load_tokenizer

    tiny, llama = lm_fixtures.tokenizer(), load_tokenizer(llama_dir)
    assert special_texts(tiny) == ("<pad>", "</s>", "<s>") and special_texts(None) == ()
    assert {"[PAD]", "<unk>", "<s>", "</s>"} <= set(special_texts(llama))
    ids = tiny("a <pad> chair", add_special_tokens=False)["input_ids"]
    assert tiny.pad_token_id in ids and "<pad>" not in tiny.decode(ids, skip_special_tokens=True)
    path = synthetic_world.root / synthetic_world.captions_file
    captions = json.loads(path.read_text(encoding="utf-8"))
    captions["a"]["12"]["global_cap"] = "a <pad> chair"
    captions["c"]["0"]["global_cap"] = "a <unk> lamp"
    path.write_text(json.dumps(captions), encoding="utf-8")
    dataset = synthetic_world.dataset()
    assert warn_unmatchable(dataset, ["synth01"]) == 0 and capsys.readouterr().err == ""
    assert warn_unmatchable(dataset, ["synth01"], tokenizer=tiny) == 1
    assert (f"{path}: a.12.global_cap: 'a <pad> chair' holds '<pad>', the text of a special token of the model's "
            "tokenizer") in capsys.readouterr().err
    assert warn_unmatchable(dataset, ["synth01"], tokenizer=llama) == 1  # its pad token is [PAD]: '<pad>' is plain text
    assert f"{path}: c.0.global_cap: 'a <unk> lamp' holds '<unk>'" in capsys.readouterr().err
