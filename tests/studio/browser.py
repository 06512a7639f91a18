"""Driving the studio in Debian's Chromium with Playwright (shared by the browser tests and the
benchmark). ``playwright install`` cannot download browsers here; the system Chromium is used.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
TIMEOUT_MS = 60_000
AXE_ENV = "LANGNAV_AXE_JS"
AXE_FILE = Path("axe-core") / "axe.min.js"


def chromium_missing() -> str | None:
    """Why the browser tests cannot run here, or None when they can."""
    if not CHROMIUM.exists() and shutil.which("chromium") is None:
        return "Debian's Chromium is not installed (apt-get install -y chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright Python package is not installed (pip install playwright)"
    return None


@contextmanager
def chromium() -> Iterator[object]:
    """A headless Chromium browser (closed afterwards)."""
    from playwright.sync_api import sync_playwright

    executable = str(CHROMIUM) if CHROMIUM.exists() else shutil.which("chromium")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


def new_page(browser, url: str, dialogs: list[str] | None = None, width: int = 1400, height: int = 1000,
             ready: str | None = "[data-testid='cell-0-0']", color_scheme: str = "light"):
    """A fresh context and page at ``url``, waiting for ``ready`` (default: the episodes table's
    first cell). Any JavaScript dialog (an XSS symptom) is recorded in ``dialogs`` and dismissed.
    ``color_scheme`` is the one the browser prefers: ``"dark"`` makes Gradio serve its dark theme."""
    context = browser.new_context(viewport={"width": width, "height": height}, accept_downloads=True,
                                  color_scheme=color_scheme)
    page = context.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    if dialogs is not None:
        page.on("dialog", lambda dialog: (dialogs.append(dialog.message), dialog.dismiss()))
    page.goto(url)
    if ready:
        page.locator(ready).first.wait_for()
    return page


def table_column(page, elem_id: str, column: int) -> list[str]:
    """Texts of one column of a Dataframe (by its elem_id), top to bottom."""
    cells = page.locator(f"#{elem_id} [data-testid^='cell-'][data-testid$='-{column}']")
    return [cells.nth(i).inner_text().strip() for i in range(cells.count())]


def choose(page, elem_id: str, option_text: str) -> None:
    """Pick the first option of a Dropdown (by elem_id) whose label contains ``option_text``."""
    page.locator(f"#{elem_id} input").click()
    page.get_by_role("option").filter(has_text=option_text).first.click()


def open_episode_by_row(page, row: int = 0) -> None:
    """Click a row of the episodes table and wait for the replay view's cards."""
    page.get_by_test_id(f"cell-{row}-0").first.click()
    page.locator("#cards .ln-card").first.wait_for()


def explain_step(page) -> None:
    """On the Replay tab: "explain (caption occlusion)" then "token attributions", waiting for each
    result (the cards' Δlog p, the attributions' chosen answer and instruction, and their summary in words)."""
    page.locator("#explain").click()
    page.wait_for_function("() => document.querySelector('#cards').innerText.includes('Δlog p')")
    page.locator("#attribute").click()
    page.wait_for_function("() => { const a = document.querySelector('#attributions'); "
                           "return a && a.innerText.includes('chose') && a.innerText.includes('Instruction:'); }")
    page.locator("#attribution-summary li").first.wait_for()


def plot_series(page, elem_id: str) -> list[list[float]]:
    """The x values of every trace of a Plotly plot (by the gr.Plot elem_id)."""
    page.locator(f"#{elem_id} .js-plotly-plot .main-svg").first.wait_for()
    return page.evaluate(
        f"() => Array.from(document.querySelector('#{elem_id} .js-plotly-plot').data, t => Array.from(t.x || []))")


def export_accepted_set(page, name: str) -> None:
    """On the Corrections tab: build a set ``name`` from the edit log, submit it, accept all its
    items and export it, waiting for each step's status and for the export's file link."""
    page.locator("#set-name textarea").fill(name)
    page.locator("#build-set").click()
    for button, status in (("submit-set", "draft"), ("accept-all", "submitted"), ("export-set", "accepted")):
        page.wait_for_function("(s) => document.querySelector('#set-items').innerText.includes(s)", arg=status)
        page.locator(f"#{button}").click()
    page.locator("#export-file a").first.wait_for()


def skip_without_chromium() -> None:
    """Skip the calling test when the browser tests cannot run here (`chromium_missing` says why)."""
    import pytest

    reason = chromium_missing()
    if reason:
        pytest.skip(reason)


def axe_script() -> Path | None:
    """Where axe-core's ``axe.min.js`` is, looked for at run time: the file named by
    ``$LANGNAV_AXE_JS``, else ``node_modules/axe-core`` of the repository or of the current
    directory, else npm's global ``node_modules``; None when none of them has it."""
    if os.environ.get(AXE_ENV):
        named = Path(os.environ[AXE_ENV])
        return named if named.is_file() else None
    roots = [Path(__file__).resolve().parents[2] / "node_modules", Path.cwd() / "node_modules"]
    if shutil.which("npm"):
        found = subprocess.run(["npm", "root", "-g"], capture_output=True, text=True, timeout=30, check=False)
        if found.returncode == 0 and found.stdout.strip():
            roots.append(Path(found.stdout.strip()))
    return next((root / AXE_FILE for root in roots if (root / AXE_FILE).is_file()), None)


def axe_missing() -> str | None:
    """Why the accessibility checks cannot run here, or None when they can."""
    if axe_script() is None:
        return (f"axe-core is not installed (npm install axe-core@4, or set ${AXE_ENV} to its axe.min.js)")
    return None


def axe_violations(page, rules: list[str], within: list[str] | None = None, outcome: str = "violations") -> list[dict]:
    """axe-core's violations of ``rules`` (rule ids, e.g. ``color-contrast``) on the page as it is
    now, limited to the elements matched by the CSS selectors ``within`` when given (the studio's
    own markup, leaving Gradio's components out). Each is ``{"id", "impact", "nodes": [{"target",
    "html", "summary"}]}``; a selector that matches nothing is an AssertionError (a check of nothing
    would pass). It waits for Gradio's updates to land first: an output being updated is dimmed
    (``.pending``, opacity 0.2), which axe would read as low contrast, and comes back over 150 ms
    (a CSS transition, waited out too: axe once read a tag at 4.36:1 at opacity 0.77). ``outcome="incomplete"``
    gives, in the same form, what axe could not decide instead (for contrast: text over a
    gradient, an image or a layer it cannot see through), which passes a check of violations."""
    page.wait_for_function("() => !document.querySelector('.pending, .generating')")
    page.wait_for_function("() => !document.getAnimations().some(a => a instanceof CSSTransition)")
    for selector in within or []:
        assert page.locator(selector).count(), f"axe: {selector!r} matches nothing on the page"
    if not page.evaluate("() => typeof window.axe !== 'undefined'"):
        page.add_script_tag(path=str(axe_script()))
    context = {"include": [[selector] for selector in within]} if within else None
    return page.evaluate(
        """async ([context, rules, outcome]) => {
             const result = await axe.run(context || document, {runOnly: {type: 'rule', values: rules}});
             return result[outcome].map(v => ({id: v.id, impact: v.impact, nodes: v.nodes.map(
               n => ({target: n.target.join(' '), html: n.html, summary: n.failureSummary}))}));
           }""", [context, rules, outcome])
