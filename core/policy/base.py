"""The agent interface: a `Policy` sees only `reset` and `act` (habitat-lab's Agent).

Torch-free: the evaluator, the studio and the trainer share these types.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from core.prompting.template import Panorama
from core.world.episodes import Episode


@dataclass(frozen=True)
class Observation:
    """What the agent is given at one step: the instruction, where it is, the panorama the
    templater built (candidates with captions) and the exact prompt text."""

    episode: Episode
    instruction_index: int
    step: int
    scan: str
    viewpoint: str
    view: int
    path: tuple[str, ...]
    panorama: Panorama
    prompt: str

    @property
    def instruction(self) -> str:
        return self.episode.instructions[self.instruction_index]

    @property
    def instr_id(self) -> str:
        return self.episode.instr_id(self.instruction_index)


@dataclass(frozen=True)
class Action:
    """A decision: move to candidate ``choice`` (its index) or stop (``choice is None``).

    ``details`` holds JSON-serialisable explanation (probabilities, generated text, …) that the
    rollout keeps per step.
    """

    choice: int | None
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def is_stop(self) -> bool:
        return self.choice is None


@runtime_checkable
class Policy(Protocol):
    """An agent. ``reset`` starts an episode; ``act`` decides one step."""

    name: str

    def reset(self, episode: Episode, instruction_index: int) -> None: ...

    def act(self, observation: Observation) -> Action: ...
