"""Serving a built studio: the ``launch()`` arguments every launch uses (CLI, tests, benchmark).

Gradio 6 takes ``css`` and ``theme`` at ``launch()``; the studio also never shares (no tunnel), hides the API
page and binds where it is told (127.0.0.1 unless the user asks otherwise).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

from app.studio.views import STYLE

if TYPE_CHECKING:  # gradio is imported when a theme is built, not with this module
    import gradio as gr

#: The step scrubber by keyboard. Gradio's slider commits a step (its ``release`` event) only
#: when the mouse lets go of the bar or the number box loses focus: here Enter in the number box
#: goes to the typed step (focus kept in the box), a typed step past either end is taken as that
#: end (Gradio refused it with an error over the whole screen), and arrow/Home/End/Page keys on
#: the bar go to the step they moved it to once the key is let go.
STEP_KEYS = """<script>
document.addEventListener("keydown", (event) => {
  const box = event.target;
  if (!(box instanceof HTMLInputElement && box.matches("#step-slider input[type=number]"))) { return; }
  if (event.key !== "Enter" && event.key !== "Tab") { return; }
  const bar = box.closest("#step-slider").querySelector("input[type=range]");
  const low = Number(bar ? bar.min : box.min), high = Number(bar ? bar.max : box.max), typed = Number(box.value);
  if (box.value !== "" && Number.isFinite(typed) && Number.isFinite(low) && Number.isFinite(high)) {
    const kept = Math.min(Math.max(Math.round(typed), low), high);
    if (kept !== typed) { box.value = String(kept); box.dispatchEvent(new Event("input", {bubbles: true})); }
  }
  if (event.key === "Enter") {
    event.preventDefault();
    box.blur();
    box.focus();
  }
});
document.addEventListener("keyup", (event) => {
  const bar = event.target;
  const moves = ["ArrowLeft", "ArrowRight", "ArrowUp", "ArrowDown", "Home", "End", "PageUp", "PageDown"];
  if (moves.includes(event.key) && bar instanceof HTMLInputElement && bar.matches("#step-slider input[type=range]")) {
    bar.dispatchEvent(new PointerEvent("pointerup", {bubbles: true}));
  }
});
</script>"""


def studio_theme() -> gr.themes.Base:
    """Gradio's default theme with text that meets WCAG 2's contrast minimum (4.5:1): the primary
    buttons a darker orange of the same hue (white on the default ``primary_500`` is 2.8:1, on its
    hover ``primary_600`` 3.6:1; on ``primary_700`` 5.2:1, hovered ``primary_800`` 7.3:1), and
    softer text (the footer, a slider's bounds, block info) one grey darker (``neutral_500``,
    4.8:1 on white, where the default ``neutral_400`` is 1.9:1)."""
    import gradio as gr

    return gr.themes.Default().set(
        button_primary_background_fill="*primary_700", button_primary_background_fill_dark="*primary_700",
        button_primary_background_fill_hover="*primary_800", button_primary_background_fill_hover_dark="*primary_800",
        button_primary_border_color="*primary_700", button_primary_border_color_dark="*primary_700",
        button_primary_border_color_hover="*primary_800", button_primary_border_color_hover_dark="*primary_800",
        body_text_color_subdued="*neutral_500")


def launch_kwargs(extra: dict[str, Any] | None = None, export_dir: Any = None) -> dict[str, Any]:
    """Keyword arguments of ``Blocks.launch``: studio CSS and theme (`studio_theme`), no sharing,
    no server-side rendering, 127.0.0.1 by default; ``export_dir`` is allowed for downloads."""
    settings: dict[str, Any] = {"css": STYLE, "theme": studio_theme(), "head": STEP_KEYS, "share": False,
                                "server_name": "127.0.0.1", "ssr_mode": False, "footer_links": ["gradio"], "allowed_paths": [str(export_dir)] if export_dir else []}
    settings.update(extra or {})
    return settings


def keep_loaded_out_of_collections() -> int:
    """Collect garbage once, then move every object alive now to the collector's permanent
    generation (`gc.freeze`), returning how many: call it when the studio is loaded (dataset,
    model, run, built app; ~310,000 objects on R2R val_seen), so the full collections that come
    now and then while serving walk only the objects made since (on a 1,021-episode run one took
    180–300 ms, ~0.1 ms after). Frozen objects are still freed when nothing refers to them; only
    a reference cycle among them that becomes garbage later stays in memory."""
    import gc

    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def bypass_proxy_for(host: str) -> None:
    """Add ``host``, ``localhost`` and ``127.0.0.1`` to this process's ``NO_PROXY`` and
    ``no_proxy`` (keeping what they hold). Gradio's launch checks that the app answers at its
    local URL with httpx, which honours ``http_proxy``/``HTTPS_PROXY``: with a proxy set and the
    studio's host not exempted, the check went to the proxy and the launch failed ("Connection
    refused", or the proxy's 502). Call it before ``launch``."""
    wanted = [host, "localhost", "127.0.0.1"]
    for key in ("NO_PROXY", "no_proxy"):
        present = [name.strip() for name in os.environ.get(key, "").split(",") if name.strip()]
        os.environ[key] = ",".join(present + [name for name in dict.fromkeys(wanted) if name not in present])
