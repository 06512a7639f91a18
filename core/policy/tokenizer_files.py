"""A model folder's tokenizer, loaded offline and checked to fit its model (`core.policy.checkpoint.load_model`
loads it beside the weights): a generic ``tokenizer.json`` read as it is, a SentencePiece file
with the packages it needs, an end-of-sequence token required (it ends every answer), no more
tokens than the embedding has rows, and an adapter's own tokenizer when tokens were added to it.
Failures are `core.policy.checkpoint.CheckpointError` naming the file and the fix.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

from core.errors import LangNavNote
from core.policy.checkpoint import CheckpointError, check_model_dir, quiet_transformers, read_json_object

#: ``tokenizer_class`` values meaning "tokenizer.json as it is", with no model-specific rules
GENERIC_TOKENIZERS = ("TokenizersBackend", "PreTrainedTokenizerFast")


def load_tokenizer(model_dir: str | Path) -> Any:
    """The directory's tokenizer (fast when available), with a pad token set (its end-of-sequence
    token when it has none); a tokenizer without an end-of-sequence token is a `CheckpointError`
    (an answer could not end). A ``tokenizer.json`` whose ``tokenizer_config.json`` declares a
    generic class (`GENERIC_TOKENIZERS`) is loaded as that class: transformers' AutoTokenizer
    replaces it by the model type's own class for some types (qwen2, phi3, …), whose rules would
    split text otherwise than the file says, and add tokens. A SentencePiece ``tokenizer.model``
    alone (LLaMA's, as the public LangNav checkpoint's Alpaca-style save has it) needs the
    sentencepiece and protobuf packages to be read (`_check_sentencepiece`)."""
    return read_tokenizer(check_model_dir(model_dir))


def read_tokenizer(root: Path, model_dir: Path | None = None) -> Any:
    """`load_tokenizer` of the tokenizer files in ``root``, a model folder or (with its base's
    ``model_dir``, whose config.json tells the model type) an adapter's."""
    _check_sentencepiece(root)
    config = {}
    if model_dir is not None:
        from transformers import AutoConfig

        config = {"config": AutoConfig.from_pretrained(str(model_dir), local_files_only=True, trust_remote_code=False)}
    try:
        tokenizer = _tokenizer_class(root).from_pretrained(str(root), local_files_only=True, trust_remote_code=False, **config)
    except (OSError, ValueError) as exc:
        raise CheckpointError(root, f"cannot load the tokenizer: {exc}") from None
    tokenizer.init_kwargs.pop("config", None)  # what saving it writes: not the model's config
    if tokenizer.eos_token is None:
        raise CheckpointError(root / "tokenizer_config.json", "key 'eos_token': the tokenizer defines no end-of-sequence "
                                                               f"token, which ends every answer: {_eos_advice(root, tokenizer)}")
    if tokenizer.pad_token is None:
        tokenizer.pad_token = tokenizer.eos_token
    return tokenizer


def _eos_advice(root: Path, tokenizer: Any) -> str:
    """How to name the end-of-sequence token: the tokenizer's special tokens to pick from and, for
    a folder with no tokenizer_config.json (a tokenizer.json saved by the tokenizers library
    alone), that the file must be written."""
    special = [str(token) for token in tokenizer.added_tokens_decoder.values() if token.special]
    example = next((t for t in special if any(w in t.lower() for w in ("eos", "end", "</s>"))), special[0] if special else "</s>")
    listed = f" (its special tokens: {', '.join(special[:6])})" if special else ""
    if (root / "tokenizer_config.json").is_file():
        return f"name one of its tokens{listed}"
    return f"there is no tokenizer_config.json: write one naming one of its tokens{listed}, e.g. {json.dumps({'eos_token': example})}"


def _check_sentencepiece(root: Path) -> None:
    """A `CheckpointError` naming ``root/tokenizer.model`` when it is the only tokenizer file and
    the packages transformers converts it with cannot be imported (it would otherwise fall back
    to reading it as a tiktoken file and ask for tiktoken)."""
    if (root / "tokenizer.json").is_file() or not (root / "tokenizer.model").is_file():
        return
    import importlib

    missing = []
    for package, module in (("sentencepiece", "sentencepiece"), ("protobuf", "google.protobuf")):
        try:
            importlib.import_module(module)
        except ImportError:
            missing.append(package)
    if missing:
        raise CheckpointError(root / "tokenizer.model", f"a SentencePiece tokenizer (LLaMA's), which needs the "
                              f"{' and '.join(missing)} package{'s' if len(missing) > 1 else ''} to be read: "
                              f"pip install {' '.join(missing)} (langnav-studio's dependencies include both)")


def _tokenizer_class(root: Path) -> Any:
    """The class that loads ``root``'s tokenizer: the generic fast tokenizer when
    ``tokenizer_config.json`` declares one of `GENERIC_TOKENIZERS` beside a ``tokenizer.json``,
    else AutoTokenizer (which picks by the declared class and the model type)."""
    from transformers import AutoTokenizer, PreTrainedTokenizerFast

    config = root / "tokenizer_config.json"
    declared = read_json_object(config).get("tokenizer_class") if config.is_file() else None
    generic = declared in GENERIC_TOKENIZERS and (root / "tokenizer.json").is_file()
    return PreTrainedTokenizerFast if generic else AutoTokenizer


def check_vocabulary(root: Path, model: Any, tokenizer: Any) -> None:
    """The tokenizer's ids must all have a row in the model's input embedding (a tokenizer of
    another model would fail mid-prompt with an index error): a `CheckpointError` naming both sizes."""
    rows = model.get_input_embeddings().weight.shape[0]
    if len(tokenizer) > rows:
        raise CheckpointError(root, f"the tokenizer has {len(tokenizer)} tokens but the model's embedding has {rows} "
                                    "(config.json vocab_size): they are not one model's")


def adapter_tokenizer(adapter: Path, root: Path, model: Any, tokenizer: Any, base_rows: int) -> Any:
    """The tokenizer prompts are read with under ``adapter`` over the base ``root``: the one in its
    folder when it has one (an adapter trained with tokens added saves it there), checked to fit the adapted
    embedding (`check_vocabulary`); else the base's ``tokenizer``, with a `LangNavNote` when the
    adapter grew the embedding past the base's ``base_rows`` (its new tokens are then never read)."""
    from core.policy.adapters import ADAPTER_WEIGHTS, adapter_tokenizer_dir

    own = adapter_tokenizer_dir(adapter)
    if own is not None:
        with quiet_transformers():
            tokenizer = read_tokenizer(own, root)
        check_vocabulary(own, model, tokenizer)
        return tokenizer
    rows = model.get_input_embeddings().weight.shape[0]
    if rows > base_rows:
        warnings.warn(LangNavNote(
            f"{adapter / ADAPTER_WEIGHTS}: its embedding has {rows} rows, its base's {base_rows}, so tokens were added to the "
            f"tokenizer it was trained with; that tokenizer is not in {adapter}, so prompts are read with the base's "
            f"({len(tokenizer)} tokens) and the added ones never occur: copy its files (tokenizer.json, "
            f"tokenizer_config.json) into {adapter}"), stacklevel=3)
    return tokenizer


__all__ = ["GENERIC_TOKENIZERS", "adapter_tokenizer", "check_vocabulary", "load_tokenizer", "read_tokenizer"]
