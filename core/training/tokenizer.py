"""A byte-level BPE tokenizer trained on the demonstration corpus (HF ``tokenizers``).

Saved as ``tokenizer.json`` plus ``tokenizer_config.json`` so that
``AutoTokenizer.from_pretrained(dir)`` returns a transformers fast tokenizer. Special tokens:
``<pad>`` (0), ``<s>`` (1, prepended to every encoded prompt), ``</s>`` (2, end of an answer).
Pre-tokenisation splits at newlines only (each ``\n`` its own piece), so merges may span words
within a line (up to ``max_token_length`` characters: a direction phrase or a caption becomes a
few tokens — about half the tokens of word-level BPE on LangNav prompts). A caption is a line both
in the panorama and as the answer, so it is tokenised the same in both places, and a prompt's
tokens followed by an answer's equal the tokens of the joined text (the packed training
sequences and the decision engine rely on it).
"""

from __future__ import annotations

from typing import Any, Iterable

from core.errors import ConfigError

PAD, BOS, EOS = "<pad>", "<s>", "</s>"
SPECIAL_TOKENS = (PAD, BOS, EOS)


def check_tokenizer_settings(vocab_size: int, max_token_length: int) -> None:
    """`ConfigError` for a vocabulary smaller than the 256 bytes + special tokens, or a longest
    token under one character (``tokenizers`` takes 0 silently and still merges byte pairs)."""
    if vocab_size < 256 + len(SPECIAL_TOKENS):
        raise ConfigError("vocab_size", vocab_size, f"at least {256 + len(SPECIAL_TOKENS)} (the 256 bytes + special tokens)")
    if max_token_length < 1:
        raise ConfigError("max_token_length", max_token_length, "at least 1 character")


def train_tokenizer(texts: Iterable[str], vocab_size: int = 4096, min_frequency: int = 2, max_token_length: int = 16) -> Any:
    """Train a byte-level BPE on ``texts`` (merges within lines); returns a transformers fast
    tokenizer. The vocabulary may come out smaller than ``vocab_size`` on a small corpus."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers

    check_tokenizer_settings(vocab_size, max_token_length)
    tokenizer = Tokenizer(models.BPE())
    tokenizer.pre_tokenizer = pre_tokenizers.Sequence([
        pre_tokenizers.Split("\n", "isolated"), pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False)])
    tokenizer.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size, min_frequency=min_frequency, special_tokens=list(SPECIAL_TOKENS),
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False, max_token_length=max_token_length,
    )
    tokenizer.train_from_iterator(texts, trainer=trainer)
    bos = tokenizer.token_to_id(BOS)
    tokenizer.post_processor = processors.TemplateProcessing(single=f"{BOS} $A", pair=f"{BOS} $A $B", special_tokens=[(BOS, bos)])
    return wrap_tokenizer(tokenizer)


def wrap_tokenizer(tokenizer: Any) -> Any:
    """A `tokenizers.Tokenizer` as a transformers fast tokenizer with our special tokens."""
    from transformers import PreTrainedTokenizerFast

    return PreTrainedTokenizerFast(tokenizer_object=tokenizer, bos_token=BOS, eos_token=EOS, pad_token=PAD,
                                   clean_up_tokenization_spaces=False)
