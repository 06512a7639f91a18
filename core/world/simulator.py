"""A discrete R2R simulator over a `Dataset`: reset, observe candidates, step, stop.

It mirrors what the Matterport3D simulator gives a LangNav agent: the current viewpoint and view,
the navigable candidates in the simulator's order (LANGNAV_FORMAT §3) each with its view
(pointId) and caption. Captions come from any `CaptionSource`, so edit overlays plug in here.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass, field

from core.errors import ConfigError, LangNavError, UnknownIdError
from core.world.captions import CaptionSource, ViewCaption
from core.world.dataset import Dataset
from core.world.episodes import Episode
from core.world.views import start_view, view_elevation, view_heading

NO_EPISODE = "the simulator has no episode: call reset() first"


@dataclass(frozen=True)
class Candidate:
    """A navigable neighbour as the agent sees it now (``index`` = rank in candidate order)."""

    index: int
    viewpoint: str
    view: int
    heading: float
    elevation: float
    distance: float
    caption: ViewCaption


@dataclass
class SimState:
    """Where the agent is: scan, viewpoint, current view, and the viewpoints visited so far with
    the view each was entered through (``views[0]`` is the start view)."""

    scan: str
    viewpoint: str
    view: int
    path: list[str] = field(default_factory=list)
    views: list[int] = field(default_factory=list)
    start_heading: float = 0.0
    stopped: bool = False

    def trajectory(self) -> list[list]:
        """Leaderboard trajectory ``[[viewpoint, heading, elevation], ...]`` (§10)."""
        return trajectory_entries(self.path, self.views, self.start_heading)


def trajectory_entries(path: list[str], views: list[int], start_heading: float) -> list[list]:
    """``[[viewpoint, heading, elevation]]``: the start with the episode heading, then each
    move with the heading and elevation of the view it was made through."""
    entries = [[path[0], float(start_heading), 0.0]]
    for viewpoint, view in zip(path[1:], views[1:]):
        entries.append([viewpoint, view_heading(view), view_elevation(view)])
    return entries


class Simulator:
    """Drives one agent through one episode at a time.

    ``captions`` defaults to the dataset's files; pass a `CaptionOverlay` to see edited text.
    """

    def __init__(self, dataset: Dataset, captions: CaptionSource | None = None):
        self.dataset = dataset
        self.captions: CaptionSource = captions or dataset.captions
        self.episode: Episode | None = None
        self.instruction_index = 0
        self._state: SimState | None = None

    def reset(self, episode: Episode, instruction_index: int = 0) -> SimState:
        """Place the agent at the episode's start, facing its heading on the horizon row."""
        episode.instr_id(instruction_index)  # validates the index
        self.dataset.graph(episode.scan).position(episode.start)
        self.episode, self.instruction_index = episode, instruction_index
        view = start_view(episode.heading)
        self._state = SimState(episode.scan, episode.start, view, [episode.start], [view], episode.heading)
        return self.state

    @property
    def state(self) -> SimState:
        if self._state is None:
            raise LangNavError(NO_EPISODE)
        return self._state

    @property
    def instruction(self) -> str:
        """The current instruction's text (a `LangNavError` before `reset`, as `state`)."""
        if self.episode is None:
            raise LangNavError(NO_EPISODE)
        return self.episode.instructions[self.instruction_index]

    def candidates(self) -> list[Candidate]:
        """Navigable neighbours of the current viewpoint in candidate order, with captions."""
        state = self.state
        graph = self.dataset.graph(state.scan)
        return [
            Candidate(i, b.viewpoint, b.view, b.heading, b.elevation, b.distance,
                      self.captions.caption(state.scan, state.viewpoint, b.view))
            for i, b in enumerate(graph.bearings(state.viewpoint))
        ]

    def step(self, candidate: Candidate | int) -> SimState:
        """Move to a candidate (or its index, an int); the current view becomes its pointId.
        To stop, call `stop`. Raises `ConfigError` for anything else (a bool, a string, None),
        `UnknownIdError` for a candidate not navigable from here, `LangNavError` after a stop."""
        state = self.state
        if state.stopped:
            raise LangNavError("the episode has stopped: call reset() to start another")
        index = _candidate_index(candidate)
        options = self.dataset.graph(state.scan).bearings(state.viewpoint)
        if not 0 <= index < len(options) or (
            isinstance(candidate, Candidate) and options[index].viewpoint != candidate.viewpoint
        ):
            raise UnknownIdError(f"candidate {candidate!r} is not navigable from {state.viewpoint}")
        chosen = options[index]
        state.viewpoint, state.view = chosen.viewpoint, chosen.view
        state.path.append(chosen.viewpoint)
        state.views.append(chosen.view)
        return state

    def stop(self) -> SimState:
        """End the episode where the agent stands."""
        self.state.stopped = True
        return self.state


def _candidate_index(candidate: object) -> int:
    """The index a `Simulator.step` argument names: a `Candidate`'s, or an integer (numpy's too;
    not a bool, which Python counts as an int)."""
    if isinstance(candidate, Candidate):
        return candidate.index
    if isinstance(candidate, bool) or not hasattr(type(candidate), "__index__"):
        raise ConfigError("candidate", candidate, "a Candidate from candidates() or its index (an int); "
                          "call stop() to stop")
    return operator.index(candidate)  # type: ignore[call-overload]
