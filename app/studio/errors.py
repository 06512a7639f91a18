"""The one place where user-caused failures become studio messages.

Callbacks are wrapped with `shown_as_gr_error`: a `LangNavError` (bad path, unknown episode,
empty caption, stale edit…) becomes a ``gr.Error`` with the same one-line message, which the
browser shows as a toast. Anything else is a bug and propagates (Gradio logs it).
"""

from __future__ import annotations

import functools
from typing import Any, Callable, TypeVar

import gradio as gr

from core.errors import LangNavError

F = TypeVar("F", bound=Callable[..., Any])


def as_gr_error(exc: LangNavError) -> gr.Error:
    """The ``gr.Error`` shown for a user error (its message, unchanged)."""
    return gr.Error(str(exc), duration=12)


def shown_as_gr_error(fn: F) -> F:
    """Wrap a callback so a `LangNavError` reaches the browser as a ``gr.Error`` message."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except LangNavError as exc:
            raise as_gr_error(exc) from exc

    return wrapper  # type: ignore[return-value]
