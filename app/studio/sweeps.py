"""The Sweeps tab: apply caption rewrite rules to a whole stored run; flips and metric changes per slice.

`Sweeps` holds the callbacks (direct-callable in tests); `build_sweeps_tab` lays out the tab and
wires it. The work is core's and storage's, exactly as ``langnav sweep`` does it: `parse_rules`
on the typed lines (a malformed one is a `RuleError` naming it), `check_run_dataset` and
`run_rollouts` for the run, `sweep_run` with the studio's model (fresh re-rollouts with the same
policy unless turned off), `record_sweep` to store the result; earlier sweeps of a run come back
from `sweep_reports`. Nothing here computes a metric: the tables only format ``slices``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import gradio as gr

from app.run_inputs import redecision_record
from app.studio.errors import shown_as_gr_error, shown_as_warning
from app.studio.figures import sweep_figure
from app.studio.views import esc, note_html, shown_cells
from core.counterfactual import parse_rules, sweep_run
from core.errors import ConfigError, LangNavError, UnknownIdError
from core.policy.factory import BASELINES
from storage.blames import StoredSweep, check_run_dataset, record_sweep, run_rollouts, sweep_reports

SWEEP_COLUMNS = ("slice", "episodes", "decisions", "flips", "flip %", "episodes w/ flips",
                 "SR before %", "SR after %", "ΔSR pp", "SPL before %", "SPL after %", "ΔSPL pp", "ΔNE m")
SWEEP_WIDTHS = ("190px",) + ("80px",) * 12
EPISODE_COLUMNS = ("instr_id", "scan", "decisions", "flipped steps", "success before", "success after", "NE before", "NE after")
RULES_HELP = "one rule per line: OLD -> NEW (whole words, any case), drop-details, truncate; # starts a comment"


def _pct(value: float | None) -> float | str:
    return "" if value is None else round(100 * value, 1)


def _num(value: float | None, digits: int = 3) -> float | str:
    return "" if value is None else round(value, digits)


def slice_rows(slices: Mapping[str, Mapping[str, Any]]) -> list[list[Any]]:
    """One table row per slice of a sweep (``SweepReport.slices()``); after/change cells are
    empty for a sweep without re-rollouts. Plain values: the Dataframe shows them as text."""
    rows = []
    for label, s in slices.items():
        before, after, change = s["before"], s.get("after") or {}, s.get("change") or {}
        rows.append([label, s["episodes"], s["decisions"], s["flips"], _pct(s["flip_rate"]), s["episodes_with_flips"],
                     _pct(before.get("sr")), _pct(after.get("sr")), _pct(change.get("sr")),
                     _pct(before.get("spl")), _pct(after.get("spl")), _pct(change.get("spl")),
                     _num(change.get("ne"), 2)])
    return shown_cells(rows)


def episode_rows(episodes: Sequence[Mapping[str, Any]]) -> list[list[Any]]:
    """One row per swept episode (``EpisodeSweep.as_dict()``), episodes with flips first."""
    ordered = sorted(episodes, key=lambda e: not e["flips"])
    rows = []
    for e in ordered:
        before, after = e["metrics_before"], e.get("metrics_after")
        rows.append([e["instr_id"], e["scan"], e["decisions"], ", ".join(str(s) for s in e["flips"]),
                     "yes" if before["sr"] > 0 else "no", "" if after is None else ("yes" if after["sr"] > 0 else "no"),
                     round(before["ne"], 2), "" if after is None else round(after["ne"], 2)])
    return rows


@dataclass(frozen=True)
class SweepView:
    """What the Sweeps tab shows for one stored sweep."""

    sweep_id: int
    run_id: int
    rules: tuple[str, ...]
    slices: dict[str, Any]
    episodes: tuple[dict[str, Any], ...]
    note: str = ""
    config: dict[str, Any] = field(default_factory=dict)  # how it re-decided (`studio_sweep_config`); {}: not recorded

    @property
    def rerolled(self) -> bool:
        return bool(self.episodes) and all(e.get("metrics_after") is not None for e in self.episodes)

    def table(self) -> list[list[Any]]:
        return slice_rows(self.slices)

    def episode_table(self) -> list[list[Any]]:
        return episode_rows(self.episodes)

    def figure(self) -> Any:
        return sweep_figure(self.slices, f"Sweep {self.sweep_id} of run {self.run_id}")

    def summary_html(self) -> str:
        rules = "".join(f"<li><code>{esc(r)}</code></li>" for r in self.rules)
        overall = self.slices.get("all", {})
        flips = f"{overall.get('flips', 0)} of {overall.get('decisions', 0)} decisions flipped"
        mode = "re-rolled out under the rules" if self.rerolled else "decisions only (no re-rollout)"
        return (f"<p><b>sweep {self.sweep_id}</b> of run {self.run_id} · {len(self.episodes)} episode(s) · "
                f"{esc(flips)} · {esc(mode)}</p>{decided_by_html(self.config)}<ul>{rules}</ul>{note_html(self.note)}")


def decided_by_html(config: dict[str, Any]) -> str:
    """``<p class='sweep-decided-by'>re-decided by <code>MODEL</code> + adapter <code>A</code> in
    bfloat16</p>`` from a stored sweep's config (paths escaped); "" for a sweep stored before
    sweeps kept it."""
    if not config.get("model"):
        return ""
    adapter = f" + adapter <code>{esc(config['adapter'])}</code>" if config.get("adapter") else ""
    precision = f" in {esc(config['dtype'])}" if config.get("dtype") else ""
    return f"<p class='sweep-decided-by'>re-decided by <code>{esc(config['model'])}</code>{adapter}{precision}</p>"


def _view(stored: StoredSweep, note: str = "") -> SweepView:
    return SweepView(stored.id, stored.run_id, tuple(stored.rules), dict(stored.slices), tuple(stored.episodes), note,
                     dict(stored.config))


def sweep_label(stored: StoredSweep) -> str:
    """Dropdown label of a stored sweep: id, time, rules, episodes[, a precision other than float32]."""
    when = stored.created_at.strftime("%Y-%m-%d %H:%M")
    dtype = stored.config.get("dtype")
    precision = f" · {dtype}" if dtype and dtype != "float32" else ""
    return f"sweep {stored.id} · {when} · {'; '.join(stored.rules)} · {len(stored.episodes)} episode(s){precision}"


def studio_sweep_config(decider: Any, limit: int | None, max_steps: int, rerollout: bool) -> dict[str, Any]:
    """How a studio sweep re-decided, as `storage.blames.record_sweep` keeps it (what ``langnav
    sweep`` stores: `app.run_inputs.redecision_record` and ``rerollout``): the studio's model,
    adapter and precision, the episode limit, the run's step cap, and ``source``."""
    return {**redecision_record(getattr(decider, "model_dir", None), getattr(decider, "adapter_dir", None),
                                getattr(decider, "dtype", None), limit, max_steps), "rerollout": rerollout, "source": "studio"}


def parse_limit(value: float | int | str | None) -> int | None:
    """The episode limit typed in the UI: 0 (or empty) = every episode; else a positive whole number."""
    if value in (None, "", 0):
        return None
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError("episode limit", value, "a positive whole number of episodes (0 = all)") from None
    if number < 1 or number != int(number):
        raise ConfigError("episode limit", value, "a positive whole number of episodes (0 = all)")
    return int(number)


@dataclass
class SweepControl:
    """One browser session's switch over its running sweep: the stop button, or the session
    ending (its tab closed or reloaded), sets ``stop_requested``; the sweep checks it after every
    episode (`checked_progress`)."""

    stop_requested: bool = False


class RunningSweeps:
    """The switches of the sweeps running now, one per Gradio session (its ``session_hash``).

    One per studio app (not module state). `start` gives a session a fresh switch for the sweep
    it starts; `stop` flips it, from the stop button or from the app's ``unload`` event, so a
    sweep whose browser tab was closed ends after its current episode instead of holding the
    model queue to the end; `finish` forgets it. Thread-safe: Gradio runs handlers in threads."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._controls: dict[str, SweepControl] = {}

    def start(self, session: str) -> SweepControl:
        """A fresh switch for the sweep ``session`` starts now (replacing an older one)."""
        with self._lock:
            control = self._controls[session] = SweepControl()
        return control

    def stop(self, session: str) -> bool:
        """Ask ``session``'s running sweep to stop; False when it has none running."""
        with self._lock:
            control = self._controls.get(session)
        if control is None:
            return False
        control.stop_requested = True
        return True

    def finish(self, session: str, control: SweepControl) -> None:
        """Forget ``control`` once its sweep ended (kept if the session started a newer one)."""
        with self._lock:
            if self._controls.get(session) is control:
                del self._controls[session]

    def running(self) -> int:
        """How many sweeps are running now."""
        with self._lock:
            return len(self._controls)


def session_of(request: gr.Request | None) -> str:
    """The Gradio session a request belongs to ("" for a direct call without one)."""
    return str(getattr(request, "session_hash", None) or "")


class SweepStopped(LangNavError):
    """A sweep stopped on request before it finished (nothing was stored)."""


def checked_progress(control: SweepControl, report: Callable[[int, int], None] | None = None) -> Callable[[int, int], None]:
    """An ``on_done(done, total)`` that reports progress and raises `SweepStopped` once the
    session asked to stop: the sweep ends after the episode in hand and stores nothing."""
    def on_done(done: int, total: int) -> None:
        if control.stop_requested:
            raise SweepStopped(f"sweep stopped after {done} of {total} episode(s); nothing was stored")
        if report is not None:
            report(done, total)
    return on_done


class Sweeps:
    """Callbacks of the Sweeps tab over a `Studio`'s database, dataset and policy."""

    def __init__(self, studio: Any):
        self.studio = studio
        self.db = studio.db
        self.dataset = studio.dataset

    def stored(self, run_id: int | None) -> list[tuple[str, int]]:
        """Dropdown choices (label, sweep id) of the run's stored sweeps, newest first."""
        if run_id is None:
            return []
        return [(sweep_label(s), s.id) for s in sweep_reports(self.db, int(run_id))]

    def reopen(self, sweep_id: int | None) -> SweepView:
        """A stored sweep, as it was stored (`UnknownIdError` for an unknown id)."""
        if sweep_id in (None, ""):
            raise UnknownIdError("choose a stored sweep to reopen")
        for stored in sweep_reports(self.db):
            if stored.id == int(sweep_id):  # type: ignore[arg-type]
                return _view(stored)
        raise UnknownIdError(f"unknown sweep {sweep_id} in this database")

    def run(self, run_id: int | None, rules_text: str | None, rerollout: bool, limit: Any,
            on_done: Callable[[int, int], None] | None = None) -> SweepView:
        """Sweep the typed rules over the run (first ``limit`` episodes), store it, show it.

        Checked before any model work: a run is chosen, every rule parses, the limit, the run was
        made on the studio's dataset and by a model (not a baseline), the studio has a scoring LM.
        ``on_done(done, total)`` is called after each episode (progress)."""
        if run_id is None:
            raise UnknownIdError("choose a run first")
        rules = parse_rules((rules_text or "").splitlines())
        if not rules:
            raise ConfigError("rules", (rules_text or "").strip(), f"at least one rule; {RULES_HELP}")
        count = parse_limit(limit)
        source = check_run_dataset(self.db, int(run_id), self.dataset)
        if source.model_path in BASELINES:
            raise LangNavError(f"run {run_id} was made by the {source.model_path!r} baseline, not a model: "
                               "sweep a run of a language model")
        decider = self.studio.decider(int(run_id))  # the studio's one "can this policy score?" check
        rollouts = run_rollouts(self.db, int(run_id), dataset=self.dataset)[:count]
        if not rollouts:
            raise LangNavError(f"run {run_id} has no stored episodes to sweep")
        done = [0]

        def step(_: str) -> None:
            done[0] += 1
            if on_done:
                on_done(done[0], len(rollouts))

        report = sweep_run(self.dataset, source.split, rollouts, decider, rules,
                           decider if rerollout else None, source.captions(self.dataset),
                           options=source.options(), on_done=step, max_steps=source.max_steps())
        data = report.as_dict()
        config = studio_sweep_config(decider, count, source.max_steps(), bool(rerollout))
        sweep_id = record_sweep(self.db, int(run_id), data["rules"], data["slices"], data["episodes"], config)
        return SweepView(sweep_id, int(run_id), tuple(data["rules"]), data["slices"], tuple(data["episodes"]),
                         self.studio.model_note(int(run_id), "this sweep", f"langnav sweep --run {run_id}"), config)


def build_sweeps_tab(studio: Any, model_queue: str) -> dict[str, Any]:
    """Lay out and wire the Sweeps tab, open on the run Browse opens on (`Studio.default_run`: the
    launch run while the database has it, not a newer loop arm); returns its components plus
    ``refresh_on(demo)`` (the run list and stored sweeps re-read on page load; a page's running sweep stopped when the page
    goes) and ``running`` (its `RunningSweeps`). The sweep runs on ``model_queue``, the
    concurrency id every handler that runs the policy shares."""
    sweeps = Sweeps(studio)
    runs = studio.runs()
    c = _layout(sweeps, runs, studio.default_run(runs))
    handlers = _SweepHandlers(studio, sweeps, c)
    handlers.wire(model_queue)
    c["refresh_on"] = handlers.wire_page_events
    c["running"] = handlers.running
    c["sweeps"] = sweeps
    return c


def _layout(sweeps: Sweeps, runs: list[tuple[str, int]], run_id: int | None) -> dict[str, Any]:
    """The tab's components (no wiring), showing ``run_id`` of ``runs``."""
    c: dict[str, Any] = {}
    with gr.Row():
        c["run"] = gr.Dropdown(runs, value=run_id, label="run", scale=3, elem_id="sweep-run")
        c["rerollout"] = gr.Checkbox(label="re-roll every episode out under the rules (SR/SPL after)", value=True,
                                     scale=2, elem_id="sweep-rerollout")
        c["limit"] = gr.Number(label="episode limit (0 = all)", value=0, precision=0, minimum=0, scale=1,
                               elem_id="sweep-limit")
    c["rules"] = gr.Textbox(label=f"rules ({RULES_HELP})", lines=4, placeholder="hallway -> staircase\ndrop-details",
                            elem_id="sweep-rules")
    with gr.Row():
        c["start"] = gr.Button("run sweep", variant="primary", elem_id="run-sweep", scale=4)
        c["stop"] = gr.Button("stop", elem_id="stop-sweep", scale=1)
    with gr.Row():
        c["stored"] = gr.Dropdown(sweeps.stored(run_id), label="stored sweeps of this run",
                                  scale=4, elem_id="stored-sweeps")
        c["reopen"] = gr.Button("reopen", scale=1, elem_id="reopen-sweep")
    c["summary"] = gr.HTML(elem_id="sweep-summary")
    c["table"] = gr.Dataframe(headers=list(SWEEP_COLUMNS), interactive=False, wrap=True, column_widths=list(SWEEP_WIDTHS),
                              label="flips and metric changes per slice", elem_id="sweep-slices")
    c["chart"] = gr.Plot(label="SR change per slice", elem_id="sweep-chart")
    with gr.Accordion("episodes of the sweep", open=False):
        c["episodes"] = gr.Dataframe(headers=list(EPISODE_COLUMNS), interactive=False, wrap=True, max_height=400,
                                     label="episodes (those with flipped decisions first)", elem_id="sweep-episodes")
    return c


class _SweepHandlers:
    """The tab's event handlers over one app's `Sweeps` and `RunningSweeps` (no per-session state:
    a session's running sweep is found by its session hash)."""

    def __init__(self, studio: Any, sweeps: Sweeps, c: dict[str, Any]):
        self.studio, self.sweeps, self.c = studio, sweeps, c
        self.running = RunningSweeps()
        self.shown = [c["summary"], c["table"], c["chart"], c["episodes"]]

    def wire(self, model_queue: str) -> None:
        c = self.c
        c["start"].click(self.do_sweep, [c["run"], c["rules"], c["rerollout"], c["limit"]], self.shown + [c["stored"]],
                         concurrency_id=model_queue, concurrency_limit=1, api_name="sweep")
        c["stop"].click(self.do_stop, None, None, api_name="stop_sweep")
        c["reopen"].click(self.do_reopen, [c["stored"]], self.shown, api_name="reopen_sweep")
        c["run"].change(self.do_choose_run, [c["run"]], [c["stored"]], api_visibility="private")

    def wire_page_events(self, demo: gr.Blocks) -> None:
        """Page load re-reads the runs and stored sweeps; the page going stops its sweep."""
        demo.load(self.do_refresh, [self.c["run"]], [self.c["run"], self.c["stored"]], api_visibility="private")
        demo.unload(self.stop_when_session_ends)

    @staticmethod
    def show(view: SweepView) -> list[Any]:
        return [view.summary_html(), view.table(), view.figure(), view.episode_table()]

    @shown_as_warning  # a bad rule or a stopped sweep: a toast, the tables stay as they were
    def do_sweep(self, run_id, rules, rerollout, limit, request: gr.Request, progress=gr.Progress()):
        session = session_of(request)
        control = self.running.start(session)
        try:
            progress(0, desc="sweeping")
            view = self.sweeps.run(run_id, rules, bool(rerollout), limit, on_done=checked_progress(
                control, lambda done, total: progress((done, total), desc="episodes swept")))
        finally:
            self.running.finish(session, control)
        return self.show(view) + [gr.update(choices=self.sweeps.stored(run_id), value=view.sweep_id)]

    def do_stop(self, request: gr.Request):
        if self.running.stop(session_of(request)):  # the running sweep sees it after its current episode
            gr.Info("stopping the sweep after the current episode")
        else:
            gr.Info("no sweep of this page is running")

    def stop_when_session_ends(self, request: gr.Request):
        self.running.stop(session_of(request))  # the tab was closed or reloaded: nobody waits for the result

    @shown_as_gr_error
    def do_reopen(self, sweep_id):
        return self.show(self.sweeps.reopen(sweep_id))

    @shown_as_gr_error
    def do_choose_run(self, run_id):
        return gr.update(choices=self.sweeps.stored(run_id), value=None)

    @shown_as_gr_error
    def do_refresh(self, run_id):
        runs_now = self.studio.runs()
        if run_id not in [value for _, value in runs_now]:
            run_id = self.studio.default_run(runs_now)
        return gr.update(choices=runs_now, value=run_id), gr.update(choices=self.sweeps.stored(run_id), value=None)
