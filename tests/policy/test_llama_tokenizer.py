"""A LLaMA checkpoint saved the way the public LangNav one is (Alpaca's recipe, LANGNAV_FORMAT §11):
a SentencePiece ``tokenizer.model`` and no ``tokenizer.json``, ``LlamaTokenizer`` declared, a
``[PAD]`` token added after the vocabulary (32001 there). Built in-process: a SentencePiece model
trained with LLaMA's settings (byte fallback, digits split, no normalisation, a dummy prefix)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
import sentencepiece  # noqa: E402  (a dependency: LLaMA's tokenizer.model cannot be read without it)

from core.policy.tokenizer_files import load_tokenizer  # noqa: E402
from core.policy.lm import load_lm_policy  # noqa: E402
from tests import lm_fixtures  # noqa: E402
from tests.policy.test_engine import plain_greedy, plain_logp  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[2]
LLAMA_SETTINGS = dict(model_type="bpe", byte_fallback=True, split_digits=True, normalization_rule_name="identity",
                      remove_extra_whitespaces=False, add_dummy_prefix=True, allow_whitespace_only_pieces=True,
                      unk_id=0, bos_id=1, eos_id=2, pad_id=-1, character_coverage=1.0, hard_vocab_limit=False)


def _alpaca_tokenizer(root: Path) -> int:
    """Train the SentencePiece model on the world's prompts and answers and write the tokenizer
    files as transformers 4's slow LlamaTokenizer saved them; returns the SentencePiece size."""
    corpus = root / "corpus.txt"
    corpus.write_text("\n".join(r.prompt + r.answer for r in lm_fixtures.records()), encoding="utf-8")
    sentencepiece.SentencePieceTrainer.train(input=str(corpus), model_prefix=str(root / "sp"), vocab_size=600,
                                             minloglevel=2, **LLAMA_SETTINGS)
    (root / "sp.model").rename(root / "tokenizer.model")
    for name in ("sp.vocab", "corpus.txt"):
        (root / name).unlink()
    size = sentencepiece.SentencePieceProcessor(model_file=str(root / "tokenizer.model")).get_piece_size()
    special = {"bos_token": "<s>", "eos_token": "</s>", "unk_token": "<unk>", "pad_token": "[PAD]"}
    (root / "tokenizer_config.json").write_text(json.dumps({"tokenizer_class": "LlamaTokenizer", **special,
                                                            "add_bos_token": True, "add_eos_token": False,
                                                            "legacy": False, "model_max_length": 4096}))
    (root / "special_tokens_map.json").write_text(json.dumps(special))
    (root / "added_tokens.json").write_text(json.dumps({"[PAD]": size}))
    return size


@pytest.fixture(scope="module")
def llama_dir(tmp_path_factory) -> Path:
    from transformers import LlamaConfig, LlamaForCausalLM

    root = tmp_path_factory.mktemp("alpaca-style-llama")
    size = _alpaca_tokenizer(root)
    torch.manual_seed(0)
    config = LlamaConfig(vocab_size=size + 1, hidden_size=64, intermediate_size=128, num_hidden_layers=2,
                         num_attention_heads=4, max_position_embeddings=4096, bos_token_id=1, eos_token_id=2,
                         pad_token_id=size, tie_word_embeddings=False)
    LlamaForCausalLM(config).save_pretrained(root, safe_serialization=True)
    assert not (root / "tokenizer.json").exists()
    return root


def _reference(root: Path) -> sentencepiece.SentencePieceProcessor:
    return sentencepiece.SentencePieceProcessor(model_file=str(root / "tokenizer.model"))


def test_the_tokenizer_reads_every_prompt_as_sentencepiece_does(llama_dir):
    """transformers converts tokenizer.model into a fast tokenizer; its ids must be
    SentencePiece's own (with the BOS the prompt starts with), newlines as byte tokens, and the
    added [PAD] after the vocabulary, as the public checkpoint's vocab 32001 has it."""
    tokenizer, reference = load_tokenizer(llama_dir), _reference(llama_dir)
    assert len(tokenizer) == reference.get_piece_size() + 1
    assert tokenizer.pad_token == "[PAD]" and tokenizer.pad_token_id == reference.get_piece_size()
    assert tokenizer.eos_token == "</s>" and tokenizer.eos_token_id == reference.eos_id()
    prompts = [r.prompt for r in lm_fixtures.records()]
    assert prompts and all(tokenizer(p)["input_ids"] == [reference.bos_id()] + reference.encode(p) for p in prompts)
    assert reference.piece_to_id("<0x0A>") in tokenizer(prompts[0])["input_ids"]  # "\n" kept, as a byte token


def test_real_r2r_prompts_are_read_as_sentencepiece_does(llama_dir, r2r_dataset):
    from core.prompting import teacher_prompt

    tokenizer, reference = load_tokenizer(llama_dir), _reference(llama_dir)
    for episode, k in r2r_dataset.instructions("val_seen")[:10]:
        prompt, _ = teacher_prompt(r2r_dataset, "val_seen", episode.instr_id(k), 1)
        assert tokenizer(prompt)["input_ids"] == [reference.bos_id()] + reference.encode(prompt), episode.instr_id(k)


def test_the_engine_scores_and_generates_with_it_as_plain_passes_do(llama_dir):
    policy = load_lm_policy(llama_dir, decode="score")
    engine, model, tokenizer = policy.engine, policy.model, policy.tokenizer
    for record in lm_fixtures.records()[:6]:
        answers = [record.answer, "Stop", "a hallway with a door"]
        result = engine.evaluate(record.prompt, answers)
        ids = engine.encode_prompt(record.prompt)
        for answer, (logp, _) in zip(answers, result.logps):
            assert abs(logp - plain_logp(model, engine, ids, answer)[0]) < 1e-4, answer
        assert result.greedy_text == plain_greedy(model, tokenizer, ids)


def test_without_sentencepiece_the_error_names_the_file_and_the_packages(llama_dir):
    """Without the packages, transformers fell back to reading tokenizer.model as a tiktoken file
    and asked for tiktoken, which is not what is missing."""
    code = ("import sys; sys.modules['sentencepiece'] = None\n"
            "from core.policy.tokenizer_files import load_tokenizer\n"
            f"load_tokenizer({str(llama_dir)!r})")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert (f"{llama_dir / 'tokenizer.model'}: a SentencePiece tokenizer (LLaMA's), which needs the sentencepiece "
            "package to be read: pip install sentencepiece") in result.stderr
    assert "CheckpointError" in result.stderr and "tiktoken" not in result.stderr
