"""R2R-style instructions that agree with the true geometry and scene of a path.

A path is first turned into `events` (turns with their true direction, rooms left and entered,
hallways, staircases up or down, landmarks passed, the stop condition) computed from positions
and the ground-truth rooms and objects; each of the three instructions then words the same
events differently (verbs, connectives, how much detail). Turn words ("left", "right",
"around") occur only in turn clauses, in the order of the true turns.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from core.procgen.captions import ORDINALS
from core.procgen.houses import House, Viewpoint
from core.procgen.layout import FLOOR_HEIGHT
from core.procgen.objects import footprint
from core.world.views import wrap_angle

TURN_THRESHOLD = math.radians(50.0)
AROUND_THRESHOLD = math.radians(140.0)
_ROOM = {"stairs": "stairway", "closet": "closet", "porch": "porch"}


@dataclass(frozen=True)
class Event:
    """One thing that happens along a path: ``kind`` and its value (a direction, room, object)."""

    kind: str
    value: str = ""
    step: int = 0

    def to_json(self) -> dict:
        return {"kind": self.kind, "value": self.value, "step": self.step}


def move_heading(a: Viewpoint, b: Viewpoint) -> float:
    """Heading of the move a → b (``atan2(dx, dy)``, radians)."""
    return math.atan2(b.x - a.x, b.y - a.y) % (2 * math.pi)


def turn_of(before: float, after: float) -> str | None:
    """``left``, ``right``, ``around`` or None (straight on) for a change of heading."""
    rel = wrap_angle(after - before)
    if abs(rel) >= AROUND_THRESHOLD:
        return "around"
    if abs(rel) >= TURN_THRESHOLD:
        return "right" if rel > 0 else "left"
    return None


def path_turns(house: House, path: list[str], heading: float) -> list[tuple[int, str]]:
    """The true turns of a path as (move index, direction): the first move is compared with the
    start heading, every later move with the one before it. Moves are measured between
    consecutive viewpoints that are not doorways (a doorway is walked through, not turned in),
    and a turn is attributed to the move that leaves the viewpoint where it happens."""
    vps = [house.viewpoint(v) for v in path]
    keep = [i for i, v in enumerate(vps) if v.role != "door" or i in (0, len(vps) - 1)]
    turns, facing = [], heading
    for a, b in zip(keep, keep[1:]):
        direction = move_heading(vps[a], vps[b])
        turn = turn_of(facing, direction)
        if turn:
            turns.append((a, turn))
        facing = direction
    return turns


def path_events(house: House, path: list[str], heading: float) -> list[Event]:
    """The events of a path walked from ``path[0]`` facing ``heading``."""
    vps = [house.viewpoint(v) for v in path]
    rooms = {r.id: r for r in house.plan.rooms}
    events: list[Event] = []
    turns = dict(path_turns(house, path, heading))
    here = rooms[vps[0].room].kind
    start = here
    stop_landmark = _landmark(house, vps[-1], set(), reach=1.4)
    for i in range(len(vps) - 1):
        a, b = vps[i], vps[i + 1]
        if i in turns:
            events.append(Event("turn", turns[i], i))
        rise = b.ground - a.ground
        if abs(rise) > 0.5:
            level = ORDINALS[int(round(vps[-1].ground / FLOOR_HEIGHT))] if vps[-1].role != "stairs" else ""
            if not events or events[-1].kind != "stairs":
                events.append(Event("stairs", ("up" if rise > 0 else "down") + (f":{level}" if level else ""), i))
            here = "stairs"
            continue
        if b.role == "door":
            continue
        kind = rooms[b.room].kind
        if kind == here and kind != "hallway" and (not events or events[-1].kind == "turn") and i < len(vps) - 2:
            events.append(Event("forward", kind, i))
        if kind != here:
            if here == start and i <= 2 and start not in ("hallway", "stairs") and not any(e.kind == "exit" for e in events):
                events.append(Event("exit", start, i))
            events.append(Event("hall" if kind == "hallway" else "enter", kind, i))
            here = kind
        landmark = _landmark(house, b, exclude={e.value for e in events if e.kind == "pass"} | {stop_landmark})
        if landmark and i < len(vps) - 2 and kind != "hallway":
            events.append(Event("pass", landmark, i))
    events.append(Event("stop", _stop_phrase(house, vps, rooms), len(vps) - 1))
    return events


def _landmark(house: House, vp: Viewpoint, exclude: set[str], reach: float = 1.6) -> str | None:
    """The biggest floor object of the viewpoint's room within ``reach`` metres of it."""
    near = []
    for obj in house.objects:
        if obj.room != vp.room or obj.info.mount not in ("floor", "centre") or obj.kind in exclude or obj.kind == "rug":
            continue
        box = footprint(obj)
        gap = math.hypot(max(box.x0 - vp.x, 0, vp.x - box.x1), max(box.y0 - vp.y, 0, vp.y - box.y1))
        if gap <= reach:
            near.append((-(obj.w * obj.d), gap, obj.id, obj.kind))
    return min(near)[3] if near else None


def _stop_phrase(house: House, vps: list[Viewpoint], rooms) -> str:
    goal = vps[-1]
    kind = rooms[goal.room].kind
    if goal.role == "stairs":
        before = vps[-2]
        if goal.ground > before.ground + 0.5:
            return "at the top of the stairs"
        if goal.ground < before.ground - 0.5:
            return "at the bottom of the stairs"
        return "on the stairs"
    if goal.role == "door":
        door = next(d for d in house.plan.doors if d.floor == goal.floor and math.dist(d.centre, (goal.x, goal.y)) < 1e-2)
        other = rooms[door.b].kind if rooms[door.a].kind == kind else rooms[door.a].kind
        target = other if other != "hallway" else kind
        return f"in the doorway of the {_ROOM.get(target, target)}"
    landmark = _landmark(house, goal, set(), reach=1.4)
    if landmark:
        return f"next to the {landmark}|{kind}"
    return f"in the {_ROOM.get(kind, kind)}"


# --- wording --------------------------------------------------------------------------------

_TURN = {"left": ("turn left", "take a left", "make a left", "go left"),
         "right": ("turn right", "take a right", "make a right", "go right"),
         "around": ("turn around", "turn around", "turn all the way around", "turn around")}
_EXIT = ("exit the {room}", "walk out of the {room}", "leave the {room}", "go out of the {room}")
_ENTER = ("walk into the {room}", "enter the {room}", "go into the {room}", "head into the {room}")
_HALL = ("walk down the hallway", "go down the hall", "continue down the hallway", "head down the hallway")
_STAIRS = {"up": ("walk up the stairs", "go up the stairs", "climb the stairs", "head up the staircase"),
           "down": ("walk down the stairs", "go down the stairs", "take the stairs down", "head down the staircase")}
_FORWARD = ("walk straight ahead", "walk forward", "walk across the {room}", "go straight", "continue forward")
_PASS = ("walk past the {obj}", "go past the {obj}", "pass the {obj}", "walk by the {obj}")
_STOP = ("stop {where}", "wait {where}", "stop once you are {where}", "stand {where}")
_JOIN = (" and ", ", then ", ", ", " and then ")


def word_instruction(events: list[Event], rng: random.Random, style: int) -> str:
    """One instruction for the events. Style 0 words every event, style 1 drops landmarks passed,
    style 2 is terse (turns, stairs, the last room and the stop)."""
    clauses = []
    for event in events:
        if style >= 1 and event.kind == "pass":
            continue
        if style == 2 and event.kind in ("exit", "hall") and event is not events[-2]:
            continue
        clauses.append(_clause(event, rng))
    sentences, current = [], []
    for clause in clauses:
        current.append(clause)
        if len(current) >= rng.choice((2, 2, 3)):
            sentences.append(_sentence(current, rng))
            current = []
    if current:
        sentences.append(_sentence(current, rng))
    return " ".join(sentences) + rng.choice(("", " "))


def _sentence(clauses: list[str], rng: random.Random) -> str:
    text = clauses[0]
    for clause in clauses[1:]:
        text += rng.choice(_JOIN) + clause
    return text[0].upper() + text[1:] + "."


def _clause(event: Event, rng: random.Random) -> str:
    room = _ROOM.get(event.value, event.value)
    if event.kind == "turn":
        return rng.choice(_TURN[event.value])
    if event.kind == "exit":
        return rng.choice(_EXIT).format(room=room)
    if event.kind == "enter":
        return rng.choice(_ENTER).format(room=room)
    if event.kind == "hall":
        return rng.choice(_HALL)
    if event.kind == "stairs":
        direction, _, level = event.value.partition(":")
        clause = rng.choice(_STAIRS[direction])
        return clause + (f" to the {level} floor" if level and rng.random() < 0.5 else "")
    if event.kind == "pass":
        return rng.choice(_PASS).format(obj=event.value)
    if event.kind == "forward":
        return rng.choice(_FORWARD).format(room=room)
    where, _, kind = event.value.partition("|")
    if kind and rng.random() < 0.4:
        where = f"{where} in the {_ROOM.get(kind, kind)}"
    return rng.choice(_STOP).format(where=where)


def instructions_for(house: House, path: list[str], heading: float, rng: random.Random) -> tuple[list[str], list[Event]]:
    """Three instructions for a path (and the events they word)."""
    events = path_events(house, path, heading)
    return [word_instruction(events, rng, style) for style in range(3)], events
