"""The shape of one ``records.jsonl`` line, as `langnav import` reads it (pydantic models).

`check_record(path, where, record)` validates a parsed line completely before anything is
written: every key the importer reads, nested ones included (the run, model, episode, decision
and teacher parts of a record about a decision; every edit), with strict types (no ``"1"`` for 1,
no ``true`` for 1), timestamps that `datetime.fromisoformat` reads, statuses and reviews the
database allows, the ``*_json`` fields holding JSON objects, and no text longer than the
database column it is stored in, and no metric outside the range the scorer gives it
(`core.eval.metrics`: NE and TL finite and at least 0, SR, OSR, SPL, nDTW and SDTW from 0 to 1;
an episode's and, where they hold one, a run's and a re-rollout's ``metrics_json``) (`Fits`: PostgreSQL refuses a varchar(200) value of 201
characters where SQLite keeps it, so both refuse it here; a model's name is only a label and is
shortened instead, `storage.provenance.ensure_model`). The first problem becomes a
`DataError` naming the file, ``line N.key.path`` and what was wrong. Keys the importer does not
read are ignored (records carry more for people and training, e.g. prompts).
"""

from __future__ import annotations

import json
import math
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StringConstraints, ValidationError

from core.errors import DataError
from storage.schema import (
    ITEM_STATUSES, REVIEWS, CaptionEditRow, CorrectionItemRow, CorrectionSetRow, EpisodeResultRow, ModelRow, RunRow, StepDecisionRow,
)


def _iso_time(text: str) -> str:
    datetime.fromisoformat(text)  # a ValueError names the text: "Invalid isoformat string: ..."
    return text


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not a JSON number (JSON has no NaN or infinity)")


def _finite(digits: str) -> float:
    value = float(digits)
    if not math.isfinite(value):
        raise ValueError(f"{digits} is a number too large for a float (read as infinity)")
    return value


def _json_object(text: str) -> str:
    """JSON text of an object, read as strictly as the line around it (`core.textfiles.parse_json`):
    no NaN or infinity, which the database would keep and an export write as null."""
    try:
        value = json.loads(text, parse_constant=_no_constant, parse_float=_finite)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not JSON text ({exc.msg} at column {exc.colno})") from None
    if not isinstance(value, dict):
        raise ValueError(f"JSON text of a {type(value).__name__}, expected an object")
    return text


METRIC_RANGES = {"ne": (0.0, math.inf), "tl": (0.0, math.inf), "sr": (0.0, 1.0), "osr": (0.0, 1.0), "spl": (0.0, 1.0),
                 "ndtw": (0.0, 1.0), "sdtw": (0.0, 1.0)}
"""What `core.eval.metrics` can give each metric, one episode's or a mean (NE and TL in metres)."""


def _in_range(name: str, value: Any) -> str | None:
    """Why ``value`` cannot be metric ``name`` (`METRIC_RANGES`), or None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"{name} {value!r} is not a number"
    low, high = METRIC_RANGES[name]
    if not math.isfinite(value):
        return f"{name} {value!r} is not a finite number (a number too large for a float reads as infinity)"
    if not low <= value <= high:
        bounds = f"at least {low:g} (metres)" if high == math.inf else f"from {low:g} to {high:g}"
        return f"{name} {value!r} is out of range: the scorer gives {bounds} (LANGNAV_FORMAT §9)"
    return None


def Metric(name: str) -> Any:  # noqa: N802 (a type)
    """A float in the range `core.eval.metrics` gives metric ``name``."""
    def check(value: float) -> float:
        problem = _in_range(name, value)
        if problem:
            raise ValueError(problem)
        return value
    return Annotated[float, AfterValidator(check)]


def _metrics_object(text: str) -> str:
    """A JSON object whose metric keys (`METRIC_RANGES`, when present) are in range; other keys
    (``count``, a run's notes) are left alone."""
    for name, value in json.loads(_json_object(text)).items():
        problem = _in_range(name, value) if name in METRIC_RANGES else None
        if problem:
            raise ValueError(problem)
    return text


def Fits(column: Any) -> Any:  # noqa: N802 (a type)
    """Text of at most the length of ``column`` (a mapped String(N) column of `storage.schema`)."""
    return Annotated[str, StringConstraints(max_length=column.type.length)]


IsoTime = Annotated[str, AfterValidator(_iso_time)]
JsonObject = Annotated[str, AfterValidator(_json_object)]
MetricsObject = Annotated[str, AfterValidator(_metrics_object)]


class _Part(BaseModel):
    model_config = ConfigDict(strict=True, extra="ignore")


class EditPart(_Part):
    id: int
    scan: Fits(CaptionEditRow.scan)
    viewpoint: Fits(CaptionEditRow.viewpoint)
    view: int
    scope: Literal["correction", "probe"]
    action: Literal["edit", "undo"]
    old_text: str
    new_text: str
    author: Fits(CaptionEditRow.author)
    created_at: IsoTime
    status: Literal[ITEM_STATUSES]  # type: ignore[valid-type]
    review: Literal[REVIEWS]  # type: ignore[valid-type]
    updated_at: IsoTime
    reason: Optional[Fits(CaptionEditRow.reason)] = None
    reviewer: Optional[Fits(CorrectionItemRow.reviewer)] = None
    notes: Optional[str] = None
    origin: Optional[str] = None


class DatasetPart(_Part):
    fingerprint: str
    path: str


class Point(_Part):
    viewpoint: str
    heading: float
    elevation: float


class RunPart(_Part):
    id: int
    split: Fits(RunRow.split)
    decode: Fits(RunRow.decode)
    created_at: IsoTime
    config_json: JsonObject
    metrics_json: MetricsObject


class ModelPart(_Part):
    name: str
    path: str
    adapter: Optional[str]
    revision: Fits(ModelRow.revision)


class EpisodePart(_Part):
    trajectory: list[Point]
    ne: Metric("ne")
    success: bool
    oracle_success: bool
    spl: Metric("spl")
    tl: Metric("tl")
    ndtw: Metric("ndtw")
    sdtw: Metric("sdtw")
    first_wrong_step: Optional[Annotated[int, Field(ge=1)]]
    n_steps: Annotated[int, Field(ge=0)]


class CandidatePart(_Part):
    viewpoint: str
    view: int
    direction: str
    original_caption: str


class TeacherPart(_Part):
    choice: Optional[int]


class DecisionRef(_Part):
    details_json: JsonObject


class RerolloutPart(_Part):
    trajectory: list[Point]
    metrics_json: MetricsObject


class Record(_Part):
    """A record of a correction or probe (its decision part may be empty)."""

    schema_version: int
    record_id: str
    set: Fits(CorrectionSetRow.name)
    edit_type: str
    scan: Fits(EpisodeResultRow.scan)
    viewpoint: Fits(StepDecisionRow.viewpoint)
    author: Fits(CorrectionSetRow.author)
    edits: list[EditPart]
    dataset: DatasetPart
    candidates: list[Any]


class DecisionRecord(Record):
    """A record about one stored step decision: what the importer needs to rebuild its run,
    episode, decision and counterfactual.

    ``viewpoint`` and ``view`` (top level) are where the agent stood and which way it faced at
    that step: ``view`` is the agent's own view index (0..35) at ``viewpoint``, the one it entered
    through (the episode's start view at step 1), which the prompt's direction phrases ("To your
    150 degree right") are relative to; the importer stores it as the decision's view. It is not
    a corrected view: those are ``edits[].view`` (with ``edits[].viewpoint``), and the views the
    decision offered are ``candidates[].view`` (each candidate's caption is that view's).
    A record of an edit made outside a decision has ``view`` null, like its other decision keys.
    """

    split: str
    instr_id: Fits(EpisodeResultRow.instr_id)
    step: int
    view: int  # the agent's heading view at the decision, not an edited view (see the docstring)
    template_revision: Fits(RunRow.template_revision)
    run: RunPart
    model: ModelPart
    episode: EpisodePart
    decision: DecisionRef
    teacher_action: TeacherPart
    candidates: list[CandidatePart]  # type: ignore[assignment]
    probabilities_before: Optional[list[float]]
    choice_before: Optional[int]
    generated_text_before: Optional[str]
    answer_before: str
    prompt_hash: Fits(StepDecisionRow.prompt_hash)
    flipped: Optional[bool] = None
    probabilities_after: Optional[list[float]] = None
    choice_after: Optional[int] = None
    rerollout: Optional[RerolloutPart] = None


def _key(where: str, location: tuple[Any, ...]) -> str:
    key = where
    for part in location:
        key += f"[{part}]" if isinstance(part, int) else f".{part}"
    return key


def check_record(path: Path, where: str, record: Any) -> None:
    """Raise a `DataError` at ``where`` (``line N``) for the first problem of a parsed record."""
    if not isinstance(record, dict):
        raise DataError(path, f"expected an object, got {type(record).__name__}", where)
    model = DecisionRecord if record.get("decision") is not None else Record
    try:
        model.model_validate(record)
    except ValidationError as exc:
        error = exc.errors(include_url=False)[0]
        problem = error["msg"].removeprefix("Value error, ")
        if error["type"] == "missing":
            problem = "missing key"
        raise DataError(path, problem, _key(where, tuple(error["loc"]))) from None
