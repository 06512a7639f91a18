"""Direction phrases relative to the current view (LANGNAV_FORMAT §5, exact text)."""

from __future__ import annotations

from core.world.views import HEADING_BINS


def view_offset(current_view: int, candidate_view: int) -> tuple[int, int]:
    """(dh, de): heading bins to turn (wrapped into [−6, 6]) and elevation rows to tilt."""
    dh = candidate_view % HEADING_BINS - current_view % HEADING_BINS
    if abs(dh) > 6:
        dh -= 12 * (1 if dh > 0 else -1)
    return dh, candidate_view // HEADING_BINS - current_view // HEADING_BINS


def direction_phrase(current_view: int, candidate_view: int) -> str:
    """The phrase that introduces a candidate, e.g. ``"To your 30 degree right and 30 degree up is, "``."""
    dh, de = view_offset(current_view, candidate_view)
    if abs(dh) == 6:
        heading = "To your back"
    elif dh > 0:
        heading = f"To your {30 * dh} degree right"
    elif dh < 0:
        heading = f"To your {30 * -dh} degree left"
    else:
        heading = "To your straight ahead"
    if de == 0:
        return heading + " is, "
    tilt = f"{30 * de} degree up" if de > 0 else f"{30 * -de} degree down"
    return f"{heading} and {tilt} is, "
