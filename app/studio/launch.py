"""Serving a built studio: the ``launch()`` arguments every launch uses (CLI, tests, benchmark).

Gradio 6 takes ``css`` at ``launch()``; the studio also never shares (no tunnel), hides the API
page and binds where it is told (127.0.0.1 unless the user asks otherwise).
"""

from __future__ import annotations

from typing import Any

from app.studio.views import STYLE

#: Enter in the step box goes to the typed step, as Tab (leaving the box) does; the focus stays
#: in the box (Gradio's slider commits its number only when the box loses focus)
STEP_BOX_ENTER = """<script>
document.addEventListener("keydown", (event) => {
  const box = event.target;
  if (event.key === "Enter" && box instanceof HTMLInputElement && box.matches("#step-slider input[type=number]")) {
    event.preventDefault();
    box.blur();
    box.focus();
  }
});
</script>"""


def launch_kwargs(extra: dict[str, Any] | None = None, export_dir: Any = None) -> dict[str, Any]:
    """Keyword arguments of ``Blocks.launch``: studio CSS, no sharing, no server-side rendering,
    127.0.0.1 by default; ``export_dir`` is allowed for downloads."""
    settings: dict[str, Any] = {"css": STYLE, "head": STEP_BOX_ENTER, "share": False, "server_name": "127.0.0.1", "ssr_mode": False,
                                "footer_links": ["gradio"], "allowed_paths": [str(export_dir)] if export_dir else []}
    settings.update(extra or {})
    return settings
