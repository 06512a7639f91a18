"""Token attributions of one decision on the LM's input embeddings (input × gradient or
integrated gradients), aggregated per candidate caption of the current step.

The attributed quantity is ``log p(answer tokens + end of answer | prompt)`` — the option score
the decision engine computes — for one candidate's answer (default: the decision's choice).
Integrated gradients (Sundararajan et al. 2017) use an all-zero baseline for the prompt's embeddings
(the answer's own embeddings are kept, as they are the scored continuation) and satisfy
completeness: the attributions sum to f(input) − f(baseline) up to the Riemann error of
``steps``. Computed by hand with torch autograd (no Captum: same method, no extra dependency);
torch is imported inside the functions, so this module imports without it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from core.counterfactual.context import StepContext
from core.errors import ConfigError
from core.prompting.template import answer_text

METHODS = ("input_x_gradient", "integrated_gradients")


@dataclass(frozen=True)
class TokenAttribution:
    """Per-token scores of the current step's text, and their sums per candidate caption.

    ``pieces``: (text, score) for every token of the step section (``Step t:`` to the end of the
    prompt), ready for a highlighted-text view; ``instruction_pieces``: the same for the tokens of
    the instruction (what a VLN researcher checks first: did the choice follow the words?);
    ``captions``: candidate index → summed score of the tokens of its description; ``total``: sum
    over the whole prompt; ``target``: f(input).
    """

    method: str
    answer: str
    pieces: tuple[tuple[str, float], ...]
    captions: dict[int, float]
    total: float
    target: float
    baseline_target: float | None = None
    instruction_pieces: tuple[tuple[str, float], ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {"method": self.method, "answer": self.answer, "pieces": [list(p) for p in self.pieces],
                "instruction_pieces": [list(p) for p in self.instruction_pieces],
                "captions": {str(k): v for k, v in self.captions.items()}, "total": self.total,
                "target": self.target, "baseline_target": self.baseline_target}


def _answer_logp(model: Any, embeds: Any, n_prompt: int, answer_ids: list[int]) -> Any:
    """Σ log p(answer_ids | prompt) for a batch of embedded sequences ``[B, T, H]`` → ``[B]``."""
    import torch

    logits = model(inputs_embeds=embeds).logits.float()  # [B, T, V]
    logp = torch.log_softmax(logits[:, n_prompt - 1:-1], dim=-1)  # predictions for the answer positions
    target = torch.tensor(answer_ids, device=logits.device)
    return logp.gather(-1, target.view(1, -1, 1).expand(logp.shape[0], -1, 1)).squeeze(-1).sum(-1)


def token_attributions(lm: Any, context: StepContext, candidate: int | None | str = "choice",
                       method: str = "integrated_gradients", steps: int = 16) -> TokenAttribution:
    """Attribute one option's score at ``context`` to the prompt's tokens.

    ``lm`` is an `LMPolicy` (``model``, ``tokenizer``, ``engine``); ``candidate`` a candidate index,
    None for Stop, or ``"choice"`` for the LM's own choice. Prompts longer than the model's
    context are cut as the engine cuts them (oldest trajectory tokens dropped).
    """
    if method not in METHODS:
        raise ConfigError("method", method, f"one of {', '.join(METHODS)}")
    if steps < 1:
        raise ConfigError("steps", steps, "at least 1")
    if candidate == "choice":
        candidate = lm.decide(context.prompt, context.panorama).choice
    answer = answer_text(context.panorama, candidate)  # type: ignore[arg-type]
    encoded = lm.tokenizer(context.prompt, return_offsets_mapping=True, verbose=False)
    kept = len(encoded["input_ids"]) - lm.engine.appended  # the prompt as the engine reads it (`core.policy.tokens`)
    full, offsets = list(encoded["input_ids"])[:kept], list(encoded["offset_mapping"])[:kept]
    answer_ids = lm.engine.answer_ids(answer)
    ids, dropped = lm.engine.fit(context.prompt, full, len(answer_ids))
    if dropped:
        head = next(i for i, (a, b) in enumerate(zip(ids, full)) if a != b) if ids != full[: len(ids)] else len(ids)
        offsets = offsets[:head] + offsets[head + dropped:]
    model = lm.model
    was_training = model.training
    model.eval()
    try:
        scores, target, baseline = _integrated(model, ids, answer_ids, method, steps)
    finally:
        model.train(was_training)
    return _aggregate(method, answer, context, scores, offsets, target, baseline)


def _integrated(model: Any, ids: list[int], answer_ids: list[int], method: str, steps: int
                ) -> tuple[list[float], float, float | None]:
    """Per prompt token: gradient × input of the answer's log-probability (averaged along the
    straight path from zero embeddings for integrated gradients); plus the target and baseline
    scores. Gradients are taken with respect to the embeddings only (``torch.autograd.grad``),
    so the model's parameters gather no ``.grad`` (the studio's shared model stays as loaded)."""
    import torch

    from core.policy.device import model_device

    with torch.no_grad():
        embeds = model.get_input_embeddings()(torch.tensor([ids + answer_ids], device=model_device(model)))  # [1, T, H]
    n = len(ids)
    alphas = [1.0] if method == "input_x_gradient" else [(i + 0.5) / steps for i in range(steps)]
    prompt_part, answer_part = embeds[:, :n], embeds[:, n:]  # only the prompt is attributed; answers stay
    grads = torch.zeros_like(prompt_part)
    for alpha in alphas:
        scaled = (prompt_part * alpha).detach().requires_grad_(True)
        logp = _answer_logp(model, torch.cat([scaled, answer_part], 1), n, answer_ids).sum()
        (grad,) = torch.autograd.grad(logp, scaled)
        grads += grad / len(alphas)
    with torch.no_grad():
        target = float(_answer_logp(model, embeds, n, answer_ids)[0])
        baseline = (float(_answer_logp(model, torch.cat([torch.zeros_like(prompt_part), answer_part], 1), n, answer_ids)[0])
                    if len(alphas) > 1 else None)
    return (grads * prompt_part)[0].sum(-1).tolist(), target, baseline  # scores: [n]


def _aggregate(method: str, answer: str, context: StepContext, scores: list[float], offsets: list[tuple[int, int]],
               target: float, baseline: float | None) -> TokenAttribution:
    prompt = context.prompt
    section = prompt.rfind(f"Step {context.step}:\n\n")
    pieces = [(prompt[a:b], s) for (a, b), s in zip(offsets, scores) if b > section and b > a]
    spans = _description_spans(context, section)
    captions = {i: sum(s for (a, b), s in zip(offsets, scores) if b > start and a < end) for i, (start, end) in spans.items()}
    begin = prompt.find(context.observation.instruction)
    end = begin + len(context.observation.instruction)
    told = [(prompt[a:b], s) for (a, b), s in zip(offsets, scores) if begin >= 0 and b > begin and a < end and b > a]
    return TokenAttribution(method, answer, tuple(pieces), captions, sum(scores), target, baseline, tuple(told))


def _description_spans(context: StepContext, section: int) -> dict[int, tuple[int, int]]:
    """Character span of each candidate's description inside the current step's section."""
    prompt, spans, cursor = context.prompt, {}, section
    for phrase, members in context.panorama.groups:
        cursor = prompt.index(phrase, cursor) + len(phrase) + 1
        for member in members:
            start = prompt.index(member, cursor)
            for i, c in enumerate(context.panorama.candidates):
                if c.direction == phrase and c.description == member:
                    spans[i] = (start, start + len(member))
            cursor = start + len(member)
    return spans
