"""Fixtures of the studio tests: a small world, a tiny real LM, a real SQLite file with a run.

* ``studio_world``: the synthetic six-viewpoint scan (tests/conftest.py) written once per module,
  with one caption made hostile (``<img src=x onerror=alert(1)>``) so every view is checked for
  escaping.
* ``tiny_lm``: a `LlamaForCausalLM` of the ``tiny`` preset built from a config with a BPE
  tokenizer trained in-process on the world's prompts (untrained weights: its choices are
  arbitrary but deterministic; tests compute every expectation independently).
* ``studio_config``: a real SQLite database under ``tmp_path`` holding one evaluated run of the
  tiny LM on ``val_seen``, and a `StudioConfig` around them (policy factory = the tiny LM).
* ``no_thread_outlives_its_test`` (autouse): a test whose threads (a served app's, a gradio
  client's) still run after it fails; `serve` closes its app, `stop_client` ends a client.
"""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path
from typing import Iterator

import pytest

from tests.conftest import SyntheticWorld

HOSTILE = "<img src=x onerror=alert(1)>"
#: threads that live as long as the process by design (tqdm's monitor of its progress bars)
PROCESS_THREADS = ("tqdm_monitor",)


@pytest.fixture(autouse=True)
def no_thread_outlives_its_test() -> Iterator[None]:
    """Every thread a studio test starts (a served app's, a client's) has ended once the test and
    its fixtures are done, waiting up to 30 s for them: a thread left running frees objects and
    takes the CPU while later tests run in the same process (tests/studio/test_gc_freeze.py failed
    so). Set up before the test's other fixtures, so it checks after their teardown."""
    before = set(threading.enumerate())
    yield
    started = [t for t in threading.enumerate() if t not in before and t.name not in PROCESS_THREADS]
    deadline = time.monotonic() + 30
    for thread in started:
        thread.join(max(0.0, deadline - time.monotonic()))
    alive = sorted(t.name for t in started if t.is_alive())
    assert not alive, f"threads this test started still run 30 s after it: {alive}"


@pytest.fixture(scope="module")
def studio_world(tmp_path_factory) -> SyntheticWorld:
    world = SyntheticWorld(tmp_path_factory.mktemp("world") / "r2r").write()
    captions = world.load(world.captions_file)
    captions["e"]["12"]["global_cap"] = HOSTILE  # the first view of episode 1 (from e, a is straight ahead)
    world.save(world.captions_file, captions)
    return world


@pytest.fixture(scope="module")
def tiny_lm(studio_world):
    pytest.importorskip("torch")
    from core.eval import run_rollouts
    from core.policy import ShortestPathPolicy
    from core.policy.lm import LMPolicy
    from core.training.presets import build_model
    from core.training.tokenizer import train_tokenizer

    dataset = studio_world.dataset()
    prompts: list[str] = []

    class Recorder:
        name = "recorder"

        def __init__(self):
            self.inner = ShortestPathPolicy(dataset)

        def reset(self, episode, index):
            self.inner.reset(episode, index)

        def act(self, observation):
            prompts.append(observation.prompt)
            return self.inner.act(observation)

    run_rollouts(dataset, dataset.instructions("val_seen"), Recorder())
    tokenizer = train_tokenizer(prompts * 2, vocab_size=400)
    model = build_model("tiny", tokenizer, seed=0)
    return LMPolicy(model, tokenizer, decode="score")


def record_lm_run(db, dataset, policy, split="val_seen"):
    """Evaluate ``policy`` on ``split`` and store the run; returns its id."""
    from core.eval import run_rollouts, score_rollouts
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    rollouts = run_rollouts(dataset, dataset.instructions(split), policy)
    metrics, _ = score_rollouts(dataset, split, rollouts)
    return record_run(db, dataset, ModelInfo("tiny-lm", revision="test"), split, policy.decode, rollouts, metrics)


class OraclePolicy:
    """The shortest-path policy with a decode label, so its rollouts can be stored as a run
    (multi-step episodes for navigation tests: 1_0 goes e -> a -> c -> d and stops)."""

    decode = "oracle"
    name = "shortest"

    def __init__(self, dataset):
        from core.policy import ShortestPathPolicy

        self.inner = ShortestPathPolicy(dataset)

    def reset(self, episode, index):
        self.inner.reset(episode, index)

    def act(self, observation):
        return self.inner.act(observation)


@pytest.fixture
def studio_config(studio_world, tiny_lm, tmp_path: Path):
    from app.studio import StudioConfig
    from storage.database import open_database

    dataset = studio_world.dataset()
    db = open_database(f"sqlite:///{tmp_path / 'studio.db'}")
    run_id = record_lm_run(db, dataset, tiny_lm)
    config = StudioConfig(dataset=dataset, database=db, policy_factory=lambda: tiny_lm, author="tester",
                          export_dir=tmp_path / "exports")
    config.run_id = run_id  # type: ignore[attr-defined]  (for the tests' convenience)
    yield config
    db.close()


@pytest.fixture
def studio(studio_config):
    """The studio's callbacks on ``studio_config``."""
    from app.studio.callbacks import Studio

    return Studio(studio_config)


def first_prompt(dataset, instr_id, overrides):
    """The step-1 prompt and panorama of ``instr_id`` under ``overrides``, built from scratch
    (core's simulator and templater, not the studio)."""
    from core.prompting import PromptHistory, build_panorama
    from core.world import CaptionOverlay, Simulator

    episode, k = dataset.episode("val_seen", instr_id)
    simulator = Simulator(dataset, CaptionOverlay(dataset.captions, overrides))
    state = simulator.reset(episode, k)
    panorama = build_panorama(state.view, simulator.candidates())
    return PromptHistory(episode.instructions[k]).prompt(panorama), panorama


@pytest.fixture
def oracle_run(studio_config) -> int:
    """A second run in the studio's database: the oracle on val_seen (newest, so listed first)."""
    return record_lm_run(studio_config.database, studio_config.dataset, OraclePolicy(studio_config.dataset))


def free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextlib.contextmanager
def serve(config) -> Iterator[str]:
    """The studio of ``config`` served on a free port of 127.0.0.1 while the block runs; yields its URL."""
    from app.studio import build_app
    from app.studio.launch import bypass_proxy_for, launch_kwargs

    demo = build_app(config)
    port = free_port()
    bypass_proxy_for("127.0.0.1")  # as `langnav studio` does before its launch
    try:  # a launch that fails has started its server thread already: closed too
        demo.queue(default_concurrency_limit=4).launch(
            **launch_kwargs({"server_port": port, "prevent_thread_lock": True, "quiet": True}, config.export_dir))
        yield f"http://127.0.0.1:{port}/"
    finally:
        demo.close()


def stop_client(client, seconds: float = 30.0) -> None:
    """End a gradio_client ``Client``'s threads (its heartbeat and its thread pools), once the
    server it talked to is closed. Left to the garbage collector, they outlive their test and
    stop whenever a later collection finds the client, freeing objects while other tests run
    (what made tests/studio/test_gc_freeze.py fail in the suite)."""
    client.close()
    for name in ("executor", "helper_executor", "stream_executor"):
        pool = getattr(client, name, None)
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    if client.heartbeat.ident is not None:  # started (the app asked for heartbeats): its stream ends with the server
        client.heartbeat.join(seconds)
        assert not client.heartbeat.is_alive(), f"the client's heartbeat thread still runs {seconds} s after close"


@pytest.fixture
def launched_studio(studio_config):
    """The studio of ``studio_config`` served on a free port of 127.0.0.1; yields (url, config)."""
    with serve(studio_config) as url:
        yield url, studio_config
