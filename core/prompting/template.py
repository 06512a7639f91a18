"""The exact LangNav prompt (LANGNAV_FORMAT §6) as structured objects and as text.

`build_panorama` turns the simulator's candidates into a `Panorama` (direction groups, view
descriptions, ambiguity flags); `PromptHistory` accumulates finished steps and renders the prompt
of the current step. By construction, prompt(t) + answer(t) is a prefix of prompt(t+1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from core.prompting.directions import direction_phrase
from core.world.captions import ViewCaption
from core.world.simulator import Candidate

HEAD = (
    "You are a navigation agent who must navigate according to instructions given only "
    "descriptions of your current position via natural language. The natural language "
    "description is sometimes incorrect."
)
STOP_ANSWER = "Stop"
ANSWER_TAIL = "You chose:\n"  # every prompt ends with it; the model writes its answer after it
TRAJECTORY_MARK = "### Trajectory:\n"  # the prompt's line after the instruction, before Step 1
OBJECT_FIELDS = ("coordinates", "obj_class", "caption")
_MIN_BOX_AREA = 50.0
_MIN_CONFIDENCE = 0.5


@dataclass(frozen=True)
class PromptOptions:
    """How views are described: object details off by default (LangNav's released setting)."""

    object_details: bool = False
    object_fields: tuple[str, ...] = OBJECT_FIELDS

    def __post_init__(self) -> None:
        from core.errors import ConfigError

        unknown = set(self.object_fields) - set(OBJECT_FIELDS)
        if unknown or not self.object_fields:
            raise ConfigError("object_fields", self.object_fields, f"a non-empty subset of {OBJECT_FIELDS}")

    def as_dict(self) -> dict[str, Any]:
        return {"object_details": self.object_details, "object_fields": list(self.object_fields)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> PromptOptions:
        """The inverse of `as_dict`; missing keys (or None) take the defaults."""
        data = data or {}
        return cls(bool(data.get("object_details", False)), tuple(data.get("object_fields", OBJECT_FIELDS)))


def describe_view(caption: ViewCaption, options: PromptOptions = PromptOptions()) -> str:
    """The text of one view: ``global_cap``, plus ``"\\nDetails:\\n"`` and one line per object
    when object details are on (small *and* unconfident objects skipped, duplicates dropped)."""
    if not options.object_details:
        return caption.global_cap
    return caption.global_cap + "\nDetails:\n" + "\n".join(object_lines(caption, options))


def object_lines(caption: ViewCaption, options: PromptOptions) -> list[str]:
    """The ``Details:`` lines of a view (`describe_view`): one per object, small *and*
    unconfident ones skipped, duplicates dropped."""
    lines: list[str] = []
    for obj in caption.dense_cap:
        if obj.area < _MIN_BOX_AREA and _confidence(obj.confidence) < _MIN_CONFIDENCE:
            continue
        line = " - ".join(getattr(obj, name) for name in options.object_fields)
        if line not in lines:
            lines.append(line)
    return lines


def identical_captions(views: Sequence[int], captions: Sequence[str]) -> list[bool]:
    """Per candidate: does another candidate with a *different* view have the same caption?"""
    return [any(t == text and views[j] != view for j, t in enumerate(captions)) for view, text in zip(views, captions)]


def _confidence(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return 0.0


@dataclass(frozen=True)
class PanoramaCandidate:
    """A candidate as written into the prompt, with the ambiguity the studio should show.

    ``shares_view``: another candidate has the same view (so the same caption).
    ``identical_caption``: another candidate with a *different* view has the same caption.
    """

    candidate: Candidate
    direction: str
    description: str
    shares_view: bool
    identical_caption: bool

    @property
    def answer(self) -> str:
        """The answer text that selects this candidate: its global caption."""
        return self.candidate.caption.global_cap


@dataclass(frozen=True)
class Panorama:
    """One step's panorama: candidates in candidate order and the text the model reads."""

    current_view: int
    candidates: tuple[PanoramaCandidate, ...]
    groups: tuple[tuple[str, tuple[str, ...]], ...]

    @property
    def text(self) -> str:
        return "\n\n".join(phrase + "\n" + "\n".join(members) for phrase, members in self.groups)


def build_panorama(current_view: int, candidates: Sequence[Candidate], options: PromptOptions = PromptOptions()) -> Panorama:
    """Group candidates by direction phrase (groups in candidate order, descriptions deduplicated)."""
    views = [c.view for c in candidates]
    identical = identical_captions(views, [c.caption.global_cap for c in candidates])
    entries = []
    groups: dict[str, list[str]] = {}
    for i, candidate in enumerate(candidates):
        phrase = direction_phrase(current_view, candidate.view)
        description = describe_view(candidate.caption, options)
        shares = views.count(candidate.view) > 1
        entries.append(PanoramaCandidate(candidate, phrase, description, shares, identical[i]))
        members = groups.setdefault(phrase, [])
        if description not in members:
            members.append(description)
    return Panorama(current_view, tuple(entries), tuple((p, tuple(m)) for p, m in groups.items()))


def step_header(step: int) -> str:
    return f"Step {step}:\n\n"


def step_prompt(prefix: str, step: int, panorama: Panorama) -> str:
    """The prompt at 1-based ``step``: the history's ``prefix`` (`PromptHistory.prefix`), then the
    step's header and panorama, ending where the model writes its answer."""
    return prefix + step_header(step) + panorama.text + "\n\n" + ANSWER_TAIL


@dataclass
class PromptHistory:
    """The growing prompt of one episode: instruction plus finished steps.

    ``prompt(panorama)`` is the exact text the model reads at the next step; ``commit`` appends
    the finished step with its answer (a candidate's global caption or ``Stop``).
    """

    instruction: str
    finished: list[str] = field(default_factory=list)

    @property
    def step(self) -> int:
        """1-based number of the step about to be decided."""
        return len(self.finished) + 1

    def prefix(self) -> str:
        """Everything before ``Step {t}:`` of the current step."""
        text = HEAD + "\n\n### Instruction:\n" + self.instruction + "\n\n" + TRAJECTORY_MARK
        return text + "".join(s + "\n\n" for s in self.finished)

    def prompt(self, panorama: Panorama) -> str:
        return step_prompt(self.prefix(), self.step, panorama)

    def commit(self, panorama: Panorama, answer: str) -> None:
        self.finished.append(step_prompt("", self.step, panorama) + answer)


def head_length(prompt: str) -> int:
    """Characters of ``prompt``'s head and instruction, up to and including the
    ``### Trajectory:\\n`` line the template wrote after the instruction (0 when there is none).

    That line is the last one that follows a blank line and is followed by ``Step 1:`` and a blank
    line: the instruction (raw user text, any characters) comes before it, and after it every line
    that follows a blank line is the template's own (a step header, a direction phrase, ``You
    chose:``), as captions are single non-blank lines. So an instruction holding the marker's text
    never moves it."""
    at = prompt.rfind("\n\n" + TRAJECTORY_MARK + step_header(1))
    return at + 2 + len(TRAJECTORY_MARK) if at >= 0 else 0


def answer_text(panorama: Panorama, choice: int | None) -> str:
    """The answer that selects candidate ``choice`` (its global caption), or ``Stop`` for None."""
    return STOP_ANSWER if choice is None else panorama.candidates[choice].answer
