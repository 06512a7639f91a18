"""Screenshot of the studio's Sweeps tab (docs/images/studio-sweeps.png) and how long the sweep took.

Usage (against a studio that is already serving, e.g. ``langnav studio --limit 16 --port 7881``):

    .venv/bin/python bench/sweeps_screenshot.py --url http://127.0.0.1:7881/ \
        --rules 'hallway -> staircase' --rules drop-details [--limit 16] [--out docs/images/studio-sweeps.png]

Drives Debian's Chromium with Playwright (tests/studio/browser.py): opens the Sweeps tab, types
the rules, runs the sweep on the first run of the list, waits for the per-slice table and chart,
and saves a full-page screenshot. Prints the click-to-result wall time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.studio.browser import chromium, new_page, table_column  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default="http://127.0.0.1:7860/")
    parser.add_argument("--rules", action="append", default=[], help="a rule (repeatable)")
    parser.add_argument("--limit", type=int, default=None, help="episode limit of the sweep (default: all)")
    parser.add_argument("--no-rerollout", action="store_true")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "images" / "studio-sweeps.png")
    args = parser.parse_args()
    rules = args.rules or ["hallway -> staircase", "drop-details"]
    with chromium() as browser:
        page = new_page(browser, args.url, width=1400, height=1100)
        page.get_by_role("tab", name="Sweeps").click()
        page.locator("#sweep-rules textarea").fill("\n".join(rules))
        if args.limit:
            page.locator("#sweep-limit input").fill(str(args.limit))
        if args.no_rerollout:
            page.locator("#sweep-rerollout input").uncheck()
        started = time.perf_counter()
        page.locator("#run-sweep").click()
        page.locator("#sweep-summary b").first.wait_for(timeout=600_000)
        page.locator("#sweep-chart .js-plotly-plot .main-svg").first.wait_for()
        elapsed = time.perf_counter() - started
        slices = table_column(page, "sweep-slices", 0)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(args.out), full_page=True)
    print(f"sweep of {len(rules)} rule(s), limit {args.limit or 'all'}: click -> table and chart in {elapsed:.1f} s; "
          f"slices: {', '.join(slices)}; screenshot {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
