"""What `langnav eval` says on a terminal: a line before a model loads (a 7B model loads for a
minute and decides for minutes, and nothing was printed meanwhile) and a bar that counts the
decisions within an instruction; in a pipe or a log, nothing."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest

pytest.importorskip("torch")

REPO_ROOT = Path(__file__).resolve().parents[2]


def _eval_stderr(world_root: Path, terminal: bool) -> str:
    """stderr of `langnav eval --policy lm --limit 1` on ``world_root``, through a pseudo-terminal or a pipe."""
    command = [sys.executable, "-m", "app.cli", "eval", "--data", str(world_root), "--split", "val_seen",
               "--policy", "lm", "--limit", "1", "--dtype", "float32"]
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    if not terminal:
        return subprocess.run(command, cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=300).stderr
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 160, 0, 0))  # a window, as a terminal has: tqdm sizes its bar by it
    process = subprocess.Popen(command, cwd=REPO_ROOT, env=env, stdout=subprocess.DEVNULL, stderr=follower)
    os.close(follower)
    chunks = []
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the terminal closed: the command is done
            break
        if not chunk:
            break
        chunks.append(chunk)
    process.wait(timeout=300)
    os.close(leader)
    return b"".join(chunks).decode("utf-8", "replace")


def test_eval_says_it_is_loading_the_model_on_a_terminal_only(synthetic_world):
    terminal = _eval_stderr(synthetic_world.root, terminal=True)
    assert "eval: loading the model (default) in float32" in terminal
    assert "step 1, 1 decision" in terminal  # the bar shows decisions within an instruction, from the first
    piped = _eval_stderr(synthetic_world.root, terminal=False)
    assert "loading the model" not in piped and "decision" not in piped


def test_the_decision_count_redraws_on_the_first_decision_then_at_most_once_a_second():
    import io

    from tqdm import tqdm

    from app.output import DecisionReporter

    class Step:
        def __init__(self, step):
            self.step = step

    stream = io.StringIO()
    bar = tqdm(total=3, file=stream, ncols=100, mininterval=3600)
    report = DecisionReporter(bar, every=3600)
    for step in (1, 2, 3):
        report(Step(step))
    shown = stream.getvalue()
    assert "step 1, 1 decision]" in shown and "2 decisions" not in shown  # drawn once: the first
    bar.refresh()  # the next redraw (the bar's own, at an instruction's end) carries the count so far
    assert "step 3, 3 decisions" in stream.getvalue()
    bar.close()


def test_the_decision_count_draws_nothing_before_the_bars_delay():
    """The studio's first-run bar waits a second (a reused run is no work): a decision drawn
    before then left a bar tqdm never closed, half-drawn in a log, the next line written onto it."""
    import io

    from tqdm import tqdm

    from app.output import DecisionReporter

    class Step:
        step = 1

    stream = io.StringIO()
    bar = tqdm(total=2, file=stream, ncols=100, delay=3600, leave=True)
    report = DecisionReporter(bar)
    report(Step())
    bar.update(2)
    bar.close()
    assert stream.getvalue() == ""  # not shown, so nothing left unfinished
