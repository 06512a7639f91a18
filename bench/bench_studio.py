"""Studio benchmark (Playwright driving Debian's Chromium against a real `langnav studio` process).

    .venv/bin/python bench/bench_studio.py [--data DIR] [--model DIR] [--home DIR] [--limit N]
        [--reruns 20] [--port 7870] [--screenshots docs/images]

Starts ``langnav studio`` as a subprocess (defaults: the embedded world and the shipped default
model, with ``$LANGNAV_HOME`` = ``--home``), waits until it serves, then measures:

1. **first page load**: ``page.goto`` until the episodes table's first cell is rendered, in a
   fresh browser context (median of 3 loads);
2. **re-run latency**: from clicking "re-run decision" (a new caption each time, at the first wrong
   step of the longest failed episode) until the before/after probabilities are rendered in the Plotly
   chart (its data changed and the pending list shows the new caption): p50 / p95 / mean;
3. **resident memory** of the studio process (VmRSS and VmHWM from /proc) with the model loaded,
   after the re-runs.

With ``--screenshots DIR`` it also saves ``studio-browse.png``, ``studio-replay.png`` and
``studio-corrections.png`` there (the last after the re-runs: their 20 edits made into an exported
set). The README's ``studio-rerun.png`` and ``studio-rerollout.png`` are not these re-runs' (20 timing
edits of one caption): `bench/docs_screenshots.py` writes them, a wrong caption fixed.
Prints one line per figure and a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from tests.studio.browser import chromium, choose, export_accepted_set, new_page, table_column  # noqa: E402


def run_of(page) -> str:
    """The run id chosen in the Browse tab's run dropdown (its label reads ``run N · …``)."""
    label = page.locator("#run-choice input").input_value()
    return label.split("·", 1)[0].replace("run", "").strip()


def start_studio(args: argparse.Namespace, home: Path) -> subprocess.Popen:
    command = [sys.executable, "-m", "app.cli", "studio", "--port", str(args.port)]
    for flag in ("data", "model", "limit"):
        value = getattr(args, flag)
        if value is not None:
            command += [f"--{flag}", str(value)]
    env = {**os.environ, "LANGNAV_HOME": str(home), "GRADIO_ANALYTICS_ENABLED": "False", "HF_HUB_OFFLINE": "1",
           "NO_PROXY": "localhost,127.0.0.1"}
    print("starting:", " ".join(command), file=sys.stderr)
    return subprocess.Popen(command, cwd=REPO, env=env, stderr=sys.stderr, stdout=sys.stderr)


def wait_until_served(url: str, process: subprocess.Popen, seconds: float) -> float:
    started = time.perf_counter()
    while time.perf_counter() - started < seconds:
        if process.poll() is not None:
            raise SystemExit(f"the studio exited with code {process.returncode}")
        try:
            with urllib.request.urlopen(url, timeout=5):
                return time.perf_counter() - started
        except (urllib.error.URLError, OSError):
            time.sleep(0.5)
    raise SystemExit(f"the studio did not answer at {url} within {seconds:.0f} s")


def memory_mib(pid: int) -> dict[str, float]:
    """VmRSS (now) and VmHWM (peak) of a process, MiB."""
    values = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            values[key] = int(rest.split()[0]) / 1024
    return values


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))
    return ordered[index]


_PLOT_DATA = "() => { const p = document.querySelector('#comparison .js-plotly-plot'); " \
             "return p && p.data ? JSON.stringify(Array.from(p.data, t => Array.from(t.x || []))) : ''; }"


def measure(url: str, reruns: int, shots: Path | None) -> dict[str, object]:
    results: dict[str, object] = {}
    with chromium() as browser:
        loads = []
        for _ in range(3):
            started = time.perf_counter()
            page = new_page(browser, url)
            loads.append(time.perf_counter() - started)
            page.context.close()
        results["first_page_load_s"] = statistics.median(loads)
        page = new_page(browser, url, width=1400, height=1000)
        page.locator("#outcome").get_by_text("failure", exact=True).click()
        page.wait_for_function("() => !document.querySelector('#episodes').innerText.includes('success')")
        if shots:
            page.screenshot(path=str(shots / "studio-browse.png"), full_page=True)
        choose(page, "sort-by", "steps")
        page.locator("#descending input").check()
        page.wait_for_timeout(1500)
        instr_id, wrong = (table_column(page, "episodes", c)[0] for c in (0, 4))
        page.goto(f"{url}?run={run_of(page)}&episode={instr_id}&step={wrong or 1}")
        page.locator("#instruction .ln-instruction").wait_for()
        page.locator("#map .js-plotly-plot .main-svg").first.wait_for()
        page.locator("#probabilities .js-plotly-plot .main-svg").first.wait_for()
        if shots:
            page.screenshot(path=str(shots / "studio-replay.png"), full_page=True)
        timings = []
        for n in range(reruns):
            text = f"a long hallway with a wooden door number {n}"
            choose(page, "edit-candidate", "#0")
            page.locator("#new-caption textarea").fill(text)
            previous = page.evaluate(_PLOT_DATA)
            started = time.perf_counter()
            page.locator("#rerun-decision").click()
            page.wait_for_function(
                f"(prev) => {{ const d = ({_PLOT_DATA})(); return d && d !== prev && "
                f"document.querySelector('#pending').innerText.includes({json.dumps(text)}); }}", arg=previous)
            timings.append(time.perf_counter() - started)
        if shots:
            page.get_by_role("tab", name="Corrections").click()
            export_accepted_set(page, "benchmark set")
            page.locator("#export-manifest .cm-line span").first.wait_for()  # the manifest's syntax colours shown
            page.screenshot(path=str(shots / "studio-corrections.png"), full_page=True)
        results.update(rerun_p50_s=statistics.median(timings), rerun_p95_s=percentile(timings, 0.95),
                       rerun_mean_s=statistics.fmean(timings), reruns=len(timings))
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default=None, help="dataset directory (default: the embedded world)")
    parser.add_argument("--model", default=None, help="model directory (default: assets/default_model)")
    parser.add_argument("--home", type=Path, default=None, help="LANGNAV_HOME for the studio (default: a new temporary one)")
    parser.add_argument("--limit", type=int, default=None, help="instructions evaluated on launch (default: all, as a plain launch)")
    parser.add_argument("--reruns", type=int, default=20, help="re-run clicks measured (default 20)")
    parser.add_argument("--port", type=int, default=7870)
    parser.add_argument("--screenshots", type=Path, default=None, help="save screenshots of the main views here")
    args = parser.parse_args()
    home = args.home or Path(tempfile.mkdtemp(prefix="langnav-bench-home-"))
    if args.screenshots:
        args.screenshots.mkdir(parents=True, exist_ok=True)
    url = f"http://127.0.0.1:{args.port}/"
    started = time.perf_counter()
    process = start_studio(args, home)
    try:
        served_after = wait_until_served(url, process, 1800)
        results = {"startup_to_serving_s": served_after, **measure(url, args.reruns, args.screenshots),
                   **{f"{k}_mib": v for k, v in memory_mib(process.pid).items()}}
    finally:
        process.terminate()
        process.wait(timeout=60)
    results.update(machine=f"{platform.machine()}, {os.cpu_count()} CPUs", total_s=time.perf_counter() - started,
                   data=args.data or "embedded world", model=args.model or "assets/default_model", limit=args.limit)
    print(f"startup (world, model, evaluation, serving): {results['startup_to_serving_s']:.1f} s")
    print(f"first page load (median of 3): {results['first_page_load_s'] * 1000:.0f} ms")
    print(f"re-run click -> new probabilities rendered: p50 {results['rerun_p50_s'] * 1000:.0f} ms, "
          f"p95 {results['rerun_p95_s'] * 1000:.0f} ms, mean {results['rerun_mean_s'] * 1000:.0f} ms over {results['reruns']}")
    print(f"studio resident memory: {results.get('VmRSS_mib', 0):.0f} MiB now, {results.get('VmHWM_mib', 0):.0f} MiB peak")
    print(json.dumps(results, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
