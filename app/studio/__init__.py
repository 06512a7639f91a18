"""The studio: a Gradio 6 app to browse runs, replay steps, edit captions, re-run and curate.

`build_app(StudioConfig(...))` returns the ``gr.Blocks``; `langnav studio` (app/commands/studio.py)
builds the config from the command line and launches it.
"""

from app.studio.config import StudioConfig
from app.studio.layout import build_app

__all__ = ["StudioConfig", "build_app"]
