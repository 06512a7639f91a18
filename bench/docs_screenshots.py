"""The docs' Replay screenshots that `bench_studio.py --screenshots` does not take:
docs/images/studio-ledger.png (docs/world.md) and docs/images/studio-explain.png (docs/benchmarks/studio.md).

Usage (against a studio that is already serving the embedded world, e.g.
``LANGNAV_HOME=/tmp/shots-home langnav studio --port 7871``, the home `bench_studio.py --home` used):

    .venv/bin/python bench/docs_screenshots.py --url http://127.0.0.1:7871/ \
        [--ledger 1322_0:1] [--explain EPISODE:STEP] [--out docs/images]

Drives Debian's Chromium with Playwright (tests/studio/browser.py) on the first run of the list:

* **ledger**: opens the episode at the step (``--ledger``, default 1322_0 step 1), ticks "show the
  world's ledger", waits for the tags and saves the candidate cards (the ``#cards`` element);
* **explain**: opens the episode at the step (``--explain``, default: the first wrong step of the
  longest failed episode, as `bench_studio.py` picks it), clicks "explain (caption occlusion)",
  "token attributions" and, in the blame panel, "blame this failure", waits for each result and
  saves the full page.

Prints the episode and step of each screenshot.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.bench_studio import run_of  # noqa: E402
from tests.studio.browser import chromium, choose, new_page, table_column  # noqa: E402


def episode_step(text: str) -> tuple[str, int]:
    """``EPISODE:STEP`` (e.g. ``1322_0:1``) as (episode id, step); else an argparse error."""
    episode, _, step = text.rpartition(":")
    if not episode or not step.isdigit() or int(step) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected EPISODE:STEP with a step of at least 1, e.g. 1322_0:1")
    return episode, int(step)


def longest_failure(page) -> tuple[str, int]:
    """The longest failed episode of the Browse table and its first wrong step (1 when none is listed)."""
    page.locator("#outcome").get_by_text("failure", exact=True).click()
    page.wait_for_function("() => !document.querySelector('#episodes').innerText.includes('success')")
    choose(page, "sort-by", "steps")
    page.locator("#descending input").check()
    page.wait_for_timeout(1500)
    episode, wrong = (table_column(page, "episodes", c)[0] for c in (0, 4))
    return episode, int(wrong or 1)


def open_step(page, url: str, run: str, episode: str, step: int) -> None:
    """Go to the Replay view of ``episode`` at ``step`` (deep link) and wait for its cards and charts."""
    page.goto(f"{url}?run={run}&episode={episode}&step={step}")
    page.locator("#instruction .ln-instruction").wait_for()
    page.locator("#cards .ln-card").first.wait_for()
    page.locator("#map .js-plotly-plot .main-svg").first.wait_for()


def ledger_shot(page, out: Path) -> None:
    """Tick the ledger checkbox and save the cards with their ledger tags."""
    page.locator("#show-ledger input").check()
    page.wait_for_function("() => document.querySelector('#cards').innerText.includes('ledger:')")
    page.locator("#cards").screenshot(path=str(out), animations="disabled")


def explain_shot(page, out: Path) -> None:
    """Run occlusion, token attributions and blame on the open step; save the full page."""
    page.locator("#explain").click()
    page.wait_for_function("() => document.querySelector('#cards').innerText.includes('Δlog p')")
    page.locator("#attribute").click()
    page.wait_for_function("() => { const a = document.querySelector('#attributions'); "
                           "return a && a.innerText.includes('chose'); }")
    page.get_by_text("blame: which caption caused this failure?").click()
    page.locator("#blame").click()
    page.wait_for_function("() => document.querySelector('#blame-summary').innerText.includes('first wrong step')",
                           timeout=300_000)
    page.screenshot(path=str(out), full_page=True, animations="disabled")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default="http://127.0.0.1:7860/")
    parser.add_argument("--ledger", type=episode_step, default=("1322_0", 1), help="EPISODE:STEP of studio-ledger.png")
    parser.add_argument("--explain", type=episode_step, default=None,
                        help="EPISODE:STEP of studio-explain.png (default: the longest failure's first wrong step)")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "images")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with chromium() as browser:
        page = new_page(browser, args.url, width=1400, height=1000)
        run = run_of(page)
        explain = args.explain or longest_failure(page)
        open_step(page, args.url, run, *args.ledger)
        ledger_shot(page, args.out / "studio-ledger.png")
        page.context.close()
        page = new_page(browser, args.url, width=1400, height=1000)
        open_step(page, args.url, run, *explain)
        explain_shot(page, args.out / "studio-explain.png")
    print(f"run {run}: studio-ledger.png = episode {args.ledger[0]} step {args.ledger[1]}; "
          f"studio-explain.png = episode {explain[0]} step {explain[1]}; in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
