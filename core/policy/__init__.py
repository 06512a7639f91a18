"""Policies: the `Policy` protocol and baselines (torch-free); the LM policy imports torch lazily."""

from core.policy.base import Action, Observation, Policy
from core.policy.baselines import RandomPolicy, ShortestPathPolicy

__all__ = ["Action", "Observation", "Policy", "RandomPolicy", "ShortestPathPolicy"]
