"""The docs' Replay screenshots that `bench_studio.py --screenshots` does not take:
docs/images/studio-ledger.png (docs/world.md), docs/images/studio-explain.png (docs/benchmarks/studio.md)
and the README's docs/images/studio-rerun.png with docs/images/studio-rerollout.png.

Usage (against a studio that is already serving the embedded world, e.g.
``LANGNAV_HOME=/tmp/shots-home langnav studio --port 7871``, the home `bench_studio.py --home` used):

    .venv/bin/python bench/docs_screenshots.py --url http://127.0.0.1:7871/ \
        [--ledger 1322_0:1] [--explain EPISODE:STEP] [--rerun 1368_0:2] [--edit '4=TEXT']
        [--shots ledger,explain,rerun] [--out docs/images]

Drives Debian's Chromium with Playwright (tests/studio/browser.py) on the first run of the list:

* **ledger**: opens the episode at the step (``--ledger``, default 1322_0 step 1), ticks "show the
  world's ledger", waits for the tags and saves the candidate cards (the ``#cards`` element);
* **explain**: opens the episode at the step (``--explain``, default: the first wrong step of the
  longest failed episode, as `bench_studio.py` picks it), clicks "explain (caption occlusion)",
  "token attributions" and, in the blame panel, "blame this failure", waits for each result and
  saves the full page;
* **rerun** and **rerollout**: opens the episode at the step (``--rerun``), makes one probe of a
  candidate's caption (``--edit``), clicks "re-run decision" and saves the full page
  (studio-rerun.png), then "re-run from here" and saves it again (studio-rerollout.png). The
  default is a wrong caption fixed: on run 1 of the embedded world and the shipped model, episode
  1368_0 step 2 took #2, and candidate #4, the teacher's, read "a bedroom leading to a bedroom"
  where the world's ledger has "a hallway leading to a bedroom" (the instruction says "continue
  down the hallway"); with that true caption the decision flips to #4 and the re-rollout from there
  succeeds. `bench/restore_probes.py` lists the failures one true caption fixes (pick another
  there for another model). The episode's edit history must hold that edit alone: use a home
  where it has no edits (the script stops, saying so, when the history holds more).

Prints the episode and step of each screenshot.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.bench_studio import run_of  # noqa: E402
from tests.studio.browser import chromium, choose, explain_step, new_page, table_column  # noqa: E402


def episode_step(text: str) -> tuple[str, int]:
    """``EPISODE:STEP`` (e.g. ``1322_0:1``) as (episode id, step); else an argparse error."""
    episode, _, step = text.rpartition(":")
    if not episode or not step.isdigit() or int(step) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected EPISODE:STEP with a step of at least 1, e.g. 1322_0:1")
    return episode, int(step)


def candidate_edit(text: str) -> tuple[int, str]:
    """``N=CAPTION`` (e.g. ``4=a hallway leading to a bedroom``) as (candidate, caption); else an argparse error."""
    number, _, caption = text.partition("=")
    if not number.strip().isdigit() or not caption.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: expected CANDIDATE=CAPTION, e.g. 4=a hallway leading to a bedroom")
    return int(number), caption.strip()


SHOTS = ("ledger", "explain", "rerun")


def shot_names(text: str) -> tuple[str, ...]:
    """A comma-separated subset of `SHOTS`; else an argparse error."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names or set(names) - set(SHOTS):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a comma-separated subset of {','.join(SHOTS)}")
    return names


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
    explain_step(page)
    page.get_by_text("blame: which caption caused this failure?").click()
    page.locator("#blame").click()
    page.wait_for_function("() => document.querySelector('#blame-summary').innerText.includes('first wrong step')",
                           timeout=300_000)
    page.screenshot(path=str(out), full_page=True, animations="disabled")


def rerun_shots(page, edit: tuple[int, str], out: Path) -> None:
    """Probe candidate ``edit[0]``'s caption with ``edit[1]``, re-run the decision and save the page
    (studio-rerun.png); re-run from here and save it again (studio-rerollout.png)."""
    candidate, caption = edit
    choose(page, "edit-candidate", f"#{candidate}")
    page.locator("#new-caption textarea").fill(caption)
    page.locator("#rerun-decision").click()
    page.wait_for_function("(text) => document.querySelector('#pending').innerText.includes(text) && "
                           "document.querySelector('#comparison .js-plotly-plot')", arg=caption)
    page.wait_for_function("() => !document.querySelector('.pending, .generating')")
    edits = len(table_column(page, "history", 0))
    if edits != 1:
        raise SystemExit(f"the episode's edit history holds {edits} edits, not this one alone: "
                         "serve a home where it has no edits")
    page.mouse.move(0, 0)  # no hover colour on the button just clicked
    page.screenshot(path=str(out / "studio-rerun.png"), full_page=True, animations="disabled")
    page.locator("#rerun-from-here").click()
    page.locator("#rerollout-metrics table").wait_for()
    page.locator("#map").scroll_into_view_if_needed()
    page.screenshot(path=str(out / "studio-rerollout.png"), full_page=True, animations="disabled")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default="http://127.0.0.1:7860/")
    parser.add_argument("--ledger", type=episode_step, default=("1322_0", 1), help="EPISODE:STEP of studio-ledger.png")
    parser.add_argument("--explain", type=episode_step, default=None,
                        help="EPISODE:STEP of studio-explain.png (default: the longest failure's first wrong step)")
    parser.add_argument("--rerun", type=episode_step, default=("1368_0", 2),
                        help="EPISODE:STEP of studio-rerun.png and studio-rerollout.png")
    parser.add_argument("--edit", type=candidate_edit, default=(4, "a hallway leading to a bedroom"),
                        help="the probe made there, CANDIDATE=CAPTION")
    parser.add_argument("--shots", type=shot_names, default=SHOTS, help=f"which to take (default {','.join(SHOTS)})")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "images")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with chromium() as browser:
        page = new_page(browser, args.url, width=1400, height=1000)
        run = run_of(page)
        where = {"ledger": args.ledger, "explain": args.explain or ("explain" in args.shots and longest_failure(page)),
                 "rerun": args.rerun}
        take = {"ledger": lambda p: ledger_shot(p, args.out / "studio-ledger.png"),
                "explain": lambda p: explain_shot(p, args.out / "studio-explain.png"),
                "rerun": lambda p: rerun_shots(p, args.edit, args.out)}
        for name in args.shots:  # each in a fresh session
            page.context.close()
            page = new_page(browser, args.url, width=1400, height=1000)
            open_step(page, args.url, run, *where[name])
            take[name](page)
            print(f"run {run}: {name} = episode {where[name][0]} step {where[name][1]}"
                  + (f", #{args.edit[0]} probed with {args.edit[1]!r}" if name == "rerun" else "") + f"; in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
