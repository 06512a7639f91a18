"""Counterfactual analysis: decision contexts of recorded steps, re-decision and re-rollout under
caption overrides, caption occlusion, flip search over candidate edits, blame of failures
(one and batch), rule sweeps, and token attributions (integrated gradients on the LM's embeddings). Torch-free: it drives any *decider* (an object with
``decide(prompt, panorama) -> Decision``, e.g. ``core.policy.lm.LMPolicy``) and any `Policy`.
"""

from core.counterfactual.attribution import TokenAttribution, token_attributions
from core.counterfactual.batch import BlameReport, NoFailuresError, blame_run, blame_summary, failed_rollouts
from core.counterfactual.blame import EpisodeBlame, NothingToBlameError, blame_episode, failed_at_step
from core.counterfactual.context import StepContext, context_summary, step_context, step_contexts
from core.counterfactual.decisions import Decider, DecisionLike, option_logp, option_probability
from core.counterfactual.edits import EDIT_KINDS, CandidateEdit, candidate_edits
from core.counterfactual.ledger_truth import LedgerTruth, true_captions, truth_for
from core.counterfactual.occlusion import NEUTRAL_CAPTION, CaptionInfluence, Occlusion, occlusion
from core.counterfactual.redecision import Redecision, Rerollout, edited_context, redecide, rerollout_from
from core.counterfactual.rules import RewrittenCaptions, Rule, RuleError, parse_rule, parse_rules, read_rules
from core.counterfactual.search import EditOutcome, FlipSearch, flip_search
from core.counterfactual.sweep import EpisodeSweep, SweepReport, sweep_run
from core.counterfactual.truth import CaptionTruth, Corruption, MappingTruth

__all__ = [
    "EDIT_KINDS", "NEUTRAL_CAPTION", "BlameReport", "CandidateEdit", "CaptionInfluence", "CaptionTruth",
    "Corruption", "Decider", "DecisionLike", "EditOutcome", "EpisodeBlame", "LedgerTruth", "EpisodeSweep", "FlipSearch",
    "MappingTruth", "NoFailuresError", "NothingToBlameError", "Occlusion", "Redecision", "Rerollout",
    "RewrittenCaptions", "Rule", "RuleError", "StepContext", "SweepReport", "TokenAttribution", "blame_episode", "blame_run",
    "blame_summary", "candidate_edits", "context_summary", "edited_context", "failed_at_step",
    "failed_rollouts", "flip_search", "occlusion", "option_logp", "option_probability", "parse_rule",
    "parse_rules", "read_rules", "redecide", "rerollout_from", "step_context", "step_contexts", "sweep_run", "token_attributions", "true_captions", "truth_for",
]
