"""Real-browser test of an --images-dir's pictures on the Replay cards: files of the names
users have (``.JPG``) shown, and a file Pillow refuses (over its decompression-bomb limit)
made that card's reason, the rest of the step shown."""

from __future__ import annotations

import dataclasses

import pytest
from PIL import Image

from tests.studio.browser import chromium, new_page, skip_without_chromium
from tests.studio.conftest import serve

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(autouse=True)
def _needs_chromium():
    skip_without_chromium()


def _a_step_with_two_views(studio, run_id):
    """(instr_id, step-1 context) of the run's first episode whose first step offers two views."""
    from app.studio.session import Session

    for row in studio.episode_rows(run_id):
        context, _ = studio._context(studio.open(Session(), run_id, row.instr_id))  # noqa: SLF001
        if len({item.candidate.view for item in context.panorama.candidates}) > 1:
            return row.instr_id, context
    raise AssertionError("no episode of the run offers two views at its first step")


def test_cards_show_upper_case_files_and_say_why_a_huge_one_is_not_shown(studio_config, tmp_path, monkeypatch):
    """Step 1 of an episode with its first candidate's picture over Pillow's size
    limit and the others saved as ``.JPG``: before, the step failed with Pillow's
    DecompressionBombError in an error toast and no cards (and ``.JPG`` files showed as caption
    cards); now that card says "picture unreadable" with the reason in its title, the others
    show their pictures."""
    from app.studio.callbacks import Studio
    from core.world.images import DirectoryImages

    studio = Studio(studio_config)
    instr_id, context = _a_step_with_two_views(studio, studio_config.run_id)
    views = [item.candidate.view for item in context.panorama.candidates]
    viewpoint = context.observation.viewpoint
    folder = tmp_path / "pictures" / context.observation.scan
    folder.mkdir(parents=True)
    for view in views:
        Image.new("RGB", (40, 24), (200, 30, 30)).save(folder / f"{viewpoint}_{view}.JPG", format="JPEG")
    Image.new("L", (64, 48)).save(folder / f"{viewpoint}_{views[0]}.png")  # looked for before .JPG
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)  # 3072 pixels: over twice the limit; the 40x24 JPEGs are under it
    config = dataclasses.replace(studio_config, images=DirectoryImages(tmp_path / "pictures"))
    with serve(config) as url, chromium() as browser:
        page = new_page(browser, f"{url}?run={studio_config.run_id}&episode={instr_id}&step=1", ready="#cards .ln-card")
        first = page.locator('#cards [data-candidate="0"]')
        assert first.locator(".ln-textcard").inner_text() == "picture unreadable"
        reason = first.locator(".ln-t-wrong").get_attribute("title")
        assert f"{viewpoint}_{views[0]}.png: too large to read (Image size (3072 pixels) exceeds limit" in reason
        shown = {views[i] for i in range(1, len(views)) if page.locator(f'#cards [data-candidate="{i}"] img.ln-crop').count()}
        assert shown == set(views[1:]) - {views[0]}
        assert page.locator(".toast-body").count() == 0
