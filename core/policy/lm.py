"""The LM policy: any Hugging Face causal LM (+ optional PEFT adapter) as the LangNav agent.

`load_lm_policy(model_dir, adapter_dir, decode)` → `LMPolicy`, a `Policy` whose every step is a
`Decision` with both readings (greedy text parsed per LANGNAV_FORMAT §7, and per-option scores
with probabilities). ``decode`` picks which reading moves the agent. `LMPolicy.decide(prompt,
panorama)` is a pure re-decision for any prompt (e.g. after caption edits); all decisions go
through one KV-cached `DecisionEngine`. Torch is imported lazily (inside functions).
"""

from __future__ import annotations

import copy
import math
import warnings
from pathlib import Path
from typing import Any, Sequence

from core.errors import ConfigError, LangNavError, LangNavNote
from core.policy.base import Action, Observation
from core.policy.decision import MASKED_LOGP, Decision, check_decode, option_scores
from core.policy.precision import dtype_name, nonfinite_advice
from core.prompting.answers import parse_panorama_answer
from core.prompting.template import STOP_ANSWER, Panorama, PromptOptions
from core.world.episodes import Episode

#: the recipe of the shipped checkpoint (its manifest.json's command), ``{out}`` where it must go
DEFAULT_MODEL_COMMAND = (
    "langnav world build --out WORLD && langnav train --data WORLD --split train "
    "--out {out} --preset small --augment 2 --epochs 3.0 --seed 0 --max-minutes 14 --threads 2"
)


def default_model_dir() -> Path:
    """The shipped checkpoint: ``assets/default_model/`` beside the ``core`` package."""
    return Path(__file__).resolve().parents[2] / "assets" / "default_model"


def resolve_model_dir(model_dir: str | Path | None) -> Path:
    """``model_dir``, or the shipped default (a clear error saying how to train it if missing)."""
    if model_dir is not None:
        return Path(model_dir).expanduser()
    default = default_model_dir()
    if not (default / "config.json").is_file():
        raise LangNavError(f"no default model at {default}: pass --model DIR, or train it with: "
                           f"{DEFAULT_MODEL_COMMAND.format(out=default)}")
    return default


class LMPolicy:
    """A causal LM driving the agent. ``name`` is ``lm``; ``decode`` is ``greedy`` (LangNav's
    reading) or ``score`` (the most probable option). ``prompt_options`` is the prompt layout
    the model was trained with (`load_lm_policy` reads it from the manifest; default: no object
    details): `core.eval.run_rollouts` lays prompts out so unless given other options."""

    name = "lm"

    def __init__(self, model: Any, tokenizer: Any, decode: str = "greedy", max_new_tokens: int = 100,
                 model_dir: str | Path | None = None, adapter_dir: str | Path | None = None, threads: int | None = None,
                 prompt_options: PromptOptions | None = None):
        from core.policy.engine import DecisionEngine

        set_threads(model, threads)
        self.decode = check_decode(decode)
        self.model, self.tokenizer = model, tokenizer
        self.engine = DecisionEngine(model, tokenizer, max_new_tokens)
        self.model_dir = str(model_dir) if model_dir else None
        self.adapter_dir = str(adapter_dir) if adapter_dir else None
        self.prompt_options = prompt_options or PromptOptions()
        self._masked_noted: set[int] = set()  # tokens `_note_masked` has named

    @property
    def dtype(self) -> str:
        """The precision the model computes in (``float32``, ``bfloat16``, …: its weights' torch dtype)."""
        return dtype_name(next(self.model.parameters()).dtype)

    def describe(self) -> dict[str, Any]:
        """Provenance for results and runs: model, adapter, decode mode, context, precision, the
        device it computes on, and the prompt layout it was trained with (``prompt_options``)."""
        return {"policy": self.name, "model": self.model_dir, "adapter": self.adapter_dir, "decode": self.decode,
                "context": self.engine.context, "dtype": self.dtype, "device": str(next(self.model.parameters()).device),
                "prompt_options": self.prompt_options.as_dict()}

    def with_decode(self, decode: str) -> "LMPolicy":
        """This policy moving the agent by the ``decode`` reading instead: the same model,
        tokenizer and engine (its cache shared); ``self`` when the mode is already ``decode``."""
        if check_decode(decode) == self.decode:
            return self
        twin = copy.copy(self)
        twin.decode = decode
        return twin

    def fresh(self) -> "LMPolicy":
        """This policy over the same loaded model and tokenizer with a new `DecisionEngine` (no
        cached prompt, no remembered answers): it decides exactly as the policy freshly loaded from
        the same folders would, whatever this one decided before — a model loaded once serves
        several evaluations, each as if alone. This policy is left as it was."""
        from core.policy.engine import DecisionEngine

        twin = copy.copy(self)
        twin.engine = DecisionEngine(self.model, self.tokenizer, self.engine.max_new_tokens)
        return twin

    def reset(self, episode: Episode, instruction_index: int) -> None:
        """Nothing to forget: the engine's cache is keyed by tokens, not by episode."""

    def act(self, observation: Observation) -> Action:
        from core.policy.engine import ContextError, PromptMemoryError

        try:
            decision = self.decide(observation.prompt, observation.panorama)
        except (ContextError, PromptMemoryError, ScoreError) as exc:  # say which model and which step
            raise type(exc)(f"{self.model_dir or 'model'}: {observation.instr_id} step {observation.step}: {exc}") from None
        return Action(decision.choice, decision.as_dict())

    def decide(self, prompt: str, panorama: Panorama, mode: str | None = None) -> Decision:
        """Both readings for ``prompt`` with ``panorama``'s (current, possibly edited) captions.
        ``mode`` overrides the policy's decode mode for this decision only; one that is no decode
        mode is a `ConfigError` before the model runs (a decision of a 7B model takes minutes)."""
        mode = check_decode(self.decode if mode is None else mode)
        options = [(i, c.answer) for i, c in enumerate(panorama.candidates)] + [(None, STOP_ANSWER)]
        result = self.engine.evaluate(prompt, [text for _, text in options])
        check_finite(options, result.logps, self.dtype, result.masked, self.tokenizer)
        self._note_masked(options, result.masked)
        return Decision(
            mode=mode, scores=option_scores(options, result.logps),
            greedy_text=result.greedy_text, greedy_parse=parse_panorama_answer(result.greedy_text, panorama),
            prompt_tokens=result.prompt_tokens, truncated_tokens=result.truncated_tokens,
        )


    def _note_masked(self, options: list[tuple[int | None, str]], masked: Sequence[int | None]) -> None:
        """A `LangNavNote`, once per token for this policy, naming an option scored with probability 0
        because its answer needs a token whose logit the model masks."""
        for (_, text), token in zip(options, masked):
            if token is not None and token not in self._masked_noted:
                self._masked_noted.add(token)
                warnings.warn(LangNavNote(
                    f"{self.model_dir or 'model'}: the option {text!r} needs the token {masked_token(self.tokenizer, token)}, "
                    f"whose logit the model masks (-inf; not a diverged training): it is scored with probability 0 "
                    f"(logp_sum {MASKED_LOGP}, log 0 as JSON can hold it), as is every option that needs it"), stacklevel=3)


class ScoreError(LangNavError):
    """A decision's log-probabilities came out NaN, or -inf where no option is left (`check_finite`)."""


def masked_token(tokenizer: Any, token: int) -> str:
    """``token`` as a message names it: its text and id, e.g. ``' door' (id 17)``."""
    return f"{tokenizer.decode([token])!r} (id {token})"


def check_finite(options: list[tuple[int | None, str]], logps: list[tuple[float, int]], dtype: str,
                 masked: Sequence[int | None] = (), tokenizer: Any = None) -> None:
    """A `ScoreError` when any option's log-probability is NaN (or +inf): probabilities over them
    are NaN, and the agent would move by a choice nothing supports, with nothing said. A -inf
    (the option's answer needs a token whose logit the model masks, ``masked``: its probability
    is 0, `core.policy.decision.MASKED_LOGP`) is no fault, but is one in float16, where it may be an
    overflow, and when every option has it (no option can be chosen by score)."""
    bad = [text for (_, text), (logp, _) in zip(options, logps) if math.isnan(logp) or logp == math.inf]
    if bad:
        raise ScoreError(f"the log-probabilities of {len(bad)} of {len(options)} options are not finite (the first: "
                         f"{bad[0]!r}): {nonfinite_advice(dtype)}")
    tokens = list(masked) + [None] * (len(options) - len(masked))
    zero = [(text, token) for (_, text), (logp, _), token in zip(options, logps, tokens) if logp == -math.inf]
    if not zero:
        return
    text, token = zero[0]
    at = f", at its token {masked_token(tokenizer, token)}" if token is not None and tokenizer is not None else ""
    said = f"the log-probabilities of {len(zero)} of {len(options)} options are -inf (the first: {text!r}{at})"
    if dtype == "float16":
        raise ScoreError(f"{said}: {nonfinite_advice(dtype)} (a token whose logit the model masks, -inf, then scores "
                         "with probability 0)")
    if len(zero) == len(options):
        raise ScoreError(f"{said}: every option needs a token whose logit the model masks (-inf, probability 0; not "
                         "a diverged training), so no option can be chosen by score")


SMALL_MODEL = 100_000_000  # parameters: below this, one CPU thread is fastest


def set_threads(model: Any, threads: int | None) -> None:
    """Set torch's CPU threads (process-wide): ``threads`` if given; else one thread for models
    under 100M parameters — their matrices are too small to split, and on a shared CPU extra
    threads spin and wait (measured 10-20x slower with two threads on a busy 2-core machine).
    Larger models keep torch's default. A ``threads`` below 1 is a `ConfigError` (`check_threads`)."""
    import torch

    if check_threads(threads) is not None:
        torch.set_num_threads(threads)
    elif sum(p.numel() for p in model.parameters()) < SMALL_MODEL:
        torch.set_num_threads(1)


def check_threads(threads: int | None) -> int | None:
    """``threads`` when it is None (the size rule of `set_threads`) or an int ≥ 1; else a
    `ConfigError` (0 and below have no meaning: refused rather than taken as 1)."""
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ConfigError("threads", threads, "at least 1 CPU thread (None: one for a model under 100M parameters, "
                          "else torch's default)")
    return threads


def load_lm_policy(model_dir: str | Path | None = None, adapter_dir: str | Path | None = None,
                   decode: str = "greedy", max_new_tokens: int = 100, threads: int | None = None,
                   dtype: str | None = None, device: str | None = None) -> LMPolicy:
    """Load a causal LM directory (default: the shipped checkpoint) and optional PEFT adapter,
    its weights in ``dtype`` (`core.policy.precision.DTYPES`; None: as saved), deciding on
    ``device`` (`core.policy.device.check_device`; None: the CPU).

    Loads with ``local_files_only=True, use_safetensors=True, trust_remote_code=False``; raises
    `core.policy.checkpoint.CheckpointError` (a `LangNavError`) for unusable directories and a
    `ConfigError` for a bad ``decode``, ``threads`` (see `set_threads`), ``dtype`` or ``device``. The
    policy's ``prompt_options`` are those its manifest (the adapter's first) says it was trained
    with (`core.policy.checkpoint.trained_prompt_options`), else the default.
    """
    from core.policy.checkpoint import load_model, trained_prompt_options
    from core.policy.device import check_device
    from core.policy.precision import check_dtype

    check_decode(decode)
    check_threads(threads)  # before the weights load
    check_dtype(dtype)
    check_device(device)
    root = resolve_model_dir(model_dir)
    model, tokenizer = load_model(root, adapter_dir, dtype=dtype, device=device)
    return LMPolicy(model, tokenizer, decode, max_new_tokens, root, adapter_dir, threads,
                    trained_prompt_options(root, adapter_dir))
