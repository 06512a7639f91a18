"""The precision a model is loaded in (``--dtype``), and whether its weights fit in memory.

``auto`` (the default) loads the weights in the precision they were saved in, as transformers
does; ``float32``, ``bfloat16`` or ``float16`` converts them while loading, tensor by tensor. The
public LangNav checkpoint is a LLaMA-2-7B saved in float32 (about 27 GB, LANGNAV_FORMAT §11): on a
machine with 24 GiB of memory it loads only as ``--dtype bfloat16`` (half of it). A model whose
weights need more memory than the machine has available is refused before anything is read
(`memory_problem`, which `core.policy.checkpoint.load_model` asks), naming the precision that would fit, instead of being killed mid-load.
Loading counts, beside the weights, the key/value cache the decision engine keeps of a long prompt
(`DecisionMemory`: a LLaMA-2-7B's of 4096 tokens is 2 GiB in bfloat16, 4 GiB in float32) and the
activations of the pass that reads it (`DecisionMemory.activations`: about 0.8 GiB for a 7B or a 1B).
A longer prompt, which a model with a longer context can be given, is checked by the engine before
its pass against the memory free then (`prompt_memory_problem`), with the same estimate.

Probabilities in half precision differ from float32 ones (the shipped model in bfloat16: median
|Δ log p| 0.023, at most 0.27, one choice in about 500 changed; bench/bench_precision.py); the engine computes log-probabilities in float32 from whatever the model
returns, and a stored run keeps the precision it computed in (`storage.evaluated.dtype_config`).
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

from core.errors import ConfigError

#: what ``--dtype`` accepts: ``auto`` keeps the precision the weights were saved in
DTYPES = ("auto", "float32", "bfloat16", "float16")
#: bytes per parameter of each precision (safetensors' names on the left)
_ITEM_BYTES = {"F64": 8, "F32": 4, "BF16": 2, "F16": 2, "I64": 8, "I32": 4, "I16": 2, "I8": 1, "U8": 1, "BOOL": 1,
               "F8_E4M3": 1, "F8_E5M2": 1}
_DTYPE_BYTES = {"float32": 4, "bfloat16": 2, "float16": 2}
_FLOATING = ("F64", "F32", "BF16", "F16")  # safetensors' floating-point dtypes
_GIB = 1024 ** 3


def dtype_name(dtype: object) -> str:
    """A torch dtype's name as `DTYPES` and stored runs spell it: ``torch.bfloat16`` → ``bfloat16``."""
    return str(dtype).removeprefix("torch.")


def check_dtype(dtype: str | None) -> str:
    """``dtype`` (None: ``auto``) when it is one of `DTYPES`; else a `ConfigError` naming ``--dtype``."""
    if dtype is None:
        return "auto"
    if dtype not in DTYPES:
        raise ConfigError("--dtype", dtype, f"one of {', '.join(DTYPES)} (auto: as the weights were saved)")
    return dtype


def loading_dtype(dtype: str | None):
    """What transformers' ``from_pretrained(dtype=…)`` takes for ``dtype``: "auto" or a torch dtype."""
    name = check_dtype(dtype)
    if name == "auto":
        return "auto"
    import torch

    return getattr(torch, name)


def weight_files(root: Path) -> list[Path]:
    """The safetensors files transformers loads from ``root``: ``model.safetensors`` when there is
    one, else the shards ``model.safetensors.index.json`` names (`core.policy.checkpoint.check_shard_index`,
    which refuses a broken index; not a stale shard of an earlier save lying beside them), else
    every ``*.safetensors`` file."""
    from core.policy.checkpoint import SAFE_WEIGHTS, check_shard_index

    root = Path(root)
    single, index = (root / name for name in SAFE_WEIGHTS)
    if single.is_file():
        return [single]
    if index.is_file():
        return [root / name for name in check_shard_index(index)]
    return sorted(root.glob("*.safetensors"))


def tensor_sizes(root: Path) -> list[tuple[str, int, int]]:
    """(safetensors dtype name, number of elements, bytes) of every tensor in the weights files
    ``root`` loads (`weight_files`), read from their headers only (8 bytes of length, then JSON)."""
    sizes = []
    for weights in weight_files(root):
        with weights.open("rb") as handle:
            header_bytes = handle.read(8)
            if len(header_bytes) < 8:
                continue  # the loader names a truncated file; this is only an estimate
            (length,) = struct.unpack("<Q", header_bytes)
            try:
                header = json.loads(handle.read(length))
            except (ValueError, UnicodeDecodeError):
                continue
        for key, entry in header.items():
            if key == "__metadata__" or not isinstance(entry, dict):
                continue
            count = 1
            for size in entry.get("shape", ()):
                count *= int(size)
            sizes.append((str(entry.get("dtype")), count, count * _ITEM_BYTES.get(str(entry.get("dtype")), 4)))
    return sizes


def saved_dtype(root: Path) -> str | None:
    """The precision config.json says the weights are in (``dtype``, or transformers 4's
    ``torch_dtype``) when it is one of `DTYPES`: what ``auto`` loads them in; else None."""
    try:
        config = json.loads((Path(root) / "config.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    named = (config.get("dtype") or config.get("torch_dtype")) if isinstance(config, dict) else None
    return named if named in _DTYPE_BYTES else None


def run_precision(stored: object, model_dir: str | Path | None) -> str:
    """The precision a stored run's model computed in: ``stored`` (the run's config ``dtype``) when
    it is a name; else — a run stored before runs kept their precision, whose model loaded its
    weights as saved (transformers' ``auto``) — the precision ``model_dir``'s config.json names
    (`saved_dtype`: ``bfloat16`` for a model saved so), else float32 (every model langnav trains)."""
    if isinstance(stored, str):
        return stored
    return (saved_dtype(Path(model_dir)) if model_dir else None) or "float32"


def weights_bytes(root: Path, dtype: str | None) -> int:
    """The memory ``root``'s weights take once loaded in ``dtype``: floating tensors at that
    precision's size (``auto``: config.json's, else as saved), other tensors as saved."""
    name = check_dtype(dtype)
    name = (saved_dtype(root) or "auto") if name == "auto" else name
    total = 0
    for stored, count, size in tensor_sizes(root):
        floating = stored in _FLOATING
        total += count * _DTYPE_BYTES[name] if floating and name != "auto" else size
    return total


def product_buffer_bytes(root: Path, dtype: str | None) -> int:
    """The float32 buffer `core.policy.half_linear` holds beside ``root``'s weights loaded in
    ``dtype`` on a CPU without native matmuls for it: 4 bytes per element of its largest floating
    tensor (the head, or an embedding of that size: an upper bound). 0 in float32, or where the
    CPU multiplies that precision natively."""
    name = check_dtype(dtype)
    name = (saved_dtype(root) or "float32") if name == "auto" else name
    if name == "float32":
        return 0
    import torch

    from core.policy.half_linear import slow_half_products

    if not slow_half_products(getattr(torch, name)):
        return 0
    return 4 * max((count for stored, count, _ in tensor_sizes(root) if stored in _FLOATING), default=0)


def available_memory() -> int | None:
    """Bytes of memory a new allocation can get without the kernel killing a process: Linux's
    MemAvailable plus free swap, from /proc/meminfo; None where that file cannot be read."""
    try:
        text = Path("/proc/meminfo").read_text(encoding="ascii")
    except OSError:
        return None
    fields = {}
    for line in text.splitlines():
        key, _, rest = line.partition(":")
        parts = rest.split()
        if parts and parts[0].isdigit():
            fields[key] = int(parts[0]) * 1024  # kB
    if "MemAvailable" not in fields:
        return None
    return fields["MemAvailable"] + fields.get("SwapFree", 0)


#: prompt tokens the memory check counts the decision engine's KV cache for (at most the model's
#: context): the longest real R2R prompt of val_seen's first 300 instructions is 4,891 characters
#: (936 tokens of the shipped tokenizer, about 1,200 of LLaMA's); this leaves room for longer
#: instructions and episodes, and is LLaMA-2's whole context
KV_TOKENS = 4096


@dataclass(frozen=True)
class DecisionMemory:
    """What a decision of a prompt holds beside the weights: the key/value cache the decision
    engine keeps of it (`core.policy.engine`) and the activations of the pass that reads it. Per
    layer a key and a value of ``kv_heads`` × ``head_dim`` per token, ``item`` bytes each; with
    the model's ``hidden`` and MLP ``intermediate`` widths, also the `activations` of the pass
    that reads the prompt (its products ``activation_item`` bytes each). ``context`` is the
    model's own (0: unknown), which `tokens` is at most: `describe` says which bound it is."""

    layers: int
    kv_heads: int
    head_dim: int
    tokens: int
    item: int
    hidden: int = 0
    intermediate: int = 0
    activation_item: int = 0
    context: int = field(default=0, compare=False)

    @property
    def bytes(self) -> int:
        return self.layers * 2 * self.kv_heads * self.head_dim * self.tokens * self.item

    @property
    def activations(self) -> int:
        """Bytes the engine's first pass over `tokens` prompt tokens holds at its peak beside the
        weights and the cache (0 without ``hidden``): one layer's transients at a time, bounded by
        tokens x (4 x intermediate + 4 x hidden) x ``activation_item``, and its tree attention
        masks, 3 x tokens² x ``item``. Measured (peak RSS of one decision of a 4096-token prompt
        over the loaded model and its KV cache; CPU, one thread, random weights): the shipped model
        0.17 GiB (this bound: 0.22), a Llama-3.2-1B shape 0.77 (0.81), a LLaMA-2-7B shape 0.79 in
        float32 (1.11) and 0.66 in bfloat16 (1.02: its products run in float32)."""
        return self.pass_activations(self.tokens)

    def pass_activations(self, queries: int) -> int:
        """`activations` of a pass that computes ``queries`` of the `tokens` (the rest cached):
        the transients scale with the tokens computed, the masks with computed x all
        (queries x (4 x intermediate + 4 x hidden) x ``activation_item`` + 3 x queries x tokens x ``item``)."""
        if not self.hidden:
            return 0
        return (queries * (4 * self.intermediate + 4 * self.hidden) * self.activation_item
                + 3 * queries * self.tokens * self.item)

    @property
    def need(self) -> int:
        """`bytes` and `activations`: what a decision holds beside the weights."""
        return self.bytes + self.activations

    def describe(self) -> str:
        """``the KV cache of a 4096-token prompt 2.0 GiB (32 layers x 2 x 32 KV heads x 128 x 4096 tokens x 2 bytes)``,
        then `` and the activations of its first pass 1.0 GiB`` where they are counted; with a
        ``context``, the prompt says whether it is that context or `KV_TOKENS`, shorter than it."""
        acts = f" and the activations of its first pass {self.activations / _GIB:.1f} GiB" if self.hidden else ""
        bound = ""
        if self.context and self.tokens >= self.context:
            bound = " (the model's context)"
        elif self.context:
            bound = (f" (KV_TOKENS, shorter than the model's context of {self.context}: a longer prompt is checked "
                     "before it is read)")
        return (f"the KV cache of a {self.tokens}-token prompt{bound} {self.bytes / _GIB:.1f} GiB ({self.layers} layers x 2 x "
                f"{self.kv_heads} KV heads x {self.head_dim} x {self.tokens} tokens x {self.item} bytes){acts}")


def kv_cache(root: Path, dtype: str | None) -> DecisionMemory | None:
    """The `DecisionMemory` of `KV_TOKENS` tokens (fewer where the model's context, config.json's
    ``max_position_embeddings``, ``n_positions`` or ``max_sequence_length``, is shorter: the
    engine cuts prompts to it) of ``root``'s model computing in ``dtype`` (``auto``: as its
    config.json says, else float32), read from config.json; None when it does not say its layers,
    heads and width."""
    from transformers import AutoConfig

    from core.policy.checkpoint import quiet_transformers  # it imports this module

    try:
        with quiet_transformers():
            config = AutoConfig.from_pretrained(str(root), local_files_only=True, trust_remote_code=False)
    except (OSError, ValueError, KeyError):
        return None
    name = check_dtype(dtype)
    name = (saved_dtype(root) or "float32") if name == "auto" else name
    return config_kv_cache(config, _DTYPE_BYTES[name])


def config_kv_cache(config: object, item: int, activation_item: int | None = None) -> DecisionMemory | None:
    """`kv_cache` of a model whose (transformers) ``config`` this is, computing in ``item``-byte
    numbers (its products in ``activation_item``-byte ones; None: the same); None when the
    config does not say its layers, heads and width."""
    config = config.get_text_config() if hasattr(config, "get_text_config") else config
    layers, heads = getattr(config, "num_hidden_layers", None), getattr(config, "num_attention_heads", None)
    if not isinstance(layers, int) or not isinstance(heads, int) or heads < 1:
        return None
    kv_heads = getattr(config, "num_key_value_heads", None) or heads
    head_dim = getattr(config, "head_dim", None) or (getattr(config, "hidden_size", 0) or 0) // heads
    context = next((v for v in (getattr(config, n, None) for n in ("max_position_embeddings", "n_positions",
                                                                     "max_sequence_length")) if isinstance(v, int) and v > 0),
                   0)
    if not head_dim:
        return None
    hidden = getattr(config, "hidden_size", None) or heads * head_dim
    intermediate = next((v for v in (getattr(config, n, None) for n in ("intermediate_size", "ffn_dim", "n_inner"))
                         if isinstance(v, int) and v > 0), 4 * hidden)
    return DecisionMemory(layers, int(kv_heads), int(head_dim), min(KV_TOKENS, context or KV_TOKENS), item,
                          int(hidden), int(intermediate), item if activation_item is None else activation_item, context)


def memory_problem(root: Path, dtype: str | None, available: int | None, computes_on_cpu: bool = True,
                   decides: bool = False) -> str | None:
    """Why ``root``'s weights cannot be loaded in ``dtype`` with ``available`` bytes free (a
    sentence naming the sizes and the precision that would fit, if one does), or None when they
    fit or ``available`` is unknown. A model that ``decides`` here (``computes_on_cpu``) counts
    the decision engine's KV cache of a long prompt too, and the activations of its first pass
    over it (`kv_cache`, `DecisionMemory.activations`). Half-precision weights that compute on this CPU (``computes_on_cpu``; not so for a
    model loaded here and moved to a GPU) count the float32 buffer their products use
    (`product_buffer_bytes`)."""
    if available is None:
        return None
    name = check_dtype(dtype)
    cache = cpu_kv_cache(root, name) if decides and computes_on_cpu else None
    buffer = product_buffer_bytes(root, name) if computes_on_cpu else 0
    need = weights_bytes(root, name) + buffer + (cache.need if cache else 0)
    if need <= available:
        return None
    half_cache = cpu_kv_cache(root, "bfloat16") if cache else None
    half = (weights_bytes(root, "bfloat16") + (product_buffer_bytes(root, "bfloat16") if computes_on_cpu else 0)
            + (half_cache.need if half_cache else 0))  # < ``need``
    advice = (f"load it in half precision with --dtype bfloat16 ({half / _GIB:.1f} GiB)" if half <= available
              else "use a machine with more memory")
    precision = (saved_dtype(root) or "the precision they were saved in") if name == "auto" else name
    products = f", {buffer / _GIB:.1f} GiB of it a float32 buffer for its products" if buffer else ""
    weights = f"its weights need {(need - (cache.need if cache else 0)) / _GIB:.1f} GiB in {precision} (--dtype {name}{products})"
    total = f"{weights} and {cache.describe()}, {need / _GIB:.1f} GiB in all," if cache else weights
    return (f"{total} but this machine has {available / _GIB:.1f} GiB available (MemAvailable + SwapFree, "
            f"/proc/meminfo): {advice}")


def cpu_kv_cache(root: Path, dtype: str) -> DecisionMemory | None:
    """`kv_cache` of a model deciding on this CPU: where its half-precision products run in float32
    (`product_buffer_bytes`), so do their activations."""
    import dataclasses

    cache = kv_cache(root, dtype)
    if cache is not None and product_buffer_bytes(root, dtype):
        cache = dataclasses.replace(cache, activation_item=4)
    return cache


def model_kv_cache(model: object) -> DecisionMemory | None:
    """`config_kv_cache` of a loaded ``model``, in the precision of its weights, its products in
    float32 where they run so on this CPU (`core.policy.half_linear.slow_half_products`, as
    `cpu_kv_cache` counts them when it loads)."""
    from core.policy.device import model_device
    from core.policy.half_linear import slow_half_products

    weight = next(model.parameters())  # type: ignore[attr-defined]
    item = weight.element_size()
    slow = model_device(model).type == "cpu" and slow_half_products(weight.dtype)
    return config_kv_cache(model.config, item, 4 if slow else item)  # type: ignore[attr-defined]


def memory_free_for(model: object) -> tuple[int | None, str]:
    """(bytes a new allocation can get where ``model``'s weights are, how that was read): this
    machine's `available_memory` for a CPU model; for a CUDA one, its GPU's free memory
    (`core.policy.device.device_free_memory`) plus what torch's allocator holds unused; None
    elsewhere (MPS reports none)."""
    from core.policy.device import device_free_memory, model_device

    device = model_device(model)
    if device.type == "cpu":
        return available_memory(), "MemAvailable + SwapFree, /proc/meminfo"
    free = device_free_memory(str(device))
    if free is None:
        return None, ""
    import torch

    cached = torch.cuda.memory_reserved(device) - torch.cuda.memory_allocated(device)
    return free + cached, "torch.cuda.mem_get_info and torch's unused cache"


def prompt_memory_problem(model: object, tokens: int, computed: int, counted: DecisionMemory | None = None) -> str | None:
    """Why a pass of ``model`` that leaves ``tokens`` in its KV cache, ``computed`` of them read by
    this pass (the rest already cached), cannot be held in the memory free now
    (`memory_free_for`): a sentence naming the GiB needed and available. None when ``tokens`` is
    no more than the load-time check counted (`model_kv_cache`'s ``tokens``: at most `KV_TOKENS`),
    when it fits, or when the free memory or the model's shape is unknown. Needed: the cache's
    growth to ``tokens`` and the pass's activations (`DecisionMemory.pass_activations`), the cache kept
    being held already. ``counted``: the model's `model_kv_cache`, when the caller keeps it (None:
    read from the model now)."""
    import dataclasses

    counted = counted or model_kv_cache(model)
    if counted is None or tokens <= counted.tokens:
        return None
    available, source = memory_free_for(model)
    if available is None:
        return None
    cache = dataclasses.replace(counted, tokens=tokens)
    growth = cache.bytes - dataclasses.replace(counted, tokens=tokens - computed).bytes
    need = growth + cache.pass_activations(computed)
    if need <= available:
        return None
    return (f"longer than the {counted.tokens} tokens the memory check counted when the model loaded, reading it needs "
            f"{_gib(need)} GiB beside what the model holds (its KV cache grows by {_gib(growth)} GiB to {tokens} tokens "
            f"with the options', and the pass over {computed} of them holds {_gib(need - growth)} GiB of activations) but "
            f"{_gib(available)} GiB is available ({source}): use shorter instructions or a machine with more memory")


def _gib(size: int) -> str:
    """``size`` bytes in GiB for a message: one decimal, two significant digits below 0.1 GiB."""
    return f"{size / _GIB:.1f}" if size >= _GIB // 10 else f"{size / _GIB:.2g}"


def nonfinite_advice(dtype: str | None) -> str:
    """What to do about a model whose logits (or a training loss) came out infinite or NaN,
    computing in ``dtype``: in float16, values past its range (65504) overflow, so load it in
    bfloat16 (float32's range) or float32; in another precision the weights themselves hold
    infinities or NaNs (a diverged training)."""
    if dtype == "float16":
        return ("in float16 the model's values passed its range (65504) and overflowed: load it in bfloat16 "
                "(--dtype bfloat16, float32's range) or float32")
    return f"in {dtype or 'its precision'} that means its weights hold inf or NaN (a diverged training?)"


def logits_broken(logits: object) -> bool:
    """Whether a row of ``logits`` (a tensor, the vocabulary last) holds no distribution: a NaN,
    a +inf, or no finite value at all. A -inf beside finite values is no fault but a masked token
    (some checkpoints mask their padded vocabulary rows so, by a -inf head bias): its probability
    is exactly 0 (torch's log_softmax gives it -inf, and NaN for every token of a broken row)."""
    import torch

    return not bool(torch.isfinite(logits.amax(dim=-1)).all())  # type: ignore[attr-defined]


#: what a full finetune holds per weight: the weight, its gradient and AdamW's two moments
FULL_FINETUNE_COPIES = 4


def finetune_memory_problem(root: Path, dtype: str | None, available: int | None) -> str | None:
    """Why every weight of ``root`` cannot be finetuned in ``dtype`` with ``available`` bytes free:
    the weights, their gradients and AdamW's two moments (`FULL_FINETUNE_COPIES` × the weights,
    activations not counted) would not fit; the sentence names both sizes and, when it fits, a
    LoRA adapter over the base frozen in bfloat16. None when they fit or ``available`` is unknown."""
    if available is None:
        return None
    need = FULL_FINETUNE_COPIES * weights_bytes(root, dtype)
    if need <= available:
        return None
    half = weights_bytes(root, "bfloat16")
    advice = (f"train a LoRA adapter instead (--lora 8 --dtype bfloat16: the base frozen, {half / _GIB:.1f} GiB)"
              if half <= available else "use a machine with more memory")
    return (f"a full finetune holds its weights, their gradients and AdamW's two moments ({FULL_FINETUNE_COPIES} x "
            f"{need / FULL_FINETUNE_COPIES / _GIB:.1f} GiB = {need / _GIB:.1f} GiB, activations aside) but this machine has "
            f"{available / _GIB:.1f} GiB available (MemAvailable + SwapFree, /proc/meminfo): {advice}")


__all__ = ["DTYPES", "DecisionMemory", "KV_TOKENS", "available_memory", "check_dtype", "dtype_name", "finetune_memory_problem", "kv_cache", "config_kv_cache", "cpu_kv_cache", "memory_free_for", "model_kv_cache",
           "prompt_memory_problem", "loading_dtype", "logits_broken", "memory_problem",
           "nonfinite_advice", "product_buffer_bytes", "run_precision", "saved_dtype", "weight_files", "weights_bytes"]
