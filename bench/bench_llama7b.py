"""A LLaMA-2-7B-shaped checkpoint through the project's own loader and decision engine.

    .venv/bin/python bench/bench_llama7b.py DIR [--data R2R] [--split val_seen] [--instr-id 4571_1]
        [--steps 1,3] [--dtype bfloat16] [--max-new-tokens 100] [--threads N] [--write-only] [--no-plain]

1. writes into ``DIR`` (outside the repository; never commit it) a checkpoint shaped exactly like
   the public LangNav one — `bench.llama7b_checkpoint`: LlamaForCausalLM, 6.74 B parameters, vocab
   32001, fp32 in six ~4.9 GB shards plus the index json, random weights — unless it is there;
2. refuses to go on when the machine's available memory cannot hold the model in ``--dtype``
   (float32 is refused outright: 27 GB); then loads it with `core.policy.load_lm_policy(DIR,
   dtype=...)` and measures the load's wall time, the process's peak RSS (``ru_maxrss``) and the
   peaks of its anonymous and file-backed resident memory (sampled from /proc/self/status: the
   fp32 shards are memory-mapped, so RSS also counts page-cache pages the kernel can drop), and
   the parameter count;
3. times one forward pass of 1 and of 16 tokens (the cost of a greedy step and a per-token
   compute rate) and prints what the decisions below should take, before making them;
4. on a real R2R instruction (the project's dataset loader and prompt templater, the prompts
   `langnav prompt` prints along the teacher path): one decision at each of ``--steps`` (the
   first cold, later ones reusing the cache), then a re-decision of the last one after one
   caption of its panorama is edited (the engine recomputes from the first changed token), each
   with its forward passes (tokens, seconds) split into the scoring pass and greedy decoding;
5. one plain full-sequence forward pass over the last step's prompt + its most probable option,
   whose sum log p is compared with the engine's score of that option (in bf16 the two differ by
   rounding: the difference is printed, not asserted).

Everything printed is measured in this run; the weights are random, so the figures are the
checkpoint's shape (load, memory, time), not an agent's behaviour (its greedy text leaves the
options and runs to ``--max-new-tokens``, which a trained LangNav model rarely does).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.llama7b_checkpoint import write_checkpoint  # noqa: E402
from core.prompting.template import PromptHistory, PromptOptions, answer_text, build_panorama  # noqa: E402
from core.prompting.teacher_prompts import teacher_walk  # noqa: E402
from core.world import Dataset, Simulator  # noqa: E402

BYTES_PER_PARAM = {"bfloat16": 2, "float16": 2, "float32": 4}
PARAMS = 6_738_423_808  # the checkpoint's parameter count, for the memory check before loading
EDIT = "a bathroom with a white sink and a mirror"


class MemoryWatch:
    """Peaks of the process's VmRSS, RssAnon and RssFile (kB, /proc/self/status) sampled every
    ``every`` seconds in a daemon thread between `start` and `stop`."""

    FIELDS = ("VmRSS", "RssAnon", "RssFile")

    def __init__(self, every: float = 0.2):
        self.every, self.peak = every, dict.fromkeys(self.FIELDS, 0)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def sample(self) -> dict[str, int]:
        now = {}
        for line in Path("/proc/self/status").read_text().splitlines():
            key, _, value = line.partition(":")
            if key in self.FIELDS:
                now[key] = int(value.split()[0])
        return now

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, value in self.sample().items():
                self.peak[key] = max(self.peak[key], value)
            self._stop.wait(self.every)

    def start(self) -> "MemoryWatch":
        self._thread.start()
        return self

    def stop(self) -> dict[str, float]:
        """The peaks in GiB."""
        self._stop.set()
        self._thread.join()
        return {k: round(v / 2**20, 2) for k, v in self.peak.items()}


def available_gib() -> float:
    """MemAvailable of /proc/meminfo, GiB."""
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) / 2**20
    raise RuntimeError("no MemAvailable in /proc/meminfo")


def check_memory(dtype: str, margin_gib: float = 2.0) -> float:
    """The GiB the weights take in ``dtype``; exits when that plus ``margin_gib`` exceeds the
    available memory (never start a load the OOM killer would end, on a shared machine)."""
    need = PARAMS * BYTES_PER_PARAM[dtype] / 2**30
    free = available_gib()
    print(f"memory: {need:.1f} GiB of weights in {dtype}, {free:.1f} GiB available")
    if need + margin_gib > free:
        sys.exit(f"refusing to load: {need:.1f} GiB + {margin_gib} GiB margin > {free:.1f} GiB available")
    return need


class ForwardLog:
    """Wraps a `DecisionEngine`'s ``_forward`` to record (tokens fed, seconds) of every pass."""

    def __init__(self, engine):
        self.passes: list[tuple[int, float]] = []
        inner = engine._forward

        def timed(ids, **kwargs):
            start = time.perf_counter()
            out = inner(ids, **kwargs)
            self.passes.append((len(ids), time.perf_counter() - start))
            return out

        engine._forward = timed

    def take(self) -> list[tuple[int, float]]:
        passes, self.passes = self.passes, []
        return passes


def load(model_dir: Path, dtype: str, max_new_tokens: int, threads: int | None):
    """(policy, figures) of loading ``model_dir`` with the project's loader in ``dtype``."""
    from core.policy import load_lm_policy

    watch = MemoryWatch().start()
    start = time.perf_counter()
    policy = load_lm_policy(model_dir, decode="greedy", max_new_tokens=max_new_tokens, threads=threads, dtype=dtype)
    seconds = time.perf_counter() - start
    peaks = watch.stop()
    params = sum(p.numel() for p in policy.model.parameters())
    figures = {"load_s": round(seconds, 1), "ru_maxrss_gib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20, 2),
               "peak_gib": peaks, "after_load_gib": {k: round(v / 2**20, 2) for k, v in MemoryWatch().sample().items()},
               "parameters": params, "dtype": str(next(policy.model.parameters()).dtype), "context": policy.engine.context,
               "torch_threads": _threads()}
    return policy, figures


def _threads() -> int:
    import torch

    return torch.get_num_threads()


def probe(model) -> dict[str, float]:
    """Seconds of one uncached forward pass of 1 token and of 16 tokens (the second run of each)."""
    import torch

    out = {}
    for n in (1, 16):
        ids = torch.arange(1, n + 1)[None]
        for _ in range(2):
            start = time.perf_counter()
            with torch.inference_mode():
                model(input_ids=ids, logits_to_keep=1)
            out[f"forward_{n}_s"] = round(time.perf_counter() - start, 2)
    return out


def teacher_steps(dataset: Dataset, split: str, instr_id: str, steps: list[int]):
    """(step, prompt, panorama, viewpoint) at each 1-based ``steps`` along the teacher path, built
    as `langnav prompt` builds them (default layout: no object details)."""
    episode, index = dataset.episode(split, instr_id)
    history = PromptHistory(episode.instructions[index])
    found = []
    for step, (panorama, choice, viewpoint) in enumerate(teacher_walk(Simulator(dataset), episode), start=1):
        if step in steps:
            found.append((step, history.prompt(panorama), panorama))
        history.commit(panorama, answer_text(panorama, choice))
    missing = sorted(set(steps) - {s for s, _, _ in found})
    if missing:
        sys.exit(f"{instr_id}: the teacher path has no step {missing[0]}")
    return found, history


def edited(panorama, candidate: int, caption: str):
    """``panorama`` with candidate ``candidate``'s global caption replaced by ``caption``."""
    cands = [c.candidate for c in panorama.candidates]
    old = cands[candidate]
    cands[candidate] = dataclasses.replace(old, caption=dataclasses.replace(old.caption, global_cap=caption))
    return build_panorama(panorama.current_view, cands, PromptOptions())


def decide(policy, log: ForwardLog, prompt: str, panorama) -> dict:
    """One decision timed, with its passes: the first is the scoring pass, the rest greedy decoding."""
    start = time.perf_counter()
    decision = policy.decide(prompt, panorama)
    seconds = time.perf_counter() - start
    passes = log.take()
    result = policy.engine.last_result
    best = max(decision.scores, key=lambda s: s.logp_sum)
    return {"seconds": round(seconds, 1), "prompt_tokens": result.prompt_tokens, "computed_tokens": result.computed_tokens,
            "trie_nodes": result.trie_nodes, "scoring_pass": [passes[0][0], round(passes[0][1], 1)],
            "greedy_passes": len(passes) - 1, "greedy_tokens_fed": sum(n for n, _ in passes[1:]),
            "greedy_s": round(sum(s for _, s in passes[1:]), 1), "greedy_kind": decision.greedy_parse.kind,
            "greedy_chars": len(decision.greedy_text), "options": len(decision.scores),
            "best_option": best.index, "best_logp_sum": best.logp_sum, "decision": decision}


def plain_logp(policy, prompt: str, answer: str) -> tuple[float, float, int]:
    """(sum log p of ``answer`` + EOS after ``prompt``, seconds, tokens) by one plain uncached
    forward pass over the whole sequence, as tests compare the engine with."""
    import torch

    from core.policy.engine import log_softmax_sum

    engine = policy.engine
    prompt_ids, answer_ids = engine.encode_prompt(prompt), engine.answer_ids(answer)
    ids = torch.tensor([prompt_ids + answer_ids])
    start = time.perf_counter()
    with torch.inference_mode():
        logits = policy.model(input_ids=ids).logits[0]
    seconds = time.perf_counter() - start
    n = len(prompt_ids)
    return log_softmax_sum(logits[n - 1:n - 1 + len(answer_ids)], answer_ids), seconds, ids.shape[1]


def machine() -> str:
    """CPU model name, cores and memory of this machine."""
    name = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                 if line.startswith("model name")), platform.processor())
    total = int(Path("/proc/meminfo").read_text().split()[1]) / 2**20
    return f"{name}, {os.cpu_count()} cores, {total:.1f} GiB RAM"


def show(label: str, figures: dict) -> None:
    """One measured stage on a line, with the machine's load average then (the CPU is shared)."""
    load = Path("/proc/loadavg").read_text().split()[:3]
    print(f"{label} [load {' '.join(load)}]: " + json.dumps({k: v for k, v in figures.items() if k != "decision"}), flush=True)


def run(args: argparse.Namespace) -> dict:
    """Steps 2-5 of the module docstring; returns every figure."""
    check_memory(args.dtype)
    policy, figures = load(args.model_dir, args.dtype, args.max_new_tokens, args.threads)
    show("load", figures)
    figures["probe"] = probe(policy.model)
    per_token = figures["probe"]["forward_16_s"] / 16
    show("probe", figures["probe"] | {"compute_s_per_token": round(per_token, 2)})
    log = ForwardLog(policy.engine)
    found, _ = teacher_steps(Dataset(args.data), args.split, args.instr_id, args.steps)
    for step, prompt, panorama in found:
        n = len(policy.engine.encode_prompt(prompt))
        print(f"step {step}: {n} prompt tokens, {len(panorama.candidates)} candidates; expected at most about "
              f"{n * per_token:.0f} s to score cold + up to {args.max_new_tokens} greedy passes of "
              f"~{figures['probe']['forward_1_s']} s", flush=True)
        figures[f"step_{step}"] = decide(policy, log, prompt, panorama)
        show(f"decision step {step}", figures[f"step_{step}"])
    step, prompt, panorama = found[-1]
    edit = edited(panorama, 0, EDIT)
    history_prefix = prompt[: prompt.rfind(f"Step {step}:")]
    new_prompt = history_prefix + edit_prompt_tail(step, edit)
    figures["redecision"] = decide(policy, log, new_prompt, edit)
    figures["redecision"]["first_changed_char"] = next(i for i, (a, b) in enumerate(zip(prompt, new_prompt)) if a != b)
    show(f"re-decision step {step} (candidate 0's caption edited)", figures["redecision"])
    if not args.no_plain:
        last = figures[f"step_{step}"]
        best = last["decision"].scores[[s.index for s in last["decision"].scores].index(last["best_option"])]
        answer = "Stop" if best.index is None else panorama.candidates[best.index].answer
        logp, seconds, tokens = plain_logp(policy, prompt, answer)
        figures["plain"] = {"tokens": tokens, "seconds": round(seconds, 1), "plain_logp_sum": logp,
                            "engine_logp_sum": best.logp_sum, "abs_difference": abs(logp - best.logp_sum),
                            "answer_tokens": best.n_tokens}
        show("plain forward vs engine", figures["plain"])
    return figures


def edit_prompt_tail(step: int, panorama) -> str:
    """The current step's part of the prompt for an edited ``panorama``."""
    from core.prompting.template import step_prompt

    return step_prompt("", step, panorama)


def decision_arguments(description: str, model_help: str, max_new_tokens: int) -> argparse.ArgumentParser:
    """The arguments of a benchmark deciding steps of a real R2R instruction with a model folder:
    the folder, ``--data``, ``--split``, ``--instr-id``, ``--steps``, ``--dtype``, ``--max-new-tokens``, ``--threads``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("model_dir", type=Path, help=model_help)
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("LANGNAV_R2R_DIR") or Path(__file__).resolve().parents[2] / "shared" / "data" / "r2r"),
                        help="real R2R (default $LANGNAV_R2R_DIR, else ../shared/data/r2r)")
    parser.add_argument("--split", default="val_seen")
    parser.add_argument("--instr-id", default="4571_1", help="a short val_seen instruction (6 words)")
    parser.add_argument("--steps", default="1,3", help="1-based teacher steps to decide, comma-separated")
    parser.add_argument("--dtype", default="bfloat16", choices=("bfloat16", "float16"),
                        help="float32 is not offered: a 7B's 27 GB does not fit this machine")
    parser.add_argument("--max-new-tokens", type=int, default=max_new_tokens)
    parser.add_argument("--threads", type=int)
    return parser


def main() -> None:
    parser = decision_arguments(__doc__.split("\n\n")[0], "where the checkpoint is (written there when absent)", 100)
    parser.add_argument("--write-only", action="store_true", help="write the checkpoint and stop")
    parser.add_argument("--no-plain", action="store_true", help="skip the plain full-sequence pass")
    args = parser.parse_args()
    args.steps = sorted({int(s) for s in args.steps.split(",")})
    print(f"machine: {machine()}; {time.strftime('%Y-%m-%d %H:%M:%S %Z')}", flush=True)
    start = time.perf_counter()
    write_checkpoint(args.model_dir, args.data)
    print(f"checkpoint ready in {time.perf_counter() - start:.0f} s", flush=True)
    if not args.write_only:
        figures = run(args)
        print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "decision"} if isinstance(v, dict) else v
                          for k, v in figures.items()}, indent=1))


if __name__ == "__main__":
    main()
