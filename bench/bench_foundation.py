"""Foundation benchmark: prompts built per second and shortest-path rollouts per second over all
of an R2R split (default val_seen).

    .venv/bin/python bench/bench_foundation.py [--data DIR] [--split val_seen] [--repeat 3]

"cold" timings start from a fresh `Dataset` (graphs and caption files parsed on the way);
"warm" timings reuse it (best of ``--repeat`` passes). A prompt is one step's exact LangNav
prompt along the teacher's path (simulator candidates -> panorama -> prompt text); a rollout is
one instruction driven by the shortest-path oracle through `core.eval.run_rollouts` (which also
builds every prompt the policy is shown).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from core.eval import run_rollouts, score_rollouts  # noqa: E402
from core.policy import ShortestPathPolicy  # noqa: E402
from core.prompting import PromptHistory, build_panorama  # noqa: E402
from core.world import Dataset, Simulator  # noqa: E402
from core.world.teacher import teacher_choice  # noqa: E402

DEFAULT_DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "r2r"


def build_teacher_prompts(dataset: Dataset, split: str) -> tuple[int, int]:
    """Every prompt along every teacher path of the split: (prompts, total characters)."""
    simulator, prompts, chars = Simulator(dataset), 0, 0
    for episode, index in dataset.instructions(split):
        state = simulator.reset(episode, index)
        graph = dataset.graph(episode.scan)
        history = PromptHistory(episode.instructions[index])
        while True:
            candidates = simulator.candidates()
            panorama = build_panorama(state.view, candidates)
            text = history.prompt(panorama)
            prompts, chars = prompts + 1, chars + len(text)
            choice = teacher_choice(graph, state.viewpoint, episode.goal, [c.viewpoint for c in candidates])
            if choice is None:
                break
            history.commit(panorama, panorama.candidates[choice].answer)
            state = simulator.step(choice)
    return prompts, chars


def timed(fn):
    start = time.perf_counter()
    result = fn()
    return result, time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("LANGNAV_R2R_DIR") or DEFAULT_DATA))
    parser.add_argument("--split", default="val_seen")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}")
    print(f"data: {args.data}  split: {args.split}")

    (prompts, chars), cold = timed(lambda: build_teacher_prompts(Dataset(args.data), args.split))
    print(f"prompts  cold: {prompts} prompts ({chars / prompts:.0f} chars avg) in {cold:.2f} s = {prompts / cold:,.0f} prompts/s")
    warm_set = Dataset(args.data)
    build_teacher_prompts(warm_set, args.split)
    warm = min(timed(lambda: build_teacher_prompts(warm_set, args.split))[1] for _ in range(args.repeat))
    print(f"prompts  warm: {prompts} prompts in {warm:.2f} s = {prompts / warm:,.0f} prompts/s (best of {args.repeat})")

    def rollouts(dataset: Dataset):
        return run_rollouts(dataset, dataset.instructions(args.split), ShortestPathPolicy(dataset))

    results, cold = timed(lambda: rollouts(Dataset(args.data)))
    steps = sum(len(r.steps) for r in results)
    print(f"rollouts cold: {len(results)} shortest-path rollouts ({steps} steps) in {cold:.2f} s = {len(results) / cold:,.0f} rollouts/s")
    warm = min(timed(lambda: rollouts(warm_set))[1] for _ in range(args.repeat))
    print(f"rollouts warm: {len(results)} rollouts in {warm:.2f} s = {len(results) / warm:,.0f} rollouts/s (best of {args.repeat})")
    metrics, _ = score_rollouts(warm_set, args.split, results)
    print(f"check: SR {metrics['sr']:.3f}  SPL {metrics['spl']:.3f}  NE {metrics['ne']:.3f} over {int(metrics['count'])} instructions")
    return 0


if __name__ == "__main__":
    sys.exit(main())
