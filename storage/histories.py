"""The prompts of a stored episode, rebuilt once per episode and reused by every record.

An export writes, per corrected decision, the prompt before and after the edits (LANGNAV_FORMAT
§6). Both come from one `EpisodeHistory` per episode, built from the stored candidates: the
base panorama of each step and the finished steps once; a prompt with edited captions re-renders
only the panoramas that show an edited view (every other step's text is the base text by
construction). Panoramas are rendered at the text level by `step_panorama` (core's direction
phrases and view descriptions, core's `Panorama` and `PromptHistory` for the text), which is
several times cheaper than building core's full candidate objects per record;
``tests/storage/test_histories.py`` checks it against `core.prompting.build_panorama`, and every
record's ``prompt_before_matches_run`` checks the result against the run's own prompt hash.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
from typing import Any, Callable, Mapping, Sequence

from core.prompting.directions import direction_phrase
from core.prompting.template import STOP_ANSWER, Panorama, PromptHistory, PromptOptions, describe_view, step_prompt
from core.world.captions import DetectedObject, ViewCaption, ViewKey
from storage.replay import prompt_hash


@lru_cache(maxsize=None)
def _phrase(current_view: int, view: int) -> str:
    return direction_phrase(current_view, view)


@lru_cache(maxsize=8)
def describer(options: PromptOptions) -> Callable[[str], str]:
    """core's `describe_view` of a caption without detected objects, memoised per caption."""
    return lru_cache(maxsize=1 << 16)(lambda caption: describe_view(ViewCaption(caption), options))


@dataclass(frozen=True)
class RenderedPanorama(Panorama):
    """A `Panorama` that renders its text (core's `Panorama.text`) once: an export reads the text
    of one panorama several times (history, prompt before, prompt after)."""

    @cached_property
    def text(self) -> str:
        return Panorama.text.fget(self)


def step_panorama(current_view: int, views: Sequence[int], captions: Sequence[str], options: PromptOptions,
                  phrases: Sequence[str] | None = None, objects: Sequence[tuple[DetectedObject, ...]] | None = None) -> Panorama:
    """The panorama text of one step as core's `build_panorama` writes it for candidates with
    these views and global captions, as a `Panorama` whose ``groups`` are filled and whose
    ``candidates`` are left empty (answers are the captions themselves): candidates grouped under
    their direction phrase in candidate order, a description repeated within a group written
    once. ``phrases``: the candidates' direction phrases, if known; ``objects``: each candidate's
    detected objects (used when ``options`` has object details on; none without)."""
    groups: dict[str, list[str]] = {}
    describe = describer(options)
    details = objects if options.object_details and objects is not None else None
    for i, (phrase, caption) in enumerate(zip(phrases or [_phrase(current_view, view) for view in views], captions)):
        description = describe_view(ViewCaption(caption, details[i]), options) if details else describe(caption)
        members = groups.get(phrase)
        if members is None:
            groups[phrase] = [description]
        elif description not in members:
            members.append(description)
    return RenderedPanorama(current_view, (), tuple((phrase, tuple(members)) for phrase, members in groups.items()))


def answer_of(captions: Sequence[str], choice: int | None) -> str:
    """The answer that selects candidate ``choice`` (its global caption), or ``Stop`` for None."""
    return STOP_ANSWER if choice is None else captions[choice]


@dataclass
class EpisodeHistory:
    """The base-caption prompts of one stored episode, step by step (from the stored steps).

    ``steps[t - 1]`` is step ``t``, ``views[t - 1]`` its candidates' views, ``captions[t - 1]``
    their stored captions and ``phrases[t - 1]`` their direction phrases;
    ``first_seen[(viewpoint, view)]`` is the first step whose panorama shows that view;
    ``numbers`` maps a stored decision id to its step number.
    """

    instruction: str
    scan: str
    options: PromptOptions
    steps: list[Any]
    panoramas: list[Panorama]
    views: list[list[int]]
    captions: list[list[str]]
    phrases: list[list[str]]
    finished: list[str]
    first_seen: dict[tuple[str, int], int]
    numbers: dict[int, int]
    #: each step's candidates' detected objects (None: object details off)
    objects: list[list[tuple[DetectedObject, ...]] | None] = field(default_factory=list)
    #: core's prompt prefix of each step asked for so far (the history is fixed once built)
    prefixes: dict[int, str] = field(default_factory=dict)
    #: (base prompt, its `prompt_hash`) of each step asked for so far (a decision's records share them)
    base_prompts: dict[int, tuple[str, str]] = field(default_factory=dict)
    #: the (scan, viewpoint, view) keys each step's panorama shows, of the steps asked for so far
    shown: dict[int, frozenset[ViewKey]] = field(default_factory=dict)

    @classmethod
    def build(cls, instruction: str, scan: str, steps: list[Any], options: PromptOptions,
              objects_of: Callable[[str, int], tuple[DetectedObject, ...]] | None = None) -> "EpisodeHistory":
        """``objects_of(viewpoint, view)``: the view's detected objects (needed when ``options``
        has object details on: stored steps keep only the global captions)."""
        history = PromptHistory(instruction)
        panoramas, all_views, all_captions, all_phrases, first_seen, numbers = [], [], [], [], {}, {}
        all_objects: list[list[tuple[DetectedObject, ...]] | None] = []
        for number, step in enumerate(steps, start=1):
            captions = [c["caption"] for c in step.candidates]
            views = [c["view"] for c in step.candidates]
            phrases = [_phrase(step.view, view) for view in views]
            objects = [objects_of(step.viewpoint, view) for view in views] if options.object_details and objects_of else None
            all_objects.append(objects)
            panorama = step_panorama(step.view, views, captions, options, phrases, objects)
            panoramas.append(panorama)
            all_views.append(views)
            all_captions.append(captions)
            all_phrases.append(phrases)
            history.commit(panorama, answer_of(captions, step.choice))
            for view in views:
                first_seen.setdefault((step.viewpoint, view), number)
            if getattr(step, "id", None) is not None:
                numbers[step.id] = step.step
        return cls(instruction, scan, options, steps, panoramas, all_views, all_captions, all_phrases, history.finished,
                   first_seen, numbers, all_objects)

    def prompt(self, step: int, panorama: Panorama | None = None) -> str:
        """The prompt of 1-based ``step`` (with another panorama for that step, if given)."""
        prefix = self.prefixes.get(step)
        if prefix is None:
            prefix = self.prefixes[step] = PromptHistory(self.instruction, self.finished[: step - 1]).prefix()
        return step_prompt(prefix, step, panorama or self.panoramas[step - 1])

    def base_prompt(self, step: int) -> tuple[str, str]:
        """The prompt of 1-based ``step`` with the base captions and its sha256 (`prompt_hash`)."""
        known = self.base_prompts.get(step)
        if known is None:
            text = self.prompt(step)
            known = self.base_prompts[step] = (text, prompt_hash(text))
        return known

    def shows(self, step: int, overrides: Mapping[ViewKey, str]) -> bool:
        """Whether step ``step``'s panorama shows an overridden view."""
        keys = self.shown.get(step)
        if keys is None:
            viewpoint = self.steps[step - 1].viewpoint
            keys = self.shown[step] = frozenset((self.scan, viewpoint, view) for view in self.views[step - 1])
        return not keys.isdisjoint(overrides)

    def with_edits(self, step: int, overrides: Mapping[ViewKey, str]) -> tuple[Panorama, list[str]]:
        """Step ``step``'s panorama and candidate captions with ``overrides`` applied (the base
        panorama and caption list themselves, not copies, if it shows none of them: read only)."""
        if not self.shows(step, overrides):
            return self.panoramas[step - 1], self.captions[step - 1]
        stored, views = self.steps[step - 1], self.views[step - 1]
        captions = [overrides.get((self.scan, stored.viewpoint, view), caption)
                    for view, caption in zip(views, self.captions[step - 1])]
        objects = self.objects[step - 1] if self.objects else None
        return step_panorama(stored.view, views, captions, self.options, self.phrases[step - 1], objects), captions

    def touches_history(self, step: int, overrides: Mapping[ViewKey, str]) -> bool:
        """Whether a step before ``step`` shows an overridden view of this episode's scan."""
        return any(self.first_seen.get(key[1:], step) < step for key in overrides if key[0] == self.scan)

    def overlaid(self, overrides: Mapping[ViewKey, str]) -> "EpisodeHistory":
        """This history with ``overrides`` applied everywhere, as its base: the steps that show an
        overridden view re-rendered once (this history itself when none does). Records that build
        on the same fixes (an export's set) then re-render only the steps their own edits touch."""
        overrides = self.shown_overrides(overrides)
        if not overrides:
            return self
        panoramas, captions, finished = list(self.panoramas), list(self.captions), list(self.finished)
        for number, stored in enumerate(self.steps, start=1):
            if self.shows(number, overrides):
                panoramas[number - 1], captions[number - 1] = self.with_edits(number, overrides)
                finished[number - 1] = step_prompt("", number, panoramas[number - 1]) + answer_of(captions[number - 1], stored.choice)
        return replace(self, panoramas=panoramas, captions=captions, finished=finished, prefixes={}, base_prompts={},
                       shown=dict(self.shown))

    def shown_overrides(self, overrides: Mapping[ViewKey, str]) -> dict[ViewKey, str]:
        """The entries of ``overrides`` whose view a step of this history shows (one lookup per
        shown view, however many ``overrides`` holds)."""
        keys = ((self.scan, viewpoint, view) for viewpoint, view in self.first_seen)
        return {key: overrides[key] for key in keys if key in overrides}

    def prompt_with(self, step: int, overrides: Mapping[ViewKey, str], panorama: Panorama | None = None) -> str:
        """The prompt of ``step`` with ``overrides`` applied everywhere (history answers included),
        or with ``panorama`` as that step's own panorama when given."""
        history = PromptHistory(self.instruction)
        for number, stored in enumerate(self.steps[: step - 1], start=1):
            if self.shows(number, overrides):
                shown, captions = self.with_edits(number, overrides)
                history.commit(shown, answer_of(captions, stored.choice))
            else:
                history.finished.append(self.finished[number - 1])
        return history.prompt(panorama or self.with_edits(step, overrides)[0])
