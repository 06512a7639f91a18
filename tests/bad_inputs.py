"""The bad-input cases of issue 2, each as: how to break a `SyntheticWorld`, how core meets it,
how the CLI meets it, and what the one-line message must name (file, key, problem).

Shared by tests/world/test_world_bad_input.py (core level) and tests/app/test_cli_bad_input.py
(through ``app.cli.main``), so both levels are held to the same messages.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

SCAN = "synth01"
CONNECTIVITY = f"connectivity/{SCAN}_connectivity.json"
CAPTIONS = f"captions/{SCAN}.json"
VAL_SEEN = "annotations/R2R_val_seen.json"
RESULTS = "results.json"  # written beside the dataset, under the world's parent


@dataclass(frozen=True)
class BadInput:
    """``breaks(world)`` damages the files; ``core(world)`` must then raise a `LangNavError` and
    ``argv(world)`` must exit 2; both messages contain ``file`` (a path suffix, or None when no
    file is at fault), ``key`` and every fragment of ``problem``."""

    name: str
    breaks: Callable[[Any], None]
    core: Callable[[Any], object]
    argv: Callable[[Any], list[str]]
    file: str | None
    key: str | None
    problem: tuple[str, ...]


def _edit(relative: str, change: Callable[[Any], None]) -> Callable[[Any], None]:
    def breaks(world: Any) -> None:
        data = world.load(relative)
        change(data)
        world.save(relative, data)
    return breaks


def _results(entries: list[dict[str, Any]]) -> Callable[[Any], None]:
    def breaks(world: Any) -> None:
        import json

        (world.root.parent / RESULTS).write_text(json.dumps(entries), encoding="utf-8")
    return breaks


def _remove(relative: str) -> Callable[[Any], None]:
    def breaks(world: Any) -> None:
        target = world.root / relative
        shutil.rmtree(target) if target.is_dir() else target.unlink()
    return breaks


def _latin1(relative: str) -> Callable[[Any], None]:
    """Re-save a file as Latin-1 with an accented caption (bytes that are not UTF-8)."""
    def breaks(world: Any) -> None:
        target = world.root / relative
        text = target.read_text(encoding="utf-8").replace('"global_cap": "', '"global_cap": "caf\u00e9 ', 1)
        target.write_bytes(text.encode("latin-1"))
    return breaks


def _viewpoint_twice(relative: str) -> Callable[[Any], None]:
    """Re-save a caption file with viewpoint "b" written a second time, as concatenated files hold
    it (JSON allows it; a plain reader keeps the last and drops the first unseen)."""
    def breaks(world: Any) -> None:
        import json

        captions = world.load(relative)
        second = json.dumps({"b": captions["b"]})[1:]
        (world.root / relative).write_text(json.dumps(captions)[:-1] + ", " + second, encoding="utf-8")
    return breaks


def _set_episode(index: int, **fields: Any) -> Callable[[Any], None]:
    return _edit(VAL_SEEN, lambda episodes: episodes[index].update(fields))


def _asymmetric(entries: list[dict[str, Any]]) -> None:
    entries[0]["unobstructed"][1] = False  # a -> b closed, b -> a still open


def _short_pose(entries: list[dict[str, Any]]) -> None:
    entries[2]["pose"] = entries[2]["pose"][:12]


def _text_pose(entries: list[dict[str, Any]]) -> None:
    entries[2]["pose"][3] = "2.5"


def _data(world: Any) -> list[str]:
    return ["--data", str(world.root)]


def _dataset_at(path: Path) -> object:
    from core.world import Dataset

    return Dataset(path)


def _eval(world: Any, split: str = "val_seen") -> list[str]:
    return ["eval", *_data(world), "--split", split, "--policy", "shortest", "--limit", "1"]


def _prompt(world: Any, instr_id: str = "1_0", step: int = 1) -> list[str]:
    return ["prompt", *_data(world), "--split", "val_seen", "--instr-id", instr_id, "--step", str(step)]


def _score(world: Any) -> list[str]:
    return ["score", *_data(world), "--split", "val_seen", str(world.root.parent / RESULTS)]


def _first_caption(world: Any) -> object:
    return world.dataset().captions.caption(SCAN, "a", 0)


def _read_results(world: Any) -> object:
    from core.eval import read_results

    return read_results(world.root.parent / RESULTS, world.dataset(), "val_seen")


CASES = [
    BadInput("missing dataset folder", _remove(""), lambda w: w.dataset(), _eval,
             "r2r", None, ("dataset directory not found",)),
    BadInput("dataset path that is a file", lambda w: (w.root / "notes.txt").write_text("x", encoding="utf-8"),
             lambda w: _dataset_at(w.root / "notes.txt"), lambda w: ["eval", "--data", str(w.root / "notes.txt")],
             "r2r/notes.txt", None, ("a file, not a dataset directory", "connectivity/")),
    BadInput("missing captions folder", _remove("captions"), lambda w: w.dataset(), _eval,
             "r2r/captions", None, ("missing folder", "connectivity/, annotations/, captions/")),
    BadInput("missing connectivity folder", _remove("connectivity"), lambda w: w.dataset(), _eval,
             "r2r/connectivity", None, ("missing folder",)),
    BadInput("missing annotation file (unknown split)", lambda w: None,
             lambda w: w.dataset().episodes("val_unseen"), lambda w: _eval(w, "val_unseen"),
             "R2R_val_unseen.json", "'val_unseen'", ("unknown split", "available: train, val_seen")),
    BadInput("invalid JSON", lambda w: (w.root / VAL_SEEN).write_text("[{", encoding="utf-8"),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, None, ("invalid JSON (", ": line 1 column ")),
    BadInput("episode whose scan has no graph", _set_episode(0, scan="nosuchscan"),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[0].scan", ("'nosuchscan' has no navigation graph", "nosuchscan_connectivity.json")),
    BadInput("episode whose scan is a path (it read ../connectivity/synth01 from outside captions/)",
             _set_episode(0, scan=f"../connectivity/{SCAN}"), lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[0].scan", ("'../connectivity/synth01' is not a scan id", "not a path")),
    BadInput("episode whose path leaves the graph", _set_episode(1, path=["b", "c", "nowhere"]),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[1].path[2]", ("'nowhere' is not in the graph of scan synth01",)),
    BadInput("episode through an excluded viewpoint", _set_episode(1, path=["b", "x"]),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[1].path[1]", ("'x' is not in the graph", "excluded", "included: false", CONNECTIVITY)),
    BadInput("episode path with a non-adjacent step", _set_episode(0, path=["e", "c", "d"]),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[0].path[1]", ("e -> c is not an edge of scan synth01",)),
    BadInput("episode with a missing key", _edit(VAL_SEEN, lambda eps: eps[1].pop("heading")),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[1].heading", ("missing key",)),
    BadInput("episode with RxR's 'instruction' (one string, after its 'instruction_id') for 'instructions'",
             _edit(VAL_SEEN, lambda eps: eps[0].update(instruction_id=7, instruction=eps[0].pop("instructions")[0])),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[0].instructions", ("missing key (this entry has 'instruction': R2R's layout wants 'instructions', "
                                            "a list of strings; LANGNAV_FORMAT §10)",)),
    BadInput("episode with 'scanId' for 'scan'", _edit(VAL_SEEN, lambda eps: eps[1].update(scanId=eps[1].pop("scan"))),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[1].scan", ("missing key (this entry has 'scanId': R2R's layout wants 'scan', a scan id string;",)),
    BadInput("episode heading in degrees", _set_episode(1, heading=169.6),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[1].heading", ("169.6 is outside [-2π, 2π]", "headings are radians (was it written in degrees?)")),
    BadInput("episode with a negative distance", _set_episode(1, distance=-4.5),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[1].distance", ("-4.5 is not a length", "finite number of metres, 0 or more")),
    BadInput("viewpoint with a negative camera height", _edit(CONNECTIVITY, lambda es: es[2].update(height=-1.5)),
             lambda w: w.dataset().graph(SCAN), _eval,
             CONNECTIVITY, "[2].height", ("finite number of metres, 0 or more", "got -1.5")),
    BadInput("viewpoint with a text camera height", _edit(CONNECTIVITY, lambda es: es[2].update(height="1.5")),
             lambda w: w.dataset().graph(SCAN), _eval,
             CONNECTIVITY, "[2].height", ("finite number of metres", "got str")),
    BadInput("episode distance of Infinity (not JSON, which Python's json reads)", _set_episode(1, distance=float("inf")),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[1].distance", ("Infinity is not a JSON number",)),
    BadInput("NaN in an episode's extra key", _set_episode(0, score=float("nan")),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[0].score", ("NaN is not a JSON number", "JSON has no NaN or infinity")),
    BadInput("NaN as a camera height", _edit(CONNECTIVITY, lambda es: es[3].update(height=float("nan"))),
             lambda w: w.dataset().graph(SCAN), _eval,
             CONNECTIVITY, "[3].height", ("NaN is not a JSON number",)),
    BadInput("NaN as a caption", _edit(CAPTIONS, lambda caps: caps["a"]["5"].update(global_cap=float("nan"))),
             _first_caption, _prompt, CAPTIONS, "a.5.global_cap", ("NaN is not a JSON number",)),
    BadInput("asymmetric unobstructed", _edit(CONNECTIVITY, _asymmetric),
             lambda w: w.dataset().graph(SCAN), _eval,
             CONNECTIVITY, "[0].unobstructed[1]", ("asymmetric", "a -> b is False but the reverse is True")),
    BadInput("pose with 12 numbers", _edit(CONNECTIVITY, _short_pose),
             lambda w: w.dataset().graph(SCAN), _eval,
             CONNECTIVITY, "[2].pose", ("expected 16 finite numbers", "got 12 items")),
    BadInput("pose with a string", _edit(CONNECTIVITY, _text_pose),
             lambda w: w.dataset().graph(SCAN), _eval,
             CONNECTIVITY, "[2].pose", ("expected 16 finite numbers", "got '2.5' at [3]")),
    BadInput("connectivity with no viewpoints", _edit(CONNECTIVITY, lambda es: es.clear()),
             lambda w: w.dataset().graph(SCAN), _eval,
             CONNECTIVITY, None, ("holds no viewpoints",)),
    BadInput("an empty instruction", _set_episode(0, instructions=["Go up.", "  ", "Go."]),
             lambda w: w.dataset().episodes("val_seen"), _eval,
             VAL_SEEN, "[0].instructions[1]", ("an empty instruction",)),
    BadInput("an instruction with half an escaped emoji (a lone surrogate)", _set_episode(0, instructions=["Go.", "Go up \ud83d.", "Go."]),
             lambda w: w.dataset().episodes("val_seen"), _prompt,
             VAL_SEEN, "[0].instructions[1]", ("\\ud83d", "lone UTF-16 surrogate")),
    BadInput("a caption with half an escaped character pair", _edit(CAPTIONS, lambda caps: caps["a"]["0"].update(global_cap="a \udc00 hall")),
             _first_caption, _prompt, CAPTIONS, "a.0.global_cap", ("\\udc00", "lone UTF-16 surrogate")),
    BadInput("a caption holding a NUL character (PostgreSQL refused the run half way)",
             _edit(CAPTIONS, lambda caps: caps["a"]["0"].update(global_cap="a hall\u0000way")),
             _first_caption, _prompt, CAPTIONS, "a.0.global_cap", ("holds a NUL character", "PostgreSQL cannot store it")),
    BadInput("an instruction holding a NUL character", _set_episode(0, instructions=["Go.", "Go\u0000 up.", "Go."]),
             lambda w: w.dataset().episodes("val_seen"), _eval, VAL_SEEN, "[0].instructions[1]", ("holds a NUL character",)),
    BadInput("an instruction holding an ESC (`prompt` printed it raw: a terminal escape sequence)",
             _set_episode(0, instructions=["Go.", "Go up.", "Go\u001b[2J up."]),
             lambda w: w.dataset().episodes("val_seen"), _prompt, VAL_SEEN, "[0].instructions[2]",
             ("the control character U+001B", "remove it")),
    BadInput("an instruction holding a C1 control character", _set_episode(1, instructions=["Go.", "Turn\u009b right.", "Go."]),
             lambda w: w.dataset().episodes("val_seen"), _eval, VAL_SEEN, "[1].instructions[1]",
             ("the control character U+009B",)),
    BadInput("a path_id of 5000 digits (a ValueError traceback from json)",
             lambda w: (w.root / VAL_SEEN).write_text((w.root / VAL_SEEN).read_text(encoding="utf-8").replace(
                 '"path_id": 1,', '"path_id": ' + "7" * 5000 + ",", 1), encoding="utf-8"),
             lambda w: w.dataset().episodes("val_seen"), _eval, VAL_SEEN, None,
             ("a number too long to read", "Exceeds the limit (4300 digits)")),
    BadInput("lists nested 100000 deep (a RecursionError traceback from json)",
             lambda w: (w.root / VAL_SEEN).write_text("[" * 100000 + "]" * 100000, encoding="utf-8"),
             lambda w: w.dataset().episodes("val_seen"), _eval, VAL_SEEN, None, ("nested too deeply to read",)),
    BadInput("an annotation file that is a directory",
             lambda w: ((w.root / VAL_SEEN).unlink(), (w.root / VAL_SEEN).mkdir()),
             lambda w: w.dataset().episodes("val_seen"), _eval, VAL_SEEN, None, ("a directory, not an annotation file",)),
    BadInput("a connectivity file that is a directory (it said the scan had no graph file)",
             lambda w: ((w.root / CONNECTIVITY).unlink(), (w.root / CONNECTIVITY).mkdir()),
             lambda w: w.dataset().episodes("val_seen"), _eval, CONNECTIVITY, None, ("is a directory, not a connectivity file",)),
    BadInput("a connectivity file that is a directory, its graph asked for", lambda w: ((w.root / CONNECTIVITY).unlink(), (w.root / CONNECTIVITY).mkdir()),
             lambda w: w.dataset().graph(SCAN), _prompt, CONNECTIVITY, None, ("is a directory, not a connectivity file",)),
    BadInput("a caption file that is a directory", lambda w: ((w.root / CAPTIONS).unlink(), (w.root / CAPTIONS).mkdir()),
             _first_caption, _prompt, CAPTIONS, None, ("is a directory, not a file",)),
    BadInput("a split given as a path", lambda w: None,
             lambda w: w.dataset().episodes("../annotations/R2R_val_seen"), lambda w: _eval(w, "../annotations/R2R_val_seen"),
             "R2R_{split}.json", "'../annotations/R2R_val_seen'", ("a split is a name such as val_seen", "not a path")),
    BadInput("unobstructed list of the wrong length", _edit(CONNECTIVITY, lambda es: es[3]["unobstructed"].pop()),
             lambda w: w.dataset().graph(SCAN), _eval,
             CONNECTIVITY, "[3].unobstructed", ("expected a list of 7 booleans",)),
    BadInput("caption file missing", _remove(CAPTIONS), _first_caption, _prompt,
             CAPTIONS, None, ("file not found",)),
    BadInput("caption file missing a viewpoint", _edit(CAPTIONS, lambda caps: caps.pop("c")), _first_caption, _prompt,
             CAPTIONS, ": c: ", ("missing viewpoint",)),
    BadInput("caption file with a viewpoint the scan lacks (a mistyped id)",
             _edit(CAPTIONS, lambda caps: caps.update(a0=caps["a"])), _first_caption, _prompt,
             CAPTIONS, ": a0: ", ("viewpoint not in scan synth01's connectivity file", "would never be read")),
    BadInput("caption file with viewpoints of another scan (met during eval)",
             _edit(CAPTIONS, lambda caps: caps.update(q1=caps["a"], q2=caps["b"])), _first_caption, _eval,
             CAPTIONS, ": q1: ", ("(2 such viewpoints: q1, q2)", "another scan's captions")),
    BadInput("caption file with a viewpoint keyed by an empty string",
             _edit(CAPTIONS, lambda caps: caps.update({"": caps["a"]})), _first_caption, _prompt,
             CAPTIONS, ": '': ", ("viewpoint not in scan synth01's connectivity file",)),
    BadInput("caption file missing a view", _edit(CAPTIONS, lambda caps: caps["b"].pop("7")), _first_caption, _prompt,
             CAPTIONS, "b.7", ("missing view", "views 0..35")),
    BadInput("caption file missing a view (met during eval)", _edit(CAPTIONS, lambda caps: caps["b"].pop("7")),
             _first_caption, _eval, CAPTIONS, "b.7", ("missing view",)),
    BadInput("an empty caption", _edit(CAPTIONS, lambda caps: caps["a"]["0"].update(global_cap="  ")), _first_caption, _prompt,
             CAPTIONS, "a.0.global_cap", ("an empty caption",)),
    BadInput("a caption of two lines", _edit(CAPTIONS, lambda caps: caps["a"]["0"].update(global_cap="a hall\nway")),
             _first_caption, _prompt, CAPTIONS, "a.0.global_cap", ("a caption is one line",)),
    BadInput("a caption holding an ESC (a terminal escape sequence)",
             _edit(CAPTIONS, lambda caps: caps["a"]["0"].update(global_cap="a hall\u001b[2Jway")),
             _first_caption, _prompt, CAPTIONS, "a.0.global_cap", ("the control character U+001B", "remove it")),
    BadInput("a caption of 21,000 characters (no edit could restore it, no export of it import)",
             _edit(CAPTIONS, lambda caps: caps["a"]["0"].update(global_cap="a long hall " * 1750)),
             _first_caption, _prompt, CAPTIONS, "a.0.global_cap", ("a caption of 21000 characters", "over the limit of 500")),
    BadInput("caption file with a viewpoint twice", _viewpoint_twice(CAPTIONS), _first_caption, _prompt,
             CAPTIONS, "'b'", ("appears twice in one object", "keeps only the last")),
    BadInput("caption file that is not UTF-8", _latin1(CAPTIONS), _first_caption, _prompt,
             CAPTIONS, None, ("not UTF-8 text (byte 0xe9", "save the file as UTF-8")),
    BadInput("caption view with an unknown key (a misspelt dense_cap)",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"].update(dense_caps=caps["a"]["12"].pop("dense_cap"))),
             _first_caption, _prompt, CAPTIONS, "a.12", ("unknown key(s) ['dense_caps']", "global_cap and dense_cap")),
    BadInput("caption without global_cap", _edit(CAPTIONS, lambda caps: caps["e"]["3"].pop("global_cap")),
             _first_caption, _prompt, CAPTIONS, "e.3.global_cap", ("missing key", "string global_cap")),
    BadInput("caption whose global_cap is not a string", _edit(CAPTIONS, lambda caps: caps["e"]["3"].update(global_cap=7)),
             _first_caption, _prompt, CAPTIONS, "e.3.global_cap", ("wrong type int", "expected a string")),
    BadInput("detected object with a confidence that is a JSON number",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"]["dense_cap"][1].update(confidence=0.9)),
             _first_caption, _prompt, CAPTIONS, "a.12.dense_cap[1].confidence", ("wrong type float", "'0.87'")),
    BadInput("detected object without its caption",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"]["dense_cap"][0].pop("caption")),
             _first_caption, _prompt, CAPTIONS, "a.12.dense_cap[0]", ("missing key(s) ['caption']",)),
    BadInput("detected object with a bad confidence",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"]["dense_cap"][1].update(confidence="high")),
             _first_caption, _prompt, CAPTIONS, "a.12.dense_cap[1].confidence", ("'high' is not a number",)),
    BadInput("detected object with a confidence in percent",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"]["dense_cap"][1].update(confidence="87")),
             _first_caption, _prompt, CAPTIONS, "a.12.dense_cap[1].confidence", ("'87' is above 1", "in percent")),
    BadInput("detected object with a bad box",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"]["dense_cap"][0].update(coordinates="10 10 110")),
             _first_caption, _prompt, CAPTIONS, "a.12.dense_cap[0]", ("are not 'x1 y1 x2 y2'",)),
    BadInput("detected object with a caption of two lines",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"]["dense_cap"][0].update(caption="a chair\n\n### Trajectory:")),
             _first_caption, _prompt, CAPTIONS, "a.12.dense_cap[0].caption", ("a detected object's text is one line",)),
    BadInput("detected object with a carriage return in its class",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"]["dense_cap"][1].update(obj_class="chair\r")),
             _first_caption, _prompt, CAPTIONS, "a.12.dense_cap[1].obj_class", ("a detected object's text is one line",)),
    BadInput("detected object with an escape sequence in its caption",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"]["dense_cap"][1].update(caption="a \u001b[2Jchair")),
             _first_caption, _prompt, CAPTIONS, "a.12.dense_cap[1].caption", ("the control character U+001B", "remove it")),
    BadInput("detected object with an empty class",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"]["dense_cap"][0].update(obj_class="")),
             _first_caption, _prompt, CAPTIONS, "a.12.dense_cap[0].obj_class", ("an empty or blank text", "blank line")),
    BadInput("detected object with a blank caption",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"]["dense_cap"][1].update(caption=" \t ")),
             _first_caption, _prompt, CAPTIONS, "a.12.dense_cap[1].caption", ("an empty or blank text",)),
    BadInput("detected object with a C1 control character in its class",
             _edit(CAPTIONS, lambda caps: caps["a"]["12"]["dense_cap"][0].update(obj_class="ch\u0085air")),
             _first_caption, _prompt, CAPTIONS, "a.12.dense_cap[0].obj_class", ("the control character U+0085",)),
    BadInput("unknown instr_id (no such path)", lambda w: None,
             lambda w: w.dataset().episode("val_seen", "9_0"), lambda w: _prompt(w, "9_0"),
             VAL_SEEN, "'9_0'", ("unknown instr_id", "no path_id 9 (it holds 2 paths, path_ids from 1 to 2, e.g. 1_0)")),
    BadInput("unknown instr_id (no such instruction)", lambda w: None,
             lambda w: w.dataset().episode("val_seen", "1_3"), lambda w: _prompt(w, "1_3"),
             VAL_SEEN, "'1_3'", ("unknown instr_id", "only 3 instructions")),
    BadInput("malformed instr_id", lambda w: None,
             lambda w: w.dataset().episode("val_seen", "first"), lambda w: _prompt(w, "first"),
             None, "'first'", ("not of the form PATHID_K",)),
    BadInput("results trajectory that jumps", _results([{"instr_id": "1_0", "trajectory": [["e", 0, 0], ["c", 0, 0]]}]),
             _read_results, _score, RESULTS, "[0].trajectory[1]", ("jump from e to non-adjacent c",)),
    BadInput("results trajectory not at the start", _results([
                 {"instr_id": "2_0", "trajectory": [["b", 0, 0], ["c", 0, 0]]},
                 {"instr_id": "1_0", "trajectory": [["a", 0, 0], ["c", 0, 0]]}]),
             _read_results, _score, RESULTS, "[1].trajectory[0]", ("starts at a but episode 1_0 starts at e",)),
    BadInput("results with an unknown instr_id", _results([{"instr_id": "7_0", "trajectory": [["e", 0, 0]]}]),
             _read_results, _score, RESULTS, "[0].instr_id", ("unknown instr_id '7_0'",)),
    BadInput("results with an instr_id of non-ASCII digits", _results([{"instr_id": "\u00b2_0", "trajectory": [["e", 0, 0]]}]),
             _read_results, _score, RESULTS, "[0].instr_id", ("not of the form PATHID_K",)),
    BadInput("results with an unknown viewpoint", _results([{"instr_id": "1_0", "trajectory": [["e", 0, 0], ["zz", 0, 0]]}]),
             _read_results, _score, RESULTS, "[0].trajectory[1]", ("'zz' is not in scan synth01",)),
    BadInput("results through an excluded viewpoint", _results([{"instr_id": "1_0", "trajectory": [["e", 0, 0], ["x", 0, 0]]}]),
             _read_results, _score, RESULTS, "[0].trajectory[1]", ("'x' is not in scan synth01", "it is excluded")),
    BadInput("results with a malformed entry", _results([{"instr_id": "1_0", "trajectory": [["e", 0]]}]),
             _read_results, _score, RESULTS, "[0].trajectory[0]", ("expected [viewpoint, heading, elevation]",)),
    BadInput("results entry without its trajectory", _results([{"instr_id": "1_0", "trajectry": [["e", 0, 0]]}]),
             _read_results, _score, RESULTS, "[0].trajectory", ("missing key",)),
    BadInput("results with an elevation of NaN", _results([{"instr_id": "1_0", "trajectory": [["e", 0, float("nan")]]}]),
             _read_results, _score, RESULTS, "[0].trajectory[0][2]", ("NaN is not a JSON number",)),
    BadInput("results with a duplicate", _results([{"instr_id": "1_0", "trajectory": [["e", 0, 0]]}] * 2),
             _read_results, _score, RESULTS, "[1].instr_id", ("duplicate instr_id '1_0' (also at [0])",)),
    BadInput("results file missing", lambda w: None, _read_results, _score, RESULTS, None, ("file not found",)),
    BadInput("results that are not a list", _results({"1_0": []}),  # type: ignore[arg-type]
             _read_results, _score, RESULTS, None, ("expected a list of results, got dict",)),
    BadInput("results that are an empty list", _results([]),
             _read_results, _score, RESULTS, None, ("holds no results (an empty list)",)),
]


def assert_names(message: str, case: BadInput, root: Path) -> None:
    """The message names the file (as a path under the world's parent), the key and the problem."""
    if case.file is not None:
        assert case.file in message, f"{case.name}: file {case.file!r} not named in {message!r}"
        assert str(root.parent) in message, f"{case.name}: no full path in {message!r}"
    if case.key is not None:
        assert case.key in message, f"{case.name}: key {case.key!r} not named in {message!r}"
    for fragment in case.problem:
        assert fragment in message, f"{case.name}: problem {fragment!r} not in {message!r}"
