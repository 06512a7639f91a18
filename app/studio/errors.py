"""The one place where user-caused failures become studio messages.

Callbacks are wrapped with `shown_as_gr_error`: a `LangNavError` (bad path, unknown episode,
empty caption, stale edit…) becomes a ``gr.Error`` with the same one-line message, which the
browser shows as a toast (Gradio renders a toast's message as HTML, so a browser's message is
escaped here: a caption, a set name or a link's ``?run=<a href=…>`` quoted in it shows as text;
API clients get the plain text). Callbacks whose outputs include the widgets the person is typing into
(the edit panel) use `shown_as_warning` instead: the message is a warning toast and every output
stays as it was, so a refused edit never marks those inputs as failed or covers them. Anything
else is a bug and propagates (Gradio logs it with its traceback); a user error prints nothing on
the studio's console (``print_exception=False``): it is the person's message, not a fault.
"""

from __future__ import annotations

import functools
import html
from typing import Any, Callable, TypeVar

import gradio as gr

from core.errors import LangNavError
from core.textfiles import reveal_controls

F = TypeVar("F", bound=Callable[..., Any])


def toast_text(message: str) -> str:
    """``message`` as a toast shows it: text, never markup (toasts render HTML)."""
    return html.escape(reveal_controls(message), quote=False)


def warn(message: str) -> None:
    """Show ``message`` (which may quote untrusted text) as a warning toast."""
    gr.Warning(toast_text(message), duration=12)


def request_argument(args: tuple[Any, ...] = (), kwargs: dict[str, Any] | None = None) -> gr.Request | None:
    """The ``gr.Request`` among a callback's arguments (None when it takes none)."""
    return next((a for a in (*args, *(kwargs or {}).values()) if isinstance(a, gr.Request)), None)


def current_request(args: tuple[Any, ...] = (), kwargs: dict[str, Any] | None = None) -> gr.Request | None:
    """The ``gr.Request`` of the event being handled: a callback's own argument, else Gradio's
    context for the running event (None outside an event)."""
    found = request_argument(args, kwargs)
    if found is not None:
        return found
    try:
        from gradio.context import LocalContext
    except ImportError:  # pragma: no cover (a Gradio without it: treated as a browser, i.e. escaped)
        return None
    return LocalContext.request.get(None)


def from_api_client(request: gr.Request | None) -> bool:
    """Whether the event came from ``gradio_client`` (it sends ``x-gradio-user: api``)."""
    return request is not None and request.headers.get("x-gradio-user") == "api"


def as_gr_error(exc: LangNavError, request: gr.Request | None = None) -> gr.Error:
    """The ``gr.Error`` shown for a user error: its one-line message, escaped for a browser's
    toast, as it is for an API client."""
    message = str(exc) if from_api_client(request) else toast_text(str(exc))
    return gr.Error(message, duration=12, print_exception=False)


def warn_or_raise(exc: LangNavError, request: gr.Request | None) -> None:
    """A user error as a browser should see it, a warning toast; raised as `as_gr_error` for an
    API client (``gradio_client``) or a call without a ``gr.Request``."""
    if request is None or from_api_client(request):
        raise as_gr_error(exc, request) from exc
    warn(str(exc))


def shown_as_gr_error(fn: F) -> F:
    """Wrap a callback so a `LangNavError` reaches the browser as a ``gr.Error`` message."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except LangNavError as exc:
            raise as_gr_error(exc, current_request(args, kwargs)) from exc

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
            warn_or_raise(exc, request_argument(args, kwargs))
            return gr.skip()

    return wrapper  # type: ignore[return-value]
