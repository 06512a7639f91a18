"""Storage: runs, step decisions, the append-only caption-edit log, counterfactual results and
correction sets (SQLAlchemy 2 + Alembic; SQLite by default, any SQLAlchemy URL such as PostgreSQL).

Depends only on core's plain types; core never imports storage. Torch-free.
"""

from storage.blames import (
    RunSource, StoredBlameReport, StoredSweep, blame_report, blame_reports, check_run_dataset, episode_blame,
    propose_fixes, record_blame, record_sweep, run_rollouts, run_source, sweep_reports,
)
from storage.corrections import (
    CorrectionItem, CorrectionSet, ReviewEvent, SetExistsError, add_items, create_set, ensure_set, list_items, review_histories,
    review_item, set_items, set_status, submit_set,
)
from storage.counterfactuals import CounterfactualResult, decision_counterfactuals, record_counterfactual
from storage.database import Database, StorageError, default_url, open_database
from storage.edits import (
    MAX_CAPTION_CHARS, EditError, EditEvent, NewEdit, StaleEditError, check_caption, get_edit, list_edits, record_edit,
    record_edits, undo_edit, view_history,
)
from storage.episode_edits import EditInEffect, EpisodeEdit, edits_in_effect, episode_edits, episode_history
from storage.overlay import accepted_overlay
from storage.provenance import ModelInfo, fingerprints
from storage.runs import (
    EpisodeSummary, RunSummary, decision_id, episode_steps, failures, list_runs, record_run,
)

__all__ = [
    "RunSource", "StoredBlameReport", "StoredSweep", "blame_report", "blame_reports", "check_run_dataset",
    "episode_blame", "propose_fixes", "record_blame", "record_sweep", "run_rollouts", "run_source", "sweep_reports",
    "MAX_CAPTION_CHARS", "CorrectionItem", "CorrectionSet", "CounterfactualResult", "Database", "EditError",
    "EditEvent", "EditInEffect", "EpisodeEdit", "EpisodeSummary", "NewEdit", "ModelInfo", "RunSummary", "StaleEditError", "StorageError", "accepted_overlay",
    "add_items", "check_caption", "create_set", "decision_counterfactuals", "decision_id", "default_url",
    "SetExistsError", "edits_in_effect", "ensure_set", "episode_edits", "episode_history", "episode_steps", "failures", "fingerprints", "get_edit", "list_edits",
    "list_items", "list_runs", "open_database", "record_counterfactual", "record_edit", "record_edits", "record_run",
    "ReviewEvent", "review_histories", "review_item", "set_items", "set_status", "submit_set", "undo_edit", "view_history",
]
