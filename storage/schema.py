"""The database schema as SQLAlchemy 2 typed ORM models.

Tables (names are the contract the Alembic revisions create; `storage/migrations/versions`):

* ``datasets``: a dataset directory by content fingerprint (path, kind real/embedded).
* ``models``: a checkpoint (path, adapter, revision hash).
* ``runs`` → ``episode_results`` → ``step_decisions``: what `core.eval` produced for one policy on
  one split (trajectory and metrics per episode; candidates, probabilities, generated text, choice,
  teacher choice and prompt hash per step).
* ``caption_edits``: **append-only** events. An edit row is never updated or deleted: an undo is a
  new event (``action='undo'``) whose parent is the event it undoes. Each event belongs to one
  *chain* (``chain`` = ``"correction"`` for "this view everywhere", ``"probe:{decision id}"`` for
  "this decision only"); within a chain events form a line (unique parent, one root), which is
  what makes a stale parent detectable even under concurrent writers.
* ``counterfactual_results`` (+ ``counterfactual_edits``): an edit set's new decision.
* ``correction_sets`` → ``correction_items``: curated edits with status draft/submitted/discarded
  and review pending/accepted/rejected (per item, as in Argilla); the item holds the verdict in
  effect, ``review_events`` (**append-only**) every verdict given and every reset to pending.
* ``storage_meta``: key/value facts about the database itself (its instance id).

Times are stored as UTC and always read back timezone-aware.
"""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Any

from sqlalchemy import (
    JSON, Boolean, CheckConstraint, DateTime, Float, ForeignKey, Index, Integer, String, Text,
    TypeDecorator, UniqueConstraint, text, type_coerce,
)
from sqlalchemy.types import NullType
from sqlalchemy.dialects.postgresql import JSONB
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

SCOPES = ("probe", "correction")
ACTIONS = ("edit", "undo")
ITEM_STATUSES = ("draft", "submitted", "discarded")
REVIEWS = ("pending", "accepted", "rejected")
DATASET_KINDS = ("real", "embedded")
CORRECTION_CHAIN = "correction"


def probe_chain(decision_id: int) -> str:
    """The chain name of probe edits made on one step decision."""
    return f"probe:{decision_id}"


def chain_name(scope: str, decision_id: int | None) -> str:
    """The chain an edit of ``scope`` belongs to: its decision's probes, or the view's corrections."""
    return probe_chain(decision_id) if scope == "probe" and decision_id is not None else CORRECTION_CHAIN


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


class UtcDateTime(TypeDecorator):
    """A timezone-aware UTC timestamp on every backend (SQLite stores naive text)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("timestamps must be timezone-aware")
        value = value.astimezone(timezone.utc)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        return None if value is None else _as_utc(value)


def _as_utc(value: datetime) -> datetime:
    """A stored timestamp as an aware UTC datetime (SQLite's are naive UTC)."""
    return value.replace(tzinfo=timezone.utc) if value.tzinfo is None else value.astimezone(timezone.utc)


def unprocessed(column: Any) -> Any:
    """``column`` selected as the driver returns it, without its type's result processing (for
    bulk reads: a `UtcDateTime` is then SQLite's stored text or the driver's datetime; read it
    with `utc_iso`). Labelled with the column's name."""
    return type_coerce(column, NullType()).label(column.name)


def utc_iso(value: str | datetime | None) -> str | None:
    """The ISO text of a `UtcDateTime` read `unprocessed`: exactly what
    ``process_result_value(...).isoformat()`` gives (SQLite's naive UTC text or a datetime)."""
    if value is None:
        return None
    if isinstance(value, str):
        if len(value) == 26 and value[10] == " " and value[19] == "." and not value.endswith("000000"):
            return f"{value[:10]}T{value[11:]}+00:00"  # SQLite's own text with microseconds: the same result, 4x faster
        value = datetime.fromisoformat(value)
    return _as_utc(value).isoformat()


class JsonValue:
    """A value bound to a `Json` column, labelled with the column: the engine's serializer
    (`storage.database.json_dumps`) unwraps it and names the column when the value cannot be JSON."""

    __slots__ = ("column", "value")

    def __init__(self, column: str, value: Any):
        self.column = column
        self.value = value


class Json(TypeDecorator):
    """JSON (JSONB on PostgreSQL) of the column ``column`` (``"table.column"``, for messages). What
    is stored is the standard library's JSON of the value, so a NaN or an infinity (which PostgreSQL
    refuses and no reader of this project accepts) is refused on every backend, naming the column
    and the key (`storage.database.json_dumps`); reads are the JSON type's."""

    impl = JSON
    cache_ok = True
    should_evaluate_none = True  #: None is JSON null, as the JSON type stores it (not SQL NULL)

    def __init__(self, column: str):
        super().__init__()
        self.column = column

    def load_dialect_impl(self, dialect: Any) -> Any:
        return dialect.type_descriptor(JSONB() if dialect.name == "postgresql" else JSON())

    def process_bind_param(self, value: Any, dialect: Any) -> Any:
        return None if value is None else JsonValue(self.column, value)


def _one_of(table: str, column: str, values: tuple[str, ...]) -> CheckConstraint:
    listed = ", ".join(f"'{v}'" for v in values)
    return CheckConstraint(f"{column} IN ({listed})", name=f"ck_{table}_{column}")


class Base(DeclarativeBase):
    pass


class StorageMeta(Base):
    __tablename__ = "storage_meta"
    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[str] = mapped_column(Text)


class DatasetRow(Base):
    __tablename__ = "datasets"
    __table_args__ = (_one_of("datasets", "kind", DATASET_KINDS),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    path: Mapped[str] = mapped_column(Text)
    kind: Mapped[str] = mapped_column(String(16))
    fingerprint: Mapped[str] = mapped_column(String(64), unique=True)
    captions_fingerprint: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class ModelRow(Base):
    __tablename__ = "models"
    __table_args__ = (UniqueConstraint("path", "adapter", "revision", name="uq_models_identity"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    path: Mapped[str] = mapped_column(Text)
    adapter: Mapped[str] = mapped_column(Text, default="")  # "" = no adapter
    revision: Mapped[str] = mapped_column(String(128))  # a "sha256:" weights digest, a seed, a fingerprint
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class RunRow(Base):
    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    dataset_id: Mapped[int] = mapped_column(ForeignKey("datasets.id"), index=True)
    model_id: Mapped[int] = mapped_column(ForeignKey("models.id"), index=True)
    split: Mapped[str] = mapped_column(String(64))
    decode: Mapped[str] = mapped_column(String(32))
    template_revision: Mapped[str] = mapped_column(String(64))
    config: Mapped[dict[str, Any]] = mapped_column(Json("runs.config"), default=dict)
    metrics: Mapped[dict[str, Any]] = mapped_column(Json("runs.metrics"), default=dict)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    dataset: Mapped[DatasetRow] = relationship()
    model: Mapped[ModelRow] = relationship()


class EpisodeResultRow(Base):
    __tablename__ = "episode_results"
    __table_args__ = (
        UniqueConstraint("run_id", "instr_id", name="uq_episode_results_run_instr"),
        Index("ix_episode_results_run_success_scan", "run_id", "success", "scan"),
    )
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    instr_id: Mapped[str] = mapped_column(String(64))
    scan: Mapped[str] = mapped_column(String(128))
    trajectory: Mapped[list[Any]] = mapped_column(Json("episode_results.trajectory"))
    ne: Mapped[float] = mapped_column(Float)
    success: Mapped[bool] = mapped_column(Boolean)
    oracle_success: Mapped[bool] = mapped_column(Boolean)
    spl: Mapped[float] = mapped_column(Float)
    tl: Mapped[float] = mapped_column(Float)
    ndtw: Mapped[float] = mapped_column(Float)
    sdtw: Mapped[float] = mapped_column(Float)
    first_wrong_step: Mapped[int | None] = mapped_column(Integer)
    n_steps: Mapped[int] = mapped_column(Integer)


class StepDecisionRow(Base):
    __tablename__ = "step_decisions"
    __table_args__ = (UniqueConstraint("episode_id", "step", name="uq_step_decisions_episode_step"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    episode_id: Mapped[int] = mapped_column(ForeignKey("episode_results.id", ondelete="CASCADE"))
    step: Mapped[int] = mapped_column(Integer)
    viewpoint: Mapped[str] = mapped_column(String(128))
    view: Mapped[int] = mapped_column(Integer)
    #: ``[{"viewpoint", "view", "direction", "caption"}]`` in candidate order
    candidates: Mapped[list[dict[str, Any]]] = mapped_column(Json("step_decisions.candidates"))
    #: one per candidate, then Stop (None for policies without scores)
    probabilities: Mapped[list[float] | None] = mapped_column(Json("step_decisions.probabilities"))
    generated_text: Mapped[str | None] = mapped_column(Text)
    choice: Mapped[int | None] = mapped_column(Integer)
    teacher_choice: Mapped[int | None] = mapped_column(Integer)
    answer: Mapped[str] = mapped_column(Text)
    prompt_hash: Mapped[str] = mapped_column(String(64))
    details: Mapped[dict[str, Any]] = mapped_column(Json("step_decisions.details"), default=dict)


class CaptionEditRow(Base):
    __tablename__ = "caption_edits"
    __table_args__ = (
        _one_of("caption_edits", "scope", SCOPES),
        _one_of("caption_edits", "action", ACTIONS),
        Index("ix_caption_edits_view", "dataset_id", "scan", "viewpoint", "view"),
        Index("ix_caption_edits_dataset_id", "dataset_id", "id"),  # `storage.chains.ChainLog`'s count of a dataset's events (0007)
        Index("ix_caption_edits_author_id", "author", "id"),
        Index("ix_caption_edits_decision", "decision_id"),
        Index("uq_caption_edits_parent", "parent_id", unique=True,
              sqlite_where=text("parent_id IS NOT NULL"), postgresql_where=text("parent_id IS NOT NULL")),
        Index("uq_caption_edits_root", "dataset_id", "scan", "viewpoint", "view", "chain", unique=True,
              sqlite_where=text("parent_id IS NULL"), postgresql_where=text("parent_id IS NULL")),
        Index("uq_caption_edits_origin", "origin", unique=True,
              sqlite_where=text("origin IS NOT NULL"), postgresql_where=text("origin IS NOT NULL")),
    )
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    dataset_id: Mapped[int] = mapped_column(ForeignKey("datasets.id"))
    scan: Mapped[str] = mapped_column(String(128))
    viewpoint: Mapped[str] = mapped_column(String(128))
    view: Mapped[int] = mapped_column(Integer)
    scope: Mapped[str] = mapped_column(String(16))
    chain: Mapped[str] = mapped_column(String(64))
    action: Mapped[str] = mapped_column(String(8))
    old_text: Mapped[str] = mapped_column(Text)
    new_text: Mapped[str] = mapped_column(Text)
    author: Mapped[str] = mapped_column(String(200))
    reason: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("caption_edits.id"))
    decision_id: Mapped[int | None] = mapped_column(ForeignKey("step_decisions.id"))
    #: ``"{source instance id}:{source edit id}"`` for imported events (idempotent imports)
    origin: Mapped[str | None] = mapped_column(String(100))


class CounterfactualRow(Base):
    __tablename__ = "counterfactual_results"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    decision_id: Mapped[int] = mapped_column(ForeignKey("step_decisions.id"), index=True)
    choice: Mapped[int | None] = mapped_column(Integer)
    probabilities: Mapped[list[float] | None] = mapped_column(Json("counterfactual_results.probabilities"))
    details: Mapped[dict[str, Any]] = mapped_column(Json("counterfactual_results.details"), default=dict)
    flipped: Mapped[bool] = mapped_column(Boolean)
    trajectory: Mapped[list[Any] | None] = mapped_column(Json("counterfactual_results.trajectory"))
    metrics: Mapped[dict[str, Any] | None] = mapped_column(Json("counterfactual_results.metrics"))
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class CounterfactualEditRow(Base):
    __tablename__ = "counterfactual_edits"
    counterfactual_id: Mapped[int] = mapped_column(
        ForeignKey("counterfactual_results.id", ondelete="CASCADE"), primary_key=True)
    edit_id: Mapped[int] = mapped_column(ForeignKey("caption_edits.id"), primary_key=True, index=True)


class CorrectionSetRow(Base):
    __tablename__ = "correction_sets"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    author: Mapped[str] = mapped_column(String(200))
    notes: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class CorrectionItemRow(Base):
    __tablename__ = "correction_items"
    __table_args__ = (
        _one_of("correction_items", "status", ITEM_STATUSES),
        _one_of("correction_items", "review", REVIEWS),
        UniqueConstraint("set_id", "edit_id", name="uq_correction_items_set_edit"),
        Index("ix_correction_items_status_review_edit", "status", "review", "edit_id"),
        Index("ix_correction_items_author_status_review_edit", "author", "status", "review", "edit_id"),
        Index("ix_correction_items_edit", "edit_id"),
    )
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    set_id: Mapped[int] = mapped_column(ForeignKey("correction_sets.id", ondelete="CASCADE"))
    edit_id: Mapped[int] = mapped_column(ForeignKey("caption_edits.id"))
    #: the edit's author, copied (edits never change) so curation filters need no join
    author: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(16), default="draft")
    review: Mapped[str] = mapped_column(String(16), default="pending")
    reviewer: Mapped[str | None] = mapped_column(String(200))
    notes: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class ReviewEventRow(Base):
    """One verdict on a correction item (or its reset to pending when the item left review):
    **append-only**, so a verdict that replaced another reviewer's keeps the first one."""

    __tablename__ = "review_events"
    __table_args__ = (_one_of("review_events", "review", REVIEWS),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    item_id: Mapped[int] = mapped_column(ForeignKey("correction_items.id", ondelete="CASCADE"), index=True)
    review: Mapped[str] = mapped_column(String(16))
    #: None for a reset (the item went back to draft or was discarded)
    reviewer: Mapped[str | None] = mapped_column(String(200))
    notes: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
