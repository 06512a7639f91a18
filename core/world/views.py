"""The 36-view convention and the simulator's candidate geometry (LANGNAV_FORMAT §3).

A viewpoint's panorama is 36 discrete views: ``view = heading_bin + 12 * row`` with
``heading_bin`` in 0..11 (30° steps, clockwise, bin 0 = +y) and ``row`` 0 = looking down (−30°),
1 = horizon, 2 = up (+30°). Pure functions only; angles are radians unless a name says degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

VIEWS_PER_VIEWPOINT = 36
HEADING_BINS = 12
VIEW_STEP = math.radians(30.0)
#: a view sees a neighbour whose horizontal angle from the view's centre is within this
VISIBLE_HALF_ANGLE = math.radians(40.0)
ROW_THRESHOLD = math.radians(15.0)


def heading_of(dx: float, dy: float) -> float:
    """Heading of a displacement: ``atan2(dx, dy)`` in [0, 2π) (0 = +y, clockwise)."""
    return _full_turn_modulo(math.atan2(dx, dy))


def _full_turn_modulo(angle: float) -> float:
    """``angle mod 2π`` strictly below 2π (a tiny negative angle would otherwise round up to 2π)."""
    turned = angle % (2 * math.pi)
    return 0.0 if turned >= 2 * math.pi else turned


def elevation_of(dx: float, dy: float, dz: float) -> float:
    """Elevation of a displacement: ``atan2(dz, hypot(dx, dy))`` in [−π/2, π/2]."""
    return math.atan2(dz, math.hypot(dx, dy))


def heading_bin(heading: float) -> int:
    """The 30° bin nearest to a heading: ``round(heading / 30°) mod 12``."""
    return round(heading / VIEW_STEP) % HEADING_BINS


def elevation_row(elevation: float) -> int:
    """Row of an elevation: 0 if below −15°, 2 if above +15°, else 1 (horizon)."""
    if elevation < -ROW_THRESHOLD:
        return 0
    if elevation > ROW_THRESHOLD:
        return 2
    return 1


def point_id(heading: float, elevation: float) -> int:
    """The view index that looks at a neighbour seen at this heading and elevation."""
    return heading_bin(heading) + HEADING_BINS * elevation_row(elevation)


def start_view(heading: float) -> int:
    """The view at the start of an episode: nearest heading bin, horizon row."""
    return heading_bin(heading) + HEADING_BINS


def view_heading(view: int) -> float:
    """Centre heading of a view (radians, [0, 2π))."""
    return VIEW_STEP * (view % HEADING_BINS)


def view_elevation(view: int) -> float:
    """Centre elevation of a view (radians: −30°, 0 or +30°)."""
    return VIEW_STEP * (view // HEADING_BINS - 1)


def wrap_angle(angle: float) -> float:
    """An angle wrapped into [−π, π)."""
    return _full_turn_modulo(angle + math.pi) - math.pi


@dataclass(frozen=True)
class NeighbourBearing:
    """Where a navigable neighbour lies as seen from the current viewpoint."""

    viewpoint: str
    heading: float
    elevation: float
    distance: float

    @property
    def view(self) -> int:
        """The neighbour's pointId (the view that looks at it)."""
        return point_id(self.heading, self.elevation)


def candidate_order(bearings: Iterable[NeighbourBearing]) -> list[NeighbourBearing]:
    """Neighbours in the order the R2R simulator lists them as candidates.

    Views 0..35 are scanned in order; a view sees each neighbour within ±40° of its centre
    heading, and meets them by ``sqrt(rel_heading² + rel_elevation²)``; a neighbour's rank is the
    first time any view meets it. Ties keep the input order (Python's sort is stable).
    """
    pending: Sequence[NeighbourBearing] = list(bearings)
    ordered: list[NeighbourBearing] = []
    seen: set[str] = set()
    for view in range(VIEWS_PER_VIEWPOINT):
        centre_h, centre_e = view_heading(view), view_elevation(view)
        met = []
        for bearing in pending:
            rel_h = wrap_angle(bearing.heading - centre_h)
            if bearing.viewpoint in seen or abs(rel_h) > VISIBLE_HALF_ANGLE:
                continue
            met.append((math.hypot(rel_h, bearing.elevation - centre_e), bearing))
        for _, bearing in sorted(met, key=lambda item: item[0]):
            seen.add(bearing.viewpoint)
            ordered.append(bearing)
        if len(seen) == len(pending):
            break
    return ordered
