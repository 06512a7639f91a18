"""Evaluation: official metrics, rollouts of any policy, results files. Torch-free."""

from core.eval.metrics import EpisodeMetrics, aggregate, score_path
from core.eval.results import read_results, rollout_entries, score_entries, score_rollouts, write_results
from core.eval.rollout import MAX_STEPS, EpisodeRollout, StepResult, policy_prompt_options, rollout, run_rollouts

__all__ = [
    "MAX_STEPS", "EpisodeMetrics", "EpisodeRollout", "StepResult", "aggregate", "policy_prompt_options",
    "read_results", "rollout", "rollout_entries", "run_rollouts", "score_entries", "score_path", "score_rollouts",
    "write_results",
]
