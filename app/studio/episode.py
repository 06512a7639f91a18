"""Formatting one step of an open episode: candidate cards, probability chart, greedy line, map.

`StepScreen` is everything the replay view shows for (run, episode, step, pending edits); it is
computed from the stored episode and a `StepContext` (core's exact replay of that step) and has
no Gradio in it, so callback tests can assert on it directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import plotly.graph_objects as go

from app.studio.figures import map_figure, probability_figure
from app.studio.views import CARD_PICTURE_SIZE, CandidateCard, candidate_cards, greedy_line, image_bytes, instruction_block
from core.counterfactual.context import StepContext
from core.counterfactual.decisions import masked_positions
from core.errors import DataError
from core.counterfactual.truth import CaptionTruth, judged_caption
from core.prompting.template import identical_captions, object_lines
from core.textfiles import reveal_controls
from core.world.topdown import TopDownMap


@dataclass(frozen=True)
class StepScreen:
    """The replay view of one step (HTML strings and Plotly figures)."""

    instruction_html: str
    cards_html: str
    probabilities: go.Figure | None
    greedy_html: str
    map: go.Figure | None
    candidate_labels: list[tuple[str, int]]
    steps: int
    step: int


def stored_probabilities(details: Mapping[str, Any]) -> list[float] | None:
    """Per-option probabilities (candidates, then Stop) of a stored decision, or None."""
    scores = details.get("scores")
    if not isinstance(scores, list) or not scores:
        return None
    return [float(s["probability"]) for s in scores]


def candidate_label(index: int, direction: str, caption: str) -> str:
    cut = caption if len(caption) <= 60 else caption[:59] + "…"
    return reveal_controls(f"#{index} · {direction.strip().rstrip(',')} · {cut}")


def _picture(images: Any, scan: str, viewpoint: str, view: int) -> tuple[Any, str | None]:
    """(picture or None, why it could not be read or None): one unreadable picture makes its card
    a caption card saying so, not the whole step an error. A source with ``view_thumbnail``
    (`DirectoryImages`) gives it reduced to the card's size, not decoded whole."""
    if images is None:
        return None, None
    thumbnail = getattr(images, "view_thumbnail", None)
    try:
        if thumbnail is not None:
            return thumbnail(scan, viewpoint, view, CARD_PICTURE_SIZE), None
        return images.view_image(scan, viewpoint, view), None
    except DataError as exc:
        return None, str(exc)


def shown_captions(context: StepContext, pending: Mapping[tuple[str, str, int], str]) -> list[str]:
    """Each candidate's caption as the step shows it: the pending edit of its view, else the one read."""
    return [pending.get(context.view_key(i), item.answer) for i, item in enumerate(context.panorama.candidates)]


def _object_details(context: StepContext, index: int) -> str | None:
    """The object lines the prompt gave a candidate's view (None when the run's prompts have no
    details); a pending edit changes the caption, the details stay what the model read."""
    if not context.options.object_details:
        return None
    return "\n".join(object_lines(context.panorama.candidates[index].candidate.caption, context.options))


def _probability_chart(context: StepContext, probabilities: list[float] | None, edited: set[int],
                       masked: set[int]) -> go.Figure | None:
    """The recorded decision's bars (None without scores), labelled with the captions it read; with
    pending edits on the step the title says so and each edited option's label is marked: the
    bars are not the edited panorama's (a re-run's are on the before/after chart)."""
    if not probabilities:
        return None
    title = f"Step {context.step}: " + ("recorded probabilities, before the pending edits" if edited else "scored probabilities")
    return probability_figure([c.answer for c in context.panorama.candidates], probabilities, context.recorded_choice,
                              context.teacher_choice, title, edited, masked)


def step_screen(context: StepContext, steps: int, world_map: TopDownMap, paths: Mapping[str, Sequence[str]],
                pending: Mapping[tuple[str, str, int], str], images: Any = None, occlusion: Mapping[int, float] | None = None,
                figures: bool = True, truth: CaptionTruth | None = None) -> StepScreen:
    """The screen of ``context``'s step: cards show the ``pending`` replacements (view key → text,
    as a re-run applies them: `Session.overrides`, a probe over its view's correction; old text struck through), the
    recorded choice and the teacher's, ambiguity flags, stored probabilities, occlusion deltas,
    and with ``truth`` (a generated world's ledger) which captions are truly corrupted and their
    true text. With ``figures=False`` the map is left out (None); the probability chart is cheap
    and its labels follow the pending edits, so it is always there (None only without scores)."""
    recorded = context.recorded
    details = recorded.details if recorded else {}
    probabilities = stored_probabilities(details)
    masked = masked_positions(details["scores"]) if probabilities else set()  # probability 0: a masked token
    choice = context.recorded_choice
    cards, labels = [], []
    obs = context.observation
    identical = identical_captions([c.candidate.view for c in context.panorama.candidates], shown_captions(context, pending))
    for i, item in enumerate(context.panorama.candidates):
        key = context.view_key(i)
        image, picture_problem = _picture(images, obs.scan, obs.viewpoint, item.candidate.view)
        edited = pending.get(key)
        corruption = judged_caption(truth, key, edited if edited is not None else item.answer,
                                    context.dataset.captions.caption(*key).global_cap)  # the text the card shows
        cards.append(CandidateCard(
            index=i, direction=item.direction, caption=edited if edited is not None else item.answer,
            original_caption=item.answer if edited is not None else None, image_png=image_bytes(image),
            picture_problem=picture_problem,
            chosen=choice == i, teacher=context.teacher_choice == i, shares_view=item.shares_view,
            identical_caption=identical[i],
            probability=probabilities[i] if probabilities else None, masked=i in masked,
            occlusion_delta=(occlusion or {}).get(i), ledger_shown=truth is not None,
            corruption_kind=corruption.kind if corruption else None, true_caption=corruption.true_text if corruption else None,
            details=_object_details(context, i)))
        labels.append((candidate_label(i, item.direction, edited if edited is not None else item.answer), i))
    cards_html = candidate_cards(cards, stop_chosen=choice is None, stop_teacher=context.teacher_choice is None,
                                 stop_probability=probabilities[-1] if probabilities else None,
                                 stop_masked=len(cards) in masked)
    figure = _probability_chart(context, probabilities, {i for i, card in enumerate(cards) if card.original_caption is not None},
                                masked)
    greedy = details.get("greedy_text")
    scored = details.get("scored_choice", "missing")
    agree = None if scored == "missing" or greedy is None else details.get("greedy_choice") == scored
    episode = context.episode
    world = map_figure(world_map, paths, episode.start, episode.goal, obs.viewpoint) if figures else None
    instruction = instruction_block(context.instr_id, obs.instruction, context.step, steps, obs.viewpoint)
    return StepScreen(instruction, cards_html, figure, greedy_line(greedy, details.get("greedy_kind"), agree,
                                                                 int(details.get("truncated_tokens") or 0),
                                                                 details.get("mode")),
                      world, labels, steps, context.step)
