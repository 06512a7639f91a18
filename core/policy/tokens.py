"""A prompt's token ids: one rule for the decision engine, training and token attributions.

A prompt is read with the special tokens its tokenizer writes *before* a text (LLaMA's BOS), but
never with one it writes *after* it: a tokenizer that closes every text with its end-of-sequence
token (``add_eos_token`` true in a LLaMA tokenizer_config.json, as some finetuning recipes save
it, or a tokenizer.json post-processor such as ``<s> $A </s>``) would put ``</s>`` between
``You chose:\\n`` and the answer, so every option would be scored, and the answer generated, after
the end of the text. The answer itself ends with the end-of-sequence token (the engine adds it).
A prompt longer than the tokenizer's ``model_max_length`` raises no transformers warning ("will
result in indexing errors"): the model's context (`core.policy.engine.context_length`, its
config's before the tokenizer's) and the engine's truncation rule decide what fits. Torch-free.
"""

from __future__ import annotations

from typing import Any, Sequence

PROBE = "a"  # any text: the special tokens a tokenizer adds do not depend on it


def appended_specials(tokenizer: Any) -> int:
    """How many special tokens ``tokenizer`` writes after a text's own tokens when it adds its
    special tokens (0 for most tokenizers; 1 for one that appends its end-of-sequence token)."""
    marked = list(tokenizer(PROBE, add_special_tokens=True)["input_ids"])
    plain = list(tokenizer(PROBE, add_special_tokens=False)["input_ids"])
    for start in range(len(marked) - len(plain) + 1):
        if marked[start:start + len(plain)] == plain:
            return len(marked) - start - len(plain)
    return 0


def prompt_ids(tokenizer: Any, prompts: Sequence[str], appended: int | None = None) -> list[list[int]]:
    """Each prompt's token ids with the tokenizer's leading special tokens and without the ones it
    appends (``appended``: `appended_specials`, computed when None)."""
    appended = appended_specials(tokenizer) if appended is None else appended
    encoded = tokenizer(list(prompts), add_special_tokens=True, verbose=False)["input_ids"]
    return [list(ids[: len(ids) - appended]) for ids in encoded]


def special_texts(tokenizer: Any) -> tuple[str, ...]:
    """The texts of ``tokenizer``'s special tokens (``<s>``, ``</s>``, ``<pad>``, LLaMA-LangNav's
    added ``[PAD]``, …: its named ones and every added token marked special), longest first; ()
    for None. A caption holding one is encoded as that token, and decoding skips it."""
    if tokenizer is None:
        return ()
    texts = set(getattr(tokenizer, "all_special_tokens", None) or ())
    added = getattr(tokenizer, "added_tokens_decoder", None) or {}
    texts.update(str(token) for token in added.values() if getattr(token, "special", False))
    return tuple(sorted((t for t in texts if isinstance(t, str) and t.strip()), key=lambda t: (-len(t), t)))


__all__ = ["appended_specials", "prompt_ids", "special_texts"]
