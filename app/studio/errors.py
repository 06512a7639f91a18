"""The one place where user-caused failures become studio messages.

Callbacks are wrapped with `shown_as_gr_error`: a `LangNavError` (bad path, unknown episode,
empty caption, stale edit…) becomes a ``gr.Error`` with the same one-line message, which the
browser shows as a toast. Callbacks whose outputs include the widgets the person is typing into
(the edit panel) use `shown_as_warning` instead: the message is a warning toast and every output
stays as it was, so a refused edit never marks those inputs as failed or covers them. Anything
else is a bug and propagates (Gradio logs it).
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


def shown_as_warning(fn: F) -> F:
    """Wrap a callback so a `LangNavError` reaches a browser as a ``gr.Warning`` toast and no
    output changes (``gr.skip()``): for user mistakes in the edit panel (an edit equal to the
    current caption, nothing to undo), where an error would cover the inputs with error badges.
    The session (``gr.State``, changed in place) keeps whatever the callback did before failing.
    A call from an API client (``gradio_client`` sends ``x-gradio-user: api``), or one without a
    ``gr.Request`` argument, gets the ``gr.Error`` as `shown_as_gr_error` gives it."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except LangNavError as exc:
            request = next((a for a in (*args, *kwargs.values()) if isinstance(a, gr.Request)), None)
            if request is None or request.headers.get("x-gradio-user") == "api":
                raise as_gr_error(exc) from exc
            gr.Warning(str(exc), duration=12)
            return gr.skip()

    return wrapper  # type: ignore[return-value]
