"""The device an LM decides and trains on (``--device``): ``cpu`` (the default), ``cuda``,
``cuda:N`` or ``mps``.

A model is loaded on the CPU (where its files are checked and `core.policy.checkpoint.load_model`
proves it causal), then moved to the device with its adapter. The decision engine, the trainer and
token attributions create every tensor on the device of the model's weights (`model_device`), so a
model moved to a GPU by hand works the same way, before or after its `LMPolicy` (its engine) is
built: the engine looks at each decision and drops a cache left on the old device. A
device this torch cannot use is refused before any weights are read (`check_device`), and so are
weights that would not fit in its free memory (`device_memory_problem`).

Figures on this project's machines are CPU figures: the GPU path is written for researchers who
have one (the public LangNav checkpoint, a LLaMA-2-7B, decides in about 18 s on a 2-core CPU).
"""

from __future__ import annotations

from typing import Any

from core.errors import ConfigError

#: what ``--device`` accepts, for messages and help
DEVICE_FORMS = "cpu, cuda, cuda:N (the N-th CUDA GPU) or mps (Apple silicon)"
_GIB = 1024 ** 3


def check_device(device: str | None) -> str:
    """``device`` (None: ``cpu``) as torch names it, when this torch can compute on it; else a
    `ConfigError` naming ``--device`` and why: not one of `DEVICE_FORMS`, no CUDA in this torch
    or on this machine, a GPU index past the GPUs present, or no MPS."""
    if device is None:
        return "cpu"
    import torch

    try:
        parsed = torch.device(device)
    except (RuntimeError, ValueError, TypeError):
        raise ConfigError("--device", device, DEVICE_FORMS) from None
    if parsed.type == "cpu":
        return "cpu"
    if parsed.type == "cuda":
        return _checked_cuda(device, parsed)
    if parsed.type == "mps":
        if not torch.backends.mps.is_available():
            raise ConfigError("--device", device, "this machine has no MPS device (torch.backends.mps.is_available() is "
                                                  "False): use cpu")
        return "mps"
    raise ConfigError("--device", device, DEVICE_FORMS)


def _checked_cuda(device: str, parsed: Any) -> str:
    import torch

    if not torch.cuda.is_available():
        build = "a CPU-only build" if torch.version.cuda is None else f"built for CUDA {torch.version.cuda}"
        raise ConfigError("--device", device, f"torch {torch.__version__} ({build}) sees no CUDA GPU "
                                              "(torch.cuda.is_available() is False): use cpu")
    count = torch.cuda.device_count()
    index = 0 if parsed.index is None else parsed.index
    if index >= count:
        raise ConfigError("--device", device, f"this machine has {count} CUDA GPU{'s' if count != 1 else ''} "
                                              f"(cuda:0{f' to cuda:{count - 1}' if count > 1 else ''})")
    return f"cuda:{index}"


def model_device(model: Any) -> Any:
    """The torch device of ``model``'s weights: where its inputs must be created."""
    return next(model.parameters()).device


def device_free_memory(device: str) -> int | None:
    """Bytes free on a CUDA ``device`` (``torch.cuda.mem_get_info``); None for another device
    (the CPU's is `core.policy.precision.available_memory`; MPS shares it and reports none)."""
    if not device.startswith("cuda"):
        return None
    import torch

    free, _total = torch.cuda.mem_get_info(torch.device(device))
    return int(free)


def device_memory_problem(weights: int, device: str, free: int | None, cache: Any = None) -> str | None:
    """Why ``weights`` bytes, and the decision engine's KV cache ``cache`` (a
    `core.policy.precision.DecisionMemory`, or None), cannot be held on ``device`` with ``free`` bytes
    free there (a sentence naming the sizes), or None when they fit or ``free`` is unknown.
    The activations of its first pass over that prompt are counted too (`DecisionMemory.activations`)."""
    need = weights + (cache.need if cache is not None else 0)
    if free is None or need <= free:
        return None
    also = f" and {cache.describe()}, {need / _GIB:.1f} GiB in all," if cache is not None else ""
    return (f"its weights need {weights / _GIB:.1f} GiB{also} but {device} has {free / _GIB:.1f} GiB free "
            "(torch.cuda.mem_get_info): load it in half precision with --dtype bfloat16, or use --device cpu")


__all__ = ["DEVICE_FORMS", "check_device", "device_free_memory", "device_memory_problem", "model_device"]
