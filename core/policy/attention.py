"""How a model's layers attend, so that the decision engine's own masks and cache reproduce it.

The engine passes its tree attention mask explicitly (`DecisionEngine._score_trie`), and
transformers then uses that mask as it is for every layer: a model whose layers attend only to
the last ``sliding_window`` tokens (Mistral, Qwen2 with ``use_sliding_window``, Gemma 2's
alternate layers) would read the whole prompt instead. `AttentionLayout` says which layers slide
and how far, and builds the masks (one, or one per layer type) that a plain forward pass would
have used. Its cache keeps every token in every layer: a sliding layer's usual cache forgets what
left the window and cannot be cropped back to an earlier prompt, which the engine does at every
step; the masks, not the cache, keep the window.

Layer types other than full and sliding-window attention (chunked, linear or recurrent layers,
compressed caches) are refused with the config key that names them: their state cannot be
cropped back, so the engine could not be exact; so is RWKV. So are ALiBi models (Bloom, MPT,
Falcon with ``alibi``), which build their position biases from a 2-D mask and cannot take the
tree mask, and GPT-Neo's ``local`` layers, whose window is a buffer indexed by sequence position
(a trie node far down the options' list would see a shifted window).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from core.errors import LangNavError

FULL, SLIDING = "full_attention", "sliding_attention"
RECURRENT = frozenset({"rwkv"})  # recurrent models whose configs name no layer_types


@dataclass(frozen=True)
class AttentionLayout:
    """``window``: how many positions a sliding layer sees (its own included), None when no layer
    slides; ``mixed``: some layers slide and others attend to everything, so masks are given per
    layer type (the mapping transformers' hybrid models accept as ``attention_mask``)."""

    window: int | None = None
    mixed: bool = False

    @classmethod
    def of(cls, config: Any, where: str = "config.json") -> "AttentionLayout":
        """The layout a model's config describes; `LangNavError` naming ``where`` and the key
        for a layout the engine cannot reproduce exactly."""
        text = config.get_text_config(decoder=True) if hasattr(config, "get_text_config") else config
        alibi = _alibi_key(text)
        if alibi:
            raise LangNavError(f"{where}: {alibi}: ALiBi position biases are not supported by the decision engine (its "
                               "tree attention mask needs a model that takes a 4-D attention mask)")
        if "local" in (getattr(text, "attention_layers", None) or ()):  # GPT-Neo's local layers
            raise LangNavError(f"{where}: attention_types: GPT-Neo's 'local' layers are not supported by the decision "
                               "engine (their window is built into the model by sequence index, which its tree of options "
                               "does not follow, so scores would differ from a plain pass): only 'global' layers")
        if getattr(text, "model_type", None) in RECURRENT:
            raise LangNavError(f"{where}: model_type: {text.model_type!r} is a recurrent model, not supported by the "
                               "decision engine (its state cannot be cropped back to an earlier prompt)")
        window = getattr(text, "sliding_window", None)
        types = getattr(text, "layer_types", None)
        if types is None:
            if getattr(text, "attention_chunk_size", None) is not None:
                raise LangNavError(f"{where}: attention_chunk_size: chunked attention is not supported by the decision "
                                   "engine (only full and sliding-window attention)")
            return cls(window=_checked_window(window, where)) if window is not None else cls()
        unknown = sorted(set(types) - {FULL, SLIDING})
        if unknown:
            raise LangNavError(f"{where}: layer_types: {', '.join(map(repr, unknown))} layers are not supported by the "
                               "decision engine (only 'full_attention' and 'sliding_attention')")
        if SLIDING not in types:
            return cls()
        return cls(window=_checked_window(window, where), mixed=FULL in types)

    def cache(self, config: Any) -> Any:
        """An empty key/value cache for the model that keeps every token in every layer."""
        from transformers import DynamicCache
        from transformers.cache_utils import DynamicLayer

        cache = DynamicCache(config=config)
        for index, layer in enumerate(cache.layers):
            if getattr(layer, "is_sliding", False):
                cache.layers[index] = DynamicLayer()
        return cache

    def masks(self, mask: Any, query_index: Any, key_index: Any, low: float) -> Any:
        """The attention mask(s) for one forward pass: ``mask`` is the additive (queries, keys)
        mask of full attention; ``query_index`` / ``key_index`` give each query's and key's index
        in the plain sequence it stands for (a trie node's: prompt length + depth − 1). Returns
        the 4-D mask, or {layer type: mask} for a mixed model."""
        full = mask[None, None]
        if self.window is None:
            return full
        distance = query_index[:, None] - key_index[None, :]
        sliding = mask.masked_fill(distance >= self.window, low)[None, None]
        return {FULL: full, SLIDING: sliding} if self.mixed else sliding


def _alibi_key(text: Any) -> str | None:
    """The config key that says the model uses ALiBi (Bloom always, Falcon's ``alibi``, MPT's
    ``attn_config.alibi``), or None."""
    if getattr(text, "model_type", None) == "bloom":
        return "model_type"
    if getattr(text, "alibi", False) is True:
        return "alibi"
    if getattr(getattr(text, "attn_config", None), "alibi", False) is True:
        return "attn_config.alibi"
    return None


def _checked_window(window: Any, where: str) -> int:
    if not isinstance(window, int) or isinstance(window, bool) or window < 1:
        raise LangNavError(f"{where}: sliding_window: expected a positive whole number of tokens, got {window!r}")
    return window


__all__ = ["AttentionLayout"]
