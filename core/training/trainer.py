"""Training a LangNav LM on demonstrations: from scratch (tokenizer + LlamaForCausalLM preset) or
LoRA on any base; loss on answer tokens + end of answer only; held-out validation; checkpoint
in Hugging Face format (safetensors) with ``manifest.json``.

The loss is the mean cross-entropy over supervised tokens (`core.training.sequences`); logits are
computed only at supervised positions (the LM head is applied to those hidden states alone),
which is the same loss as a full forward with masked labels at a fraction of the cost.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import asdict, dataclass
from typing import Any, Callable, Sequence

from core.errors import ConfigError, LangNavError
from core.policy.device import model_device
from core.policy.precision import check_dtype, nonfinite_advice
from core.training.demonstrations import DemoRecord
from core.training.sequences import IGNORE, TrainingSequence, build_sequences
from core.training.tokenizer import check_tokenizer_settings

Progress = Callable[[int, int, float], None]  # (batches done, total batches, running loss)


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters, validated at construction. ``base`` and ``lora_rank`` set ⇒ LoRA on
    ``base``; ``base`` and ``adapter`` ⇒ that PEFT adapter of ``base`` trained further (its own
    rank and alpha kept); ``base`` alone ⇒ every weight of ``base`` finetuned (its tokenizer
    kept); neither ⇒ from scratch. The held-out validation paths follow `validation_seed`."""

    preset: str = "small"
    vocab_size: int = 4096
    max_token_length: int = 16
    epochs: float = 2.0
    lr: float = 3e-3
    batch_tokens: int = 4096
    warmup: float = 0.05
    weight_decay: float = 0.01
    val_fraction: float = 0.05
    seed: int = 0
    val_seed: int | None = None  # which paths are held out; None: ``seed`` (so a seed sweep can fix the validation set)
    max_minutes: float | None = None
    pack: bool = True
    base: str | None = None
    lora_rank: int | None = None
    lora_alpha: float = 16.0
    adapter: str | None = None  # an adapter of ``base`` to train further
    threads: int = 1
    augment: int = 0  # renamed copies of every training run (core.training.augmentation)
    dtype: str = "auto"  # the precision ``base`` is loaded in (core.policy.precision.DTYPES); half only when frozen
    device: str = "cpu"  # where the model trains (core.policy.device.check_device checks it before any work)

    def __post_init__(self) -> None:
        if self.epochs <= 0:
            raise ConfigError("epochs", self.epochs, "a positive number of passes over the data")
        if not 0 < self.lr < 1:
            raise ConfigError("lr", self.lr, "a learning rate in (0, 1)")
        if self.batch_tokens < 64:
            raise ConfigError("batch_tokens", self.batch_tokens, "at least 64 tokens per batch")
        if not 0 <= self.val_fraction < 0.5:
            raise ConfigError("val_fraction", self.val_fraction, "a fraction in [0, 0.5)")
        if self.lora_rank is not None and self.base is None:
            raise ConfigError("lora", self.lora_rank, "LoRA needs both --base MODEL_DIR and --lora RANK")
        if self.lora_rank is not None and self.lora_rank < 1:
            raise ConfigError("lora", self.lora_rank, "a rank of at least 1")
        if self.adapter is not None and self.base is None:
            raise ConfigError("adapter", self.adapter, "an adapter is trained further over its base: pass --base MODEL_DIR too")
        if self.adapter is not None and self.lora_rank is not None:
            raise ConfigError("lora", self.lora_rank, "no --lora with --adapter: the adapter keeps its own rank and alpha")
        if not 0 <= self.augment <= 16:
            raise ConfigError("augment", self.augment, "0 to 16 renamed copies of each training run")
        if self.threads < 1:
            raise ConfigError("threads", self.threads, "at least 1 CPU thread")
        if self.max_minutes is not None and self.max_minutes <= 0:
            raise ConfigError("max_minutes", self.max_minutes, "a positive number of minutes")
        if self.base is None:  # from scratch: the tokenizer's settings, before the demonstrations are made
            check_tokenizer_settings(self.vocab_size, self.max_token_length)
        self._check_dtype()

    def _check_dtype(self) -> None:
        """``dtype`` is one of `core.policy.precision.DTYPES`; other than ``auto`` only with a
        ``base`` (a model from scratch is built in float32), and half precision only for a base
        that stays frozen (LoRA or an adapter trained further): AdamW updates kept in bfloat16 lose
        most small steps (its 8-bit mantissa), so a full finetune trains float32 weights."""
        check_dtype(self.dtype)
        if self.dtype != "auto" and self.base is None:
            raise ConfigError("dtype", self.dtype, "only with --base: a model trained from scratch is built in float32")
        if self.dtype in ("bfloat16", "float16") and not self.trains_adapter:
            raise ConfigError("dtype", self.dtype, "half precision only for a frozen base, with --lora RANK or --adapter: "
                                                   "a full finetune updates every weight, which half precision would "
                                                   "round away; use float32 (or auto) here, or train a LoRA adapter")

    @property
    def base_dtype(self) -> str:
        """The precision ``base`` loads in: ``dtype``, except that a full finetune's ``auto`` is
        float32 (a base saved in half precision is trained in float32: `_check_dtype`'s reason)."""
        return "float32" if self.dtype == "auto" and self.base and not self.trains_adapter else self.dtype

    @property
    def trains_adapter(self) -> bool:
        """Whether the result is a PEFT adapter (a new LoRA, or ``adapter`` trained further)."""
        return self.lora_rank is not None or self.adapter is not None

    @property
    def validation_seed(self) -> int:
        """The seed of `split_validation`: ``val_seed`` if given, else the training ``seed``."""
        return self.seed if self.val_seed is None else self.val_seed


def split_validation(records: Sequence[DemoRecord], fraction: float, seed: int) -> tuple[list[DemoRecord], list[DemoRecord]]:
    """(train, validation): a seeded ``fraction`` of the paths (all instructions of a path
    together, so validation instructions describe unseen paths) is held out."""
    paths = sorted({r.instr_id.rpartition("_")[0] for r in records})
    held = set(random.Random(seed).sample(paths, round(len(paths) * fraction))) if fraction else set()
    train = [r for r in records if r.instr_id.rpartition("_")[0] not in held]
    return train, [r for r in records if r.instr_id.rpartition("_")[0] in held]


def batches(sequences: Sequence[TrainingSequence], batch_tokens: int) -> list[list[int]]:
    """Indices grouped by length so that rows × longest row ≤ ``batch_tokens`` (≥ 1 row)."""
    order = sorted(range(len(sequences)), key=lambda i: len(sequences[i].ids))
    groups, current = [], []
    for i in order:
        if current and (len(current) + 1) * len(sequences[i].ids) > batch_tokens:
            groups.append(current)
            current = []
        current.append(i)
    if current:
        groups.append(current)
    return groups


def collate(sequences: Sequence[TrainingSequence], pad_id: int, device: Any = "cpu") -> tuple[Any, Any]:
    """(ids, labels) tensors on ``device`` (the model's), right-padded (causal attention never
    looks right, so no mask)."""
    import torch

    width = max(len(s.ids) for s in sequences)
    ids = [list(s.ids) + [pad_id] * (width - len(s.ids)) for s in sequences]
    labels = [list(s.labels) + [IGNORE] * (width - len(s.labels)) for s in sequences]
    return (torch.tensor(ids, dtype=torch.long, device=device),
            torch.tensor(labels, dtype=torch.long, device=device))


def answer_logits(model: Any, ids: Any, labels: Any, head_only: bool = True) -> tuple[Any, Any]:
    """(logits at supervised positions (N, vocab), their targets (N,)): the LM head is applied
    only where ``labels != -100``; with ``head_only`` off (a model whose logits are not its
    output embedding's, `head_gives_logits`), the model's own forward, then those positions."""
    keep = labels != IGNORE
    if not head_only:
        return model(input_ids=ids).logits[keep], labels[keep]
    hidden = model.get_decoder()(input_ids=ids).last_hidden_state  # (B, T, H)
    return model.get_output_embeddings()(hidden[keep]), labels[keep]


def head_gives_logits(model: Any) -> bool:
    """Whether the decoder's hidden states through the output embedding are the model's logits,
    as `answer_logits` assumes: not so for a head that scales or caps them (Cohere's
    ``logit_scale``, Granite's ``logits_scaling``, Gemma 2's softcapping), which would otherwise
    train another distribution than the one the engine reads. Checked on one short input."""
    import torch

    rows = model.get_input_embeddings().weight.shape[0]
    ids = torch.arange(1, 7, device=model_device(model)).remainder(rows)[None]
    labels = torch.zeros_like(ids)
    training = model.training
    model.eval()
    with torch.no_grad():
        fast, _ = answer_logits(model, ids, labels)
        full = model(input_ids=ids).logits[0]
    model.train(training)
    return bool(torch.allclose(fast.float(), full.float(), atol=1e-4, rtol=1e-4))


def evaluate(model: Any, sequences: Sequence[TrainingSequence], pad_id: int, batch_tokens: int,
             head_only: bool | None = None) -> dict[str, float]:
    """Validation loss per supervised token and answer accuracy (share of steps whose answer
    tokens and end of answer are all the argmax); ``head_only`` as `answer_logits` (None: as
    `head_gives_logits` finds)."""
    import torch

    if not sequences:
        return {}
    head_only = head_gives_logits(model) if head_only is None else head_only
    model.eval()
    total, count, steps, exact = 0.0, 0, 0, 0
    with torch.inference_mode():
        for group in batches(sequences, batch_tokens):
            ids, labels = collate([sequences[i] for i in group], pad_id, model_device(model))
            logits, targets = answer_logits(model, ids, labels, head_only)
            total += float(torch.nn.functional.cross_entropy(logits.float(), targets, reduction="sum"))
            count += len(targets)
            correct = (logits.argmax(-1) == targets).tolist()
            for row in labels.tolist():
                ok, spans = _span_correct(row, correct)
                correct = correct[spans:]
                steps += len(ok)
                exact += sum(ok)
    model.train()
    return {"val_loss": total / count, "val_answer_accuracy": exact / steps, "val_steps": steps}


def _span_correct(labels: list[int], correct: list[bool]) -> tuple[list[bool], int]:
    """Per answer span of one row (contiguous supervised positions): all correct? Returns the
    list and how many supervised positions the row used."""
    spans, used, inside = [], 0, False
    for label in labels:
        if label == IGNORE:
            inside = False
            continue
        if not inside:
            spans.append(True)
            inside = True
        spans[-1] = spans[-1] and correct[used]
        used += 1
    return spans, used


def learning_rate(step: int, total: int, config: TrainConfig) -> float:
    """Linear warmup then cosine decay to 10% of ``lr``."""
    warm = max(1, int(total * config.warmup))
    if step < warm:
        return config.lr * (step + 1) / warm
    progress = (step - warm) / max(1, total - warm)
    return config.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, progress))))


def _step(model: Any, optimiser: Any, params: list, ids: Any, labels: Any, head_only: bool, where: str) -> float:
    """One optimiser step on a batch; returns its loss. A loss or gradient that is not finite
    (a float16 base overflowing past 65504, a learning rate that diverged) is a `LangNavError`
    naming ``where`` before the step is taken: the weights would turn to NaN, and the saved
    checkpoint with them, with nothing said."""
    import torch

    logits, targets = answer_logits(model, ids, labels, head_only)
    loss = torch.nn.functional.cross_entropy(logits.float(), targets)
    optimiser.zero_grad(set_to_none=True)
    value = loss.item()
    if not math.isfinite(value):
        raise LangNavError(f"training {where}: the loss is {value}: {_divergence_advice(model, optimiser)}")
    loss.backward()
    norm = float(torch.nn.utils.clip_grad_norm_(params, 1.0))
    if not math.isfinite(norm):
        raise LangNavError(f"training {where}: the gradient norm is {norm}: {_divergence_advice(model, optimiser)}")
    optimiser.step()
    return value


def _divergence_advice(model: Any, optimiser: Any) -> str:
    """What to change after a non-finite loss or gradient, by the model's precision."""
    import torch

    lr = optimiser.param_groups[0]["lr"]
    if any(p.dtype == torch.float16 for p in model.parameters()):
        return f"nothing was saved; {nonfinite_advice('float16')}"
    return f"nothing was saved; lower --lr (the step's learning rate was {lr:g})"


def fit(model: Any, train: Sequence[TrainingSequence], val: Sequence[TrainingSequence], pad_id: int,
        config: TrainConfig, progress: Progress | None = None) -> dict[str, Any]:
    """Optimise ``model`` on ``train`` (AdamW, clipped gradients); returns training figures. The
    input gradients of a frozen half-precision base on the CPU are computed in float32
    (`core.policy.half_linear`: its bfloat16 kernel ran a 7B backward at 0.3 GFLOP/s)."""
    import torch

    from core.policy.half_linear import float32_input_gradients

    rng = random.Random(config.seed)
    groups = batches(train, config.batch_tokens)
    total = max(1, round(len(groups) * config.epochs))
    params = [p for p in model.parameters() if p.requires_grad]
    optimiser = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay, betas=(0.9, 0.95))
    head_only, device = head_gives_logits(model), model_device(model)
    model.train()
    started, tokens, running, done, stopped_early = time.monotonic(), 0, None, 0, False
    order: list[list[int]] = []
    with float32_input_gradients(model):  # a frozen half-precision base on the CPU: its backward in float32
        while done < total:
            if not order:
                order = groups[:]
                rng.shuffle(order)
            rows = [train[i] for i in order.pop()]
            ids, labels = collate(rows, pad_id, device)
            for group in optimiser.param_groups:
                group["lr"] = learning_rate(done, total, config)
            value = _step(model, optimiser, params, ids, labels, head_only, f"step {done + 1} of {total}")
            done += 1
            tokens += sum(len(r.ids) for r in rows)
            running = value if running is None else 0.95 * running + 0.05 * value
            if progress:
                progress(done, total, running)
            if config.max_minutes and time.monotonic() - started > 60 * config.max_minutes:
                stopped_early = True
                break
    wall = time.monotonic() - started
    metrics = {"train_loss": running, **evaluate(model, val, pad_id, config.batch_tokens, head_only)}
    return {"steps": done, "planned_steps": total, "stopped_early": stopped_early, "wall_s": wall,
            "tokens": tokens, "tokens_per_s": tokens / wall if wall else 0.0, "metrics": metrics}


def sequence_stats(sequences: Sequence[TrainingSequence]) -> dict[str, int]:
    return {"rows": len(sequences), "tokens": sum(len(s.ids) for s in sequences),
            "supervised": sum(s.supervised for s in sequences), "steps": sum(s.steps for s in sequences)}


def config_dict(config: TrainConfig) -> dict[str, Any]:
    return asdict(config)


__all__ = ["TrainConfig", "batches", "build_sequences", "collate", "evaluate", "fit", "split_validation"]
