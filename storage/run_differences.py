"""How two stored runs were made differently: what ``langnav compare`` and the studio's Compare
tab print beside their metrics, so that a difference in SR is not read as the model's alone when
the runs also differ in precision, step cap, captions or prompt layout."""

from __future__ import annotations

from dataclasses import dataclass

from core.policy.factory import BASELINES
from core.policy.weights_identity import WEIGHTS_DIGEST_PREFIX
from storage.blames import RunSource, run_source
from storage.database import Database


@dataclass(frozen=True)
class RunDifference:
    """One way runs A and B were made differently: the ``aspect`` and each run's value of it."""

    aspect: str
    a: str
    b: str

    def as_dict(self) -> dict[str, str]:
        return {"aspect": self.aspect, "a": self.a, "b": self.b}

    def text(self, arrow: str = "->") -> str:
        """``precision float32 -> bfloat16``."""
        return f"{self.aspect} {self.a} {arrow} {self.b}"


def _is_lm(source: RunSource) -> bool:
    """Whether the run was made by an LM (a model directory), not a baseline policy."""
    return source.model_path not in BASELINES


def _captions(source: RunSource) -> str:
    """Which captions the run read: the dataset's, the ledger's true ones, a correction set's
    accepted corrections, or others given (the studio's edits)."""
    config = source.config
    if config.get("correction_set"):
        return f"corrections of {config['correction_set']}" + (" over true captions" if config.get("true_captions") else "")
    if config.get("true_captions"):
        return "true captions"
    return "other captions" if config.get("caption_overrides") else "the dataset's"


def _aspects(source: RunSource) -> dict[str, str]:
    """Every aspect `how_runs_differ` compares, as text."""
    lm = _is_lm(source)
    options = source.options()
    return {
        "model": source.model_path,
        "weights": source.model_revision,
        "adapter": source.adapter or "none",
        "decode": source.decode if lm else "none (a baseline)",
        "precision": source.precision() if lm else "none (a baseline)",
        "step cap": str(source.max_steps()),
        "captions": _captions(source),
        "object details": "yes" if options.object_details else "no",
        "scans": str(source.config.get("scans") or "all"),
    }


def how_runs_differ(db: Database, run_a: int, run_b: int) -> list[RunDifference]:
    """The aspects (model, its weights' digest, adapter, decode mode, precision, step cap,
    captions read, object details, scans) in which runs ``run_a`` and ``run_b`` were made
    differently, in that order; empty when they were made alike. Two runs whose recorded
    ``sha256:`` digests (of the weights, an adapter's included: `app.identity.weights_revision`)
    agree had the same weights wherever they were loaded from: their paths are no difference.
    ``weights`` is listed only for one model (and adapter) path whose two digests differ
    (retrained in place), not beside a change of path nor for a revision of another kind (an
    earlier langnav's sampled fingerprint, a baseline's seed). `UnknownIdError` for an unknown run."""
    a, b = _aspects(run_source(db, run_a)), _aspects(run_source(db, run_b))
    digests = all(run["weights"].startswith(WEIGHTS_DIGEST_PREFIX) for run in (a, b))  # not an earlier langnav's sampled fingerprint
    same_weights = digests and a["weights"] == b["weights"]
    skipped = {"model", "adapter", "weights"} if same_weights else set()
    if not digests or a["model"] != b["model"] or a["adapter"] != b["adapter"]:
        skipped.add("weights")
    return [_shortened(RunDifference(aspect, a[aspect], b[aspect])) for aspect in a
            if a[aspect] != b[aspect] and aspect not in skipped]


def _shortened(difference: RunDifference) -> RunDifference:
    """A weights digest cut to 12 hex digits (as git shows a commit), a path kept whole."""
    if difference.aspect != "weights":
        return difference
    return RunDifference(difference.aspect, _short_digest(difference.a), _short_digest(difference.b))


def _short_digest(revision: str) -> str:
    """A ``sha256:`` digest cut to its first 12 hex digits; another revision as it is."""
    return revision[: len(WEIGHTS_DIGEST_PREFIX) + 12] if revision.startswith(WEIGHTS_DIGEST_PREFIX) else revision


def differences_text(differences: list[RunDifference], arrow: str = "->") -> str:
    """``made differently: precision float32 -> bfloat16; step cap 15 -> 5``, or "" for none."""
    if not differences:
        return ""
    return "made differently: " + "; ".join(d.text(arrow) for d in differences)


__all__ = ["RunDifference", "differences_text", "how_runs_differ"]
