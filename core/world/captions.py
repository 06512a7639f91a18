"""Perception text of every view (LANGNAV_FORMAT §4) and overlays of edited captions.

A `CaptionSource` answers ``caption(scan, viewpoint, view)``. `CaptionStore` reads the caption
files lazily, one scan at a time; `CaptionOverlay` layers replacement texts over any source
without touching the files (how edits and counterfactual probes are applied).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Protocol

from core.errors import DataError, LangNavError, UnknownIdError, first_few
from core.textfiles import read_json
from core.world.views import VIEWS_PER_VIEWPOINT

if TYPE_CHECKING:
    from core.world.graph import NavGraph

ViewKey = tuple[str, str, int]  # (scan, viewpoint, view)
_BOX = re.compile(r"^\s*-?\d+(\.\d+)?(\s+-?\d+(\.\d+)?){3}\s*$")
_NUMBER = re.compile(r"^\s*\d+(\.\d*)?([eE][-+]?\d+)?\s*$")
MAX_CAPTION_CHARS = 500  # a view's global_cap in a file, as in an edit (storage.edits): real R2R's longest is 154
CAPTION_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f]")  # C0 but a tab, DEL, C1: no caption holds one
_OBJECT_TEXT_BREAK = re.compile("[\n\r]|" + CAPTION_CONTROL.pattern)  # what an object's class or caption cannot hold
_OBJECT_KEYS = {"obj_class", "coordinates", "confidence", "caption"}
_VIEW_KEYS = {"global_cap", "dense_cap"}
_VIEW_ORDER = tuple(str(view) for view in range(VIEWS_PER_VIEWPOINT))  # a viewpoint's view keys, "0".."35"
_VIEW_NAMES = frozenset(_VIEW_ORDER)
_FIELD_EXAMPLES = {"obj_class": "'chair'", "coordinates": "'10 20 110 220'", "confidence": "'0.87'",
                   "caption": "'a wooden chair'"}


@dataclass(frozen=True)
class DetectedObject:
    """One detector region of a view: class, box ``"x1 y1 x2 y2"`` (640x480 px), confidence, caption."""

    obj_class: str
    coordinates: str
    confidence: str
    caption: str

    @property
    def box(self) -> tuple[float, float, float, float]:
        x1, y1, x2, y2 = (float(v) for v in self.coordinates.split())
        return (x1, y1, x2, y2)

    @property
    def area(self) -> float:
        x1, y1, x2, y2 = self.box
        return max(0.0, x2 - x1) * max(0.0, y2 - y1)

    def to_json(self) -> dict[str, str]:
        return {"obj_class": self.obj_class, "coordinates": self.coordinates,
                "confidence": self.confidence, "caption": self.caption}


@dataclass(frozen=True)
class ViewCaption:
    """The text of one view: the global caption and the detected objects."""

    global_cap: str
    dense_cap: tuple[DetectedObject, ...] = ()

    def with_text(self, text: str) -> "ViewCaption":
        """The same view with its global caption replaced (objects kept)."""
        return replace(self, global_cap=text)

    def to_json(self) -> dict[str, Any]:
        return {"global_cap": self.global_cap, "dense_cap": [o.to_json() for o in self.dense_cap]}


class CaptionSource(Protocol):
    """Anything that answers the caption of a view."""

    def caption(self, scan: str, viewpoint: str, view: int) -> ViewCaption: ...


class CaptionStore:
    """Caption files of a dataset, ``{root}/{scan}.json``, validated and cached per scan."""

    def __init__(self, root: Path, graph_of: Callable[[str], "NavGraph"] | None = None):
        """``graph_of(scan)``, when given, is the scan's navigation graph: a scan's file must then
        cover its included viewpoints and hold no viewpoint its connectivity file lacks."""
        self.root = Path(root)
        self._graph_of = graph_of
        self._scans: dict[str, dict[str, tuple[ViewCaption, ...]]] = {}

    def caption(self, scan: str, viewpoint: str, view: int) -> ViewCaption:
        views = self.viewpoint(scan, viewpoint)
        if not 0 <= view < VIEWS_PER_VIEWPOINT:
            raise UnknownIdError(f"view {view} is out of range 0..35")
        return views[view]

    def viewpoint(self, scan: str, viewpoint: str) -> tuple[ViewCaption, ...]:
        """All 36 views of one viewpoint."""
        captions = self.scan(scan)
        if viewpoint not in captions:
            raise DataError(self.root / f"{scan}.json", "viewpoint has no captions", viewpoint)
        return captions[viewpoint]

    def scan(self, scan: str) -> dict[str, tuple[ViewCaption, ...]]:
        """All captions of one scan (loaded and validated on first use)."""
        if scan not in self._scans:
            path = self.root / f"{scan}.json"
            captions = parse_caption_file(path, read_json(path))
            if self._graph_of:
                _check_against_graph(path, captions, self._graph_of(scan))
            self._scans[scan] = captions
        return self._scans[scan]


def _check_against_graph(path: Path, captions: Mapping[str, Any], graph: "NavGraph") -> None:
    """Every included viewpoint of ``graph`` has captions, and every viewpoint captioned is one of
    the scan's connectivity file (an excluded one is a real panorama, its captions unused): one it
    lacks is a typo or another scan's, whose captions no episode would ever read."""
    for viewpoint in graph.viewpoints():
        if viewpoint not in captions:
            raise DataError(path, "missing viewpoint (every included viewpoint needs captions)", viewpoint)
    unknown = [vp for vp in captions if vp not in graph and not graph.is_excluded(vp)]
    if unknown:
        more = f" ({len(unknown)} such viewpoints: {first_few(unknown)})" if len(unknown) > 1 else ""
        raise DataError(path, f"viewpoint not in scan {graph.scan}'s connectivity file{more}: its captions would never "
                              "be read (a mistyped id, or another scan's captions?); fix or remove it", unknown[0] or "''")


def parse_caption_file(path: Path, data: Any) -> dict[str, tuple[ViewCaption, ...]]:
    """Validate a caption file: every viewpoint has views "0".."35", each with a string
    ``global_cap`` and a list ``dense_cap`` of well-formed regions (optional: none when absent),
    and no other key (a misspelt ``dense_cap`` is an error, not a view without objects)."""
    if not isinstance(data, dict):
        raise DataError(path, f"expected an object keyed by viewpoint, got {type(data).__name__}")
    return {vp: _viewpoint_views(path, vp, views) for vp, views in data.items()}


def _viewpoint_views(path: Path, vp: str, views: Any) -> tuple[ViewCaption, ...]:
    if not isinstance(views, dict):
        raise DataError(path, "expected an object keyed by view index", vp)
    if views.keys() == _VIEW_NAMES:  # the usual viewpoint: each view checked before any message is built
        return tuple(_well_formed(views[key]) or _view(path, f"{vp}.{key}", views[key]) for key in _VIEW_ORDER)
    result = []
    for view in range(VIEWS_PER_VIEWPOINT):
        key = str(view)
        if key not in views:
            raise DataError(path, "missing view (every viewpoint needs views 0..35)", f"{vp}.{key}")
        result.append(_view(path, f"{vp}.{key}", views[key]))
    extra = set(views) - {str(v) for v in range(VIEWS_PER_VIEWPOINT)}
    if extra:
        raise DataError(path, f"unknown view key(s) {sorted(extra)}", vp)
    return tuple(result)


def _well_formed(entry: Any) -> ViewCaption | None:
    """The view's caption when ``entry`` passes every check `_view` makes, else None (for `_view`
    to say what is wrong): `_view`'s answer on a good view, reached without the key names, key
    sets and sorted lists `_view` builds for its messages (a real R2R split's caption files hold
    275,000 views and 450,000 objects)."""
    if type(entry) is not dict or not (len(entry) == 1 or (len(entry) == 2 and "dense_cap" in entry)):
        return None
    text, dense = entry.get("global_cap"), entry.get("dense_cap", [])
    if (type(text) is not str or not text.strip() or len(text) > MAX_CAPTION_CHARS or "\n" in text or "\r" in text
            or CAPTION_CONTROL.search(text) or type(dense) is not list):
        return None
    objects = []
    for obj in dense:
        if type(obj) is not dict or len(obj) != 4:
            return None
        try:
            fields = obj["obj_class"], obj["coordinates"], obj["confidence"], obj["caption"]
        except KeyError:
            return None
        if (type(fields[0]) is not str or type(fields[1]) is not str or type(fields[2]) is not str
                or type(fields[3]) is not str or _BOX.match(fields[1]) is None or _NUMBER.match(fields[2]) is None
                or float(fields[2]) > 1 or _OBJECT_TEXT_BREAK.search(fields[0]) or _OBJECT_TEXT_BREAK.search(fields[3])
                or not fields[0].strip() or not fields[3].strip()):
            return None
        objects.append(DetectedObject(*fields))
    return ViewCaption(text, tuple(objects))


def _view(path: Path, where: str, entry: Any) -> ViewCaption:
    """The view's caption, every check `_well_formed` makes, with a `DataError` naming the key
    and the problem."""
    if not isinstance(entry, dict):
        raise DataError(path, f"expected an object with a string global_cap, got {type(entry).__name__}", where)
    if "global_cap" not in entry:
        raise DataError(path, "missing key (every view needs a string global_cap)", f"{where}.global_cap")
    unknown = sorted(set(entry) - _VIEW_KEYS)
    if unknown:  # e.g. a misspelt dense_cap, whose objects would otherwise be dropped unseen
        raise DataError(path, f"unknown key(s) {unknown} (a view holds global_cap and dense_cap only)", where)
    _check_global_cap(path, f"{where}.global_cap", entry["global_cap"])
    dense = entry.get("dense_cap", [])
    if not isinstance(dense, list):
        raise DataError(path, "expected a list", f"{where}.dense_cap")
    objects = tuple(_detected_object(path, f"{where}.dense_cap[{i}]", obj) for i, obj in enumerate(dense))
    return ViewCaption(entry["global_cap"], objects)


def _check_global_cap(path: Path, key: str, text: Any) -> None:
    """A view's caption is one non-blank line of at most MAX_CAPTION_CHARS, without control characters."""
    if not isinstance(text, str):
        raise DataError(path, f"wrong type {type(text).__name__} (expected a string)", key)
    if not text.strip():
        raise DataError(path, "an empty caption (the agent answers with a view's caption, so every view needs one)", key)
    if len(text) > MAX_CAPTION_CHARS:  # a studio edit could not restore it, an export not import it
        raise DataError(path, f"a caption of {len(text)} characters, over the limit of {MAX_CAPTION_CHARS} "
                              "that an edit of it has (real R2R captions are at most 154): shorten it", key)
    if "\n" in text or "\r" in text:
        raise DataError(path, "a caption is one line (the prompt lists one view per line and the model's answer ends "
                              "at a line break)", key)
    control = CAPTION_CONTROL.search(text)
    if control:  # ESC starts a terminal escape sequence: `langnav prompt` prints captions as they are
        raise DataError(path, f"holds the control character U+{ord(control.group()):04X} (no captioner writes one; "
                              "printed, an ESC drives the terminal): remove it", key)


def _detected_object(path: Path, key: str, obj: Any) -> DetectedObject:
    """One ``dense_cap`` entry: exactly the four string fields, a box, a confidence 0..1, and a
    class and caption that are one non-blank line each."""
    if not isinstance(obj, dict):
        raise DataError(path, f"expected an object with string fields {sorted(_OBJECT_KEYS)}, "
                              f"got {type(obj).__name__}", key)
    missing, unknown = sorted(_OBJECT_KEYS - set(obj)), sorted(set(obj) - _OBJECT_KEYS)
    if missing or unknown:
        found = [f"missing key(s) {missing}"] * bool(missing) + [f"unknown key(s) {unknown}"] * bool(unknown)
        raise DataError(path, f"{'; '.join(found)} (expected exactly the string fields {sorted(_OBJECT_KEYS)})", key)
    for field in sorted(_OBJECT_KEYS):
        if not isinstance(obj[field], str):
            raise DataError(path, f"wrong type {type(obj[field]).__name__} (expected a string, e.g. "
                                  f"{_FIELD_EXAMPLES[field]})", f"{key}.{field}")
    if not _BOX.match(obj["coordinates"]):
        raise DataError(path, f"coordinates {obj['coordinates']!r} are not 'x1 y1 x2 y2'", key)
    if not _NUMBER.match(obj["confidence"]):
        raise DataError(path, f"confidence {obj['confidence']!r} is not a number such as '0.87'", f"{key}.confidence")
    if float(obj["confidence"]) > 1:  # in percent, every object would pass the 0.5 cut the prompt applies
        raise DataError(path, f"confidence {obj['confidence']!r} is above 1: a detector's probability, 0..1 such as "
                              "'0.87' (was it written in percent?)", f"{key}.confidence")
    for field in ("obj_class", "caption"):
        _check_object_text(path, f"{key}.{field}", obj[field])
    return DetectedObject(obj["obj_class"], obj["coordinates"], obj["confidence"], obj["caption"])


def _check_object_text(path: Path, key: str, text: str) -> None:
    """A detected object's class or caption is one non-blank line without control characters:
    with object details on, each object is one line of the prompt (LANGNAV_FORMAT §6), so a line
    break in it would add lines that read as the prompt's structure, and a blank one (when the
    chosen fields are all blank) a blank line, which only the template writes
    (`core.prompting.template.head_length` relies on it)."""
    if not text.strip():
        raise DataError(path, "an empty or blank text (with object details on, it would write a blank line into the "
                              "prompt, which only the template writes): give the object its text or remove it", key)
    if "\n" in text or "\r" in text:
        raise DataError(path, "a detected object's text is one line (with object details on, the prompt lists one "
                              "object per line)", key)
    control = CAPTION_CONTROL.search(text)
    if control:
        raise DataError(path, f"holds the control character U+{ord(control.group()):04X} (no captioner writes one; "
                              "printed, an ESC drives the terminal): remove it", key)


class OverrideError(LangNavError):
    """A caption overlay's replacement that names no real view, or holds no usable text; the
    message names the (scan, viewpoint, view) key and the problem."""


class CaptionOverlay:
    """A caption source with some global captions replaced, the base left untouched.

    ``overrides`` maps (scan, viewpoint, view) to replacement text; lookups of other views fall
    through to ``base``. Overlays stack: an overlay's base may be another overlay.

    Every replacement is checked when the overlay is built (`OverrideError`): the key is a
    (scan, viewpoint, view) triple of non-empty ids and a view 0..35, the text a non-blank string
    of one line (a caption, as the files hold them). That the viewpoint is one ``base`` has
    captions for is checked the first time the overlay answers for the key's scan (asking the base
    reads that scan's caption file, which building an overlay of many scans' corrections should not).
    """

    def __init__(self, base: CaptionSource, overrides: Mapping[ViewKey, str] | None = None):
        self.base = base
        self.overrides: dict[ViewKey, str] = dict(overrides or {})
        for key, text in self.overrides.items():
            _check_override(key, text)
        self._checked_scans: set[str] = set()

    def caption(self, scan: str, viewpoint: str, view: int) -> ViewCaption:
        if scan not in self._checked_scans:
            self._check_scan(scan)
        original = self.base.caption(scan, viewpoint, view)
        text = self.overrides.get((scan, viewpoint, view))
        return original if text is None else original.with_text(text)

    def with_overrides(self, overrides: Mapping[ViewKey, str]) -> "CaptionOverlay":
        """A new overlay with more replacements on top of this one's (this one unchanged)."""
        return CaptionOverlay(self.base, {**self.overrides, **overrides})

    def _check_scan(self, scan: str) -> None:
        """Each replacement of ``scan`` names a view the base has (its error, e.g. a caption file's,
        said as the override's)."""
        for key in [k for k in self.overrides if k[0] == scan]:
            try:
                self.base.caption(*key)
            except LangNavError as exc:
                raise OverrideError(f"caption override {key!r}: names no view the captions hold ({exc})") from None
        self._checked_scans.add(scan)


def _check_override(key: Any, text: Any) -> None:
    """`OverrideError` unless ``key`` is (scan, viewpoint, view 0..35) and ``text`` one non-blank line."""
    where = f"caption override {key!r}"
    if not (isinstance(key, tuple) and len(key) == 3):
        raise OverrideError(f"{where}: expected a (scan, viewpoint, view) key")
    scan, viewpoint, view = key
    if not (isinstance(scan, str) and scan and isinstance(viewpoint, str) and viewpoint):
        raise OverrideError(f"{where}: the scan and the viewpoint are non-empty ids (strings)")
    if not isinstance(view, int) or isinstance(view, bool) or not 0 <= view < VIEWS_PER_VIEWPOINT:
        raise OverrideError(f"{where}: the view is a number 0..{VIEWS_PER_VIEWPOINT - 1}, got {view!r}")
    if not isinstance(text, str):
        raise OverrideError(f"{where}: the replacement is text, got {type(text).__name__}")
    if not text.strip():
        raise OverrideError(f"{where}: an empty caption (the agent answers with a view's caption)")
    if "\n" in text or "\r" in text:
        raise OverrideError(f"{where}: a caption is one line (the prompt lists one view per line)")
    control = CAPTION_CONTROL.search(text)
    if control:
        raise OverrideError(f"{where}: holds the control character U+{ord(control.group()):04X}")
