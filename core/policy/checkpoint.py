"""Loading a Hugging Face causal LM directory (+ an optional PEFT adapter), safely and offline.

Every load uses ``local_files_only=True, use_safetensors=True, trust_remote_code=False``: a
checkpoint is read from disk, never executes code it ships, and is never unpickled. Bad
directories fail with a `CheckpointError` that names the directory and what is wrong:

* not a directory / no ``config.json`` / a ``config.json`` that is not JSON;
* weights that cannot be read (a truncated ``.safetensors``), or whose tensor shapes differ from
  what ``config.json`` describes (the first such tensor named);
* a sharded checkpoint whose ``model.safetensors.index.json`` is not JSON, has no ``weight_map``,
  or names a shard that is not in the folder (`check_shard_index`);
* no weights, or pickle-only weights (``*.bin``, ``*.pt``, ``*.pth``, ``*.ckpt``) — with the
  one-line conversion recipe;
* no tokenizer files;
* a tokenizer with more tokens than the model's embedding has rows (another model's), or a
  model that is not causal (an encoder such as BERT loaded through a causal-LM head);
* an adapter directory without ``adapter_config.json`` or without safetensors weights, a
  prompt-learning adapter (prefix or prompt tuning: virtual tokens, not weights), or one
  trained for another base (shape mismatch, or our manifest's base fingerprint differs).
"""

from __future__ import annotations

import json
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from core.errors import LangNavError, LangNavNote
from core.prompting.template import PromptOptions

SAFE_WEIGHTS = ("model.safetensors", "model.safetensors.index.json")
PICKLE_SUFFIXES = (".bin", ".pt", ".pth", ".ckpt", ".pkl")
TOKENIZER_FILES = ("tokenizer.json", "tokenizer.model", "vocab.json", "spiece.model", "sentencepiece.bpe.model")
MANIFEST = "manifest.json"


class CheckpointError(LangNavError):
    """A model or adapter directory that cannot be loaded; the message names it and the fix."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        super().__init__(f"{path}: {problem}")


def check_model_dir(path: str | Path) -> Path:
    """Validate a model directory's files before any loading; returns the resolved path."""
    root = Path(path).expanduser()
    if root.is_file():
        raise CheckpointError(root, "a file, not a model directory (pass the folder that holds config.json)")
    if not root.is_dir():
        raise CheckpointError(root, "model directory not found")
    if not (root / "config.json").is_file():
        hint = ": it is a PEFT adapter (pass it as --adapter, with its base as --model)" if (root / "adapter_config.json").is_file() else ""
        raise CheckpointError(root, f"no config.json: not a Hugging Face model directory{hint}")
    try:
        json.loads((root / "config.json").read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(root / "config.json", f"not valid JSON ({getattr(exc, 'msg', exc)})") from None
    names = {p.name for p in root.iterdir()}
    has_safe = any(n in names for n in SAFE_WEIGHTS) or any(n.endswith(".safetensors") for n in names)
    if not has_safe:
        pickled = sorted(n for n in names if n.endswith(PICKLE_SUFFIXES))
        if pickled:
            raise CheckpointError(root, f"only pickle weights ({', '.join(pickled)}); pickle files can run code, so only "
                                        f"safetensors are loaded. {_conversion_hint(root, pickled)}")
        raise CheckpointError(root, "no weights (expected model.safetensors or a sharded model.safetensors.index.json)")
    if not any(n in names for n in TOKENIZER_FILES):
        raise CheckpointError(root, f"no tokenizer (expected one of {', '.join(TOKENIZER_FILES)})")
    if SAFE_WEIGHTS[1] in names and SAFE_WEIGHTS[0] not in names:
        check_shard_index(root / SAFE_WEIGHTS[1])
    return root


def _conversion_hint(root: Path, pickled: list[str]) -> str:
    """How to convert ``root``'s pickle weights to safetensors once: in their own precision, or,
    when the files are larger than the memory available (a float32 LLaMA-2-7B's 27 GB on a 24 GiB
    machine), in bfloat16 into another folder, which needs half of it."""
    from core.policy.precision import available_memory

    size, available = sum((root / name).stat().st_size for name in pickled), available_memory()
    if available is not None and size > available:
        return (f"Convert once, where you trust the files: they hold {size / 1024 ** 3:.1f} GiB, more than the "
                f"{available / 1024 ** 3:.1f} GiB of memory available, so in bfloat16 into another folder: "
                "AutoModelForCausalLM.from_pretrained(DIR, dtype=torch.bfloat16).save_pretrained(OUT), "
                "then copy the tokenizer files into OUT")
    return ("Convert once, where you trust the files: "
            "AutoModelForCausalLM.from_pretrained(DIR).save_pretrained(DIR, safe_serialization=True)")


def check_shard_index(index: Path) -> list[str]:
    """The shard files a sharded checkpoint's ``model.safetensors.index.json`` names (its
    ``weight_map``: tensor name → file), each checked to be a file beside it; a `CheckpointError`
    naming the index, the key and the problem otherwise — invalid JSON, no ``weight_map`` object,
    a value that is not a file name, a shard missing (say, one of six ~5 GB downloads that did
    not finish) — before any weights are read."""
    weight_map = read_json_object(index).get("weight_map")
    if not isinstance(weight_map, dict) or not weight_map:
        raise CheckpointError(index, "key 'weight_map': expected an object mapping each tensor name to its shard file, "
                                     f"got {json.dumps(weight_map)[:80]}")
    shards = sorted(set(weight_map.values()), key=str)
    bad = next((s for s in shards if not isinstance(s, str) or Path(s).name != s), None)
    if bad is not None:
        raise CheckpointError(index, f"key 'weight_map': {json.dumps(bad)[:80]} is not a file name beside the index")
    missing = [s for s in shards if not (index.parent / s).is_file()]
    if missing:
        raise CheckpointError(index, f"key 'weight_map' names {len(missing)} of its {len(shards)} shard file(s) that are "
                                     f"not in the folder (e.g. {missing[0]}): copy or download every shard")
    return shards


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The ``manifest.json`` of a checkpoint or adapter directory ({} when there is none)."""
    file = Path(path) / MANIFEST
    return read_json_object(file) if file.is_file() else {}


def read_json_object(file: Path) -> dict[str, Any]:
    """A checkpoint's JSON file that must hold an object (a manifest, tokenizer_config.json); a
    `CheckpointError` naming it for invalid JSON, bytes that are not UTF-8 or another JSON value."""
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise CheckpointError(file, f"invalid JSON ({exc.msg} at line {exc.lineno})") from None
    except UnicodeDecodeError as exc:
        raise CheckpointError(file, f"not UTF-8 text ({exc.reason})") from None
    if not isinstance(data, dict):
        raise CheckpointError(file, "expected a JSON object")
    return data


def trained_object_details(model_dir: str | Path, adapter_dir: str | Path | None = None) -> bool | None:
    """Whether the checkpoint was trained on prompts with object details (its manifest's
    ``data.objects``; an adapter's manifest first, then its base's), or None when no manifest says
    (a checkpoint from elsewhere, or one trained on a ``--demos`` file)."""
    said = object_details_manifest(model_dir, adapter_dir)
    return None if said is None else said[0]


def object_details_manifest(model_dir: str | Path, adapter_dir: str | Path | None = None) -> tuple[bool, Path] | None:
    """`trained_object_details` and the ``manifest.json`` that says it, or None when none does; a
    ``data`` or ``data.objects`` of the wrong type is a `CheckpointError` naming the file."""
    for root in ([adapter_dir] if adapter_dir else []) + [model_dir]:
        data = read_manifest(root).get("data", {})
        if not isinstance(data, dict):
            raise CheckpointError(Path(root) / MANIFEST, f"key 'data': expected an object, got {json.dumps(data)}")
        objects = data.get("objects")
        if objects is not None and not isinstance(objects, bool):
            raise CheckpointError(Path(root) / MANIFEST, f"key 'data.objects': expected true or false, got {json.dumps(objects)}")
        if objects is not None:
            return objects, Path(root) / MANIFEST
    return None


def trained_prompt_options(model_dir: str | Path, adapter_dir: str | Path | None = None) -> PromptOptions | None:
    """The `PromptOptions` the checkpoint was trained with (object details as
    `trained_object_details` reads them), or None when no manifest says."""
    objects = trained_object_details(model_dir, adapter_dir)
    return None if objects is None else PromptOptions(object_details=objects)


def load_model(model_dir: str | Path, adapter_dir: str | Path | None = None, merge: bool | None = None,
               trainable: bool = False, dtype: str | None = None, device: str | None = None) -> tuple[Any, Any]:
    """(model in eval mode, tokenizer) from a causal LM directory, with a PEFT adapter applied
    when ``adapter_dir`` is given (merged into the weights when ``merge``, for speed; None decides:
    merged into float32 weights, but beside half-precision ones kept apart, in float32, so that it
    computes exactly what it computed while it trained: a merge would round its update into their
    precision; with ``trainable`` and not ``merge``, its weights require gradients, to train it
    further), its weights in ``dtype`` (`core.policy.precision.DTYPES`; None or ``auto``: as saved). Weights
    that would not fit in this machine's available memory in ``dtype`` are refused before any is
    read (`core.policy.precision.memory_problem`). Large products of frozen half-precision layers
    run in float32 where this CPU has no native half-precision matmuls (`core.policy.half_linear`).
    The model is loaded and checked on the CPU, then moved with its adapter to ``device``
    (`core.policy.device.check_device`; None: it stays on the CPU), whose free memory must hold
    the weights too (`core.policy.device.device_memory_problem`)."""
    from core.policy.adapters import apply_adapter
    from core.policy.device import check_device
    from core.policy.tokenizer_files import adapter_tokenizer, check_vocabulary, load_tokenizer
    from core.policy.half_linear import HALF, use_float32_products
    from core.policy.precision import check_dtype

    check_dtype(dtype)
    device = check_device(device)
    root = check_model_dir(model_dir)
    check_architecture(root)
    check_attention(root)
    _check_memory(root, dtype, device)
    with quiet_transformers():
        tokenizer = load_tokenizer(root)
        model = _load_weights(root, dtype)
    check_vocabulary(root, model, tokenizer)
    check_causal(root, model.eval())
    if adapter_dir is not None:
        rows = model.get_input_embeddings().weight.shape[0]
        with quiet_transformers():
            keep_apart = trainable or model.dtype in HALF
            model = apply_adapter(model, root, adapter_dir, not keep_apart if merge is None else merge, trainable)
        tokenizer = adapter_tokenizer(Path(adapter_dir).expanduser(), root, model, tokenizer, rows)
    if device != "cpu":
        model = model.to(device)
    use_float32_products(model)  # only weights on the CPU
    return model.eval(), tokenizer


def _check_memory(root: Path, dtype: str | None, device: str) -> None:
    """A `CheckpointError` when ``root``'s weights in ``dtype`` fit neither this machine's
    available memory (they load here first) nor, for a GPU ``device``, its free memory, where the
    model decides counting the decision engine's KV cache of a long prompt beside them
    (`core.policy.precision.kv_cache`) and the activations of the pass that reads it."""
    from core.policy.device import device_free_memory, device_memory_problem
    from core.policy.precision import available_memory, kv_cache, memory_problem, weights_bytes

    problem = memory_problem(root, dtype, available_memory(), computes_on_cpu=device == "cpu", decides=True)
    if problem is None and device != "cpu":
        problem = device_memory_problem(weights_bytes(root, dtype), device, device_free_memory(device), kv_cache(root, dtype))
    if problem:
        raise CheckpointError(root, problem)


def check_attention(root: Path) -> None:
    """The model's attention must be one the decision engine reproduces exactly (full or
    sliding-window, no ALiBi, nothing recurrent: `core.policy.attention.AttentionLayout`): a
    `LangNavError` naming config.json and the key, before any weights are read (eval, the
    studio and ``train --base`` alike)."""
    from transformers import AutoConfig

    from core.policy.attention import AttentionLayout

    with quiet_transformers():
        config = AutoConfig.from_pretrained(str(root), local_files_only=True, trust_remote_code=False)
    AttentionLayout.of(config, str(root / "config.json"))


def check_causal(root: Path, model: Any) -> None:
    """The model must be causal: a position's logits may not depend on later tokens (an encoder
    such as BERT loads as a "causal LM" head without ``is_decoder`` and attends both ways). Two
    four-token inputs that differ in the last token must give the same first three logits, all
    finite (a float16 model that overflows is told so, not called an encoder) but for the tokens
    a model masks (-inf: `core.policy.precision.logits_broken`)."""
    import torch

    from core.policy.device import model_device
    from core.policy.precision import dtype_name, logits_broken, nonfinite_advice

    rows = model.get_input_embeddings().weight.shape[0]
    ids = torch.tensor([[1, 2, 3, 4], [1, 2, 3, 5]], device=model_device(model)) % rows
    with torch.no_grad():
        logits = model(input_ids=ids).logits
    if logits_broken(logits):  # NaN is never close to itself: not a sign of attending ahead
        raise CheckpointError(root, f"its logits on a 4-token input are not finite: {nonfinite_advice(dtype_name(logits.dtype))}")
    if not torch.allclose(logits[0, :3], logits[1, :3], atol=1e-4):
        raise CheckpointError(root / "config.json", "the model attends to later tokens: it is not a causal LM (an "
                                                    "encoder such as BERT, without is_decoder), so it cannot write answers")


def check_architecture(root: Path) -> None:
    """``config.json``'s ``model_type`` must be a causal LM this transformers knows (no remote
    code is run, so an unknown one cannot load): a one-line `CheckpointError` naming it, and,
    when the config's ``auto_map`` names the model's own code (``trust_remote_code`` models), that
    code as what the model needs. A known ``model_type`` beside such an ``auto_map`` loads as
    transformers' built-in class, and a `LangNavNote` says so (the shipped code is not run, and
    the model computes what that code does only where it is the stock architecture)."""
    import transformers
    from transformers.models.auto.modeling_auto import MODEL_FOR_CAUSAL_LM_MAPPING_NAMES

    config = json.loads((root / "config.json").read_text(encoding="utf-8"))
    model_type = config.get("model_type")
    code = remote_model_code(config)
    if model_type in MODEL_FOR_CAUSAL_LM_MAPPING_NAMES and code:
        warnings.warn(LangNavNote(
            f"{root / 'config.json'}: key 'auto_map' names the model's own code ({code}), which is not run "
            f"(trust_remote_code=False): it loads as transformers' built-in {MODEL_FOR_CAUSAL_LM_MAPPING_NAMES[model_type]} "
            f"(model_type {model_type!r}), which computes what that code does only if it is the stock architecture"),
            stacklevel=2)
    if model_type not in MODEL_FOR_CAUSAL_LM_MAPPING_NAMES:
        needs = (f": key 'auto_map' names the model's own code ({code}), which would need trust_remote_code, and "
                 "langnav runs no code a checkpoint ships" if code else " (e.g. llama, mistral, qwen2, gpt2)")
        raise CheckpointError(root / "config.json", f"model_type {model_type!r} is not a causal LM architecture "
                              f"transformers {transformers.__version__} knows{needs}")


def remote_model_code(config: dict[str, Any]) -> str | None:
    """The class a config's ``auto_map`` names for a causal LM (``AutoModelForCausalLM``, else
    ``AutoModel``: ``module.Class``, the code a trust_remote_code model ships), or None."""
    auto_map = config.get("auto_map")
    if not isinstance(auto_map, dict):
        return None
    code = auto_map.get("AutoModelForCausalLM") or auto_map.get("AutoModel")
    code = code[0] if isinstance(code, list) and code else code
    return code if isinstance(code, str) and code else None


@contextmanager
def quiet_transformers() -> Iterator[None]:
    """transformers' own warnings and progress bars off while a model loads (the command's own
    progress and errors say what matters), restored afterwards."""
    from transformers.utils import logging as hf_logging

    verbosity = hf_logging.get_verbosity()
    hf_logging.set_verbosity_error()
    try:
        with no_transformers_bars():
            yield
    finally:
        hf_logging.set_verbosity(verbosity)


@contextmanager
def no_transformers_bars() -> Iterator[None]:
    """transformers' own progress bars off (its "Writing model shards" while a model saves: the
    command's bars say what is happening), then back as they were."""
    from transformers.utils import logging as hf_logging

    bars = hf_logging.is_progress_bar_enabled()
    hf_logging.disable_progress_bar()
    try:
        yield
    finally:
        if bars:
            hf_logging.enable_progress_bar()


def _load_weights(root: Path, dtype: str | None = None) -> Any:
    """The causal LM of ``root`` (safetensors only) in ``dtype`` (`core.policy.precision`; None:
    as saved); one-line `CheckpointError` on failure, and
    when the weights files do not hold every tensor the config's architecture has (or hold others):
    transformers would initialise the missing ones at random and only log it."""
    from safetensors import SafetensorError
    from transformers import AutoModelForCausalLM

    from core.policy.precision import loading_dtype

    try:
        model, info = AutoModelForCausalLM.from_pretrained(
            str(root), local_files_only=True, use_safetensors=True, trust_remote_code=False, output_loading_info=True,
            dtype=loading_dtype(dtype))
    except SafetensorError as exc:
        raise CheckpointError(root, f"the weights cannot be read ({exc}): a truncated or corrupt .safetensors file") from None
    except RuntimeError as exc:
        mismatch = weight_shape_mismatch(root)
        raise CheckpointError(root, f"config.json does not match the weights: {mismatch}" if mismatch
                              else f"cannot load the model: {str(exc).strip().splitlines()[0]}") from None
    except (OSError, ValueError, KeyError) as exc:
        raise CheckpointError(root, f"cannot load the model: {load_failure(exc)}") from None
    missing, unexpected = sorted(info.get("missing_keys") or ()), sorted(info.get("unexpected_keys") or ())
    if missing or unexpected:
        found = [f"{len(missing)} tensor(s) of the architecture missing (e.g. {missing[0]})" if missing else "",
                 f"{len(unexpected)} tensor(s) in the files unused (e.g. {unexpected[0]})" if unexpected else ""]
        model_type = getattr(model.config, "model_type", "?")
        raise CheckpointError(root, f"config.json (model_type {model_type!r}) does not match the weights: "
                                    f"{'; '.join(f for f in found if f)}; a model loaded so would be partly random")
    return model


def weight_shape_mismatch(root: Path) -> str | None:
    """The first tensor whose shape in the weights files differs from the one ``config.json``
    implies (the model built on the meta device: no memory), as a sentence; None if all agree."""
    import torch
    from safetensors import safe_open
    from transformers import AutoConfig, AutoModelForCausalLM

    from core.policy.precision import weight_files

    config = AutoConfig.from_pretrained(str(root), local_files_only=True, trust_remote_code=False)
    with torch.device("meta"):
        expected = {k: list(v.shape) for k, v in AutoModelForCausalLM.from_config(config).state_dict().items()}
    for weights in weight_files(root):
        with safe_open(str(weights), "pt") as handle:
            for key in handle.keys():
                shape = list(handle.get_slice(key).get_shape())
                if key in expected and expected[key] != shape:
                    return f"{key} is {shape} in {weights.name} but {expected[key]} by config.json"
    return None


def load_failure(exc: BaseException) -> str:
    """What a failed state-dict load says, in one line: its first line plus the first size
    mismatch it lists (the part that names a tensor and both shapes)."""
    lines = [line.strip() for line in str(exc).strip().splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    detail = next((line for line in lines[1:] if "size mismatch" in line), None)
    return f"{lines[0]} {detail}" if detail else lines[0]
