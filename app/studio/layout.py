"""`build_app(config)`: the studio's Gradio Blocks (Browse, Replay, Corrections, Sweeps) and its wiring.

Nothing here holds state across sessions: `build_app` creates one `Studio` (callbacks over the
config's dataset, database and policy) and the components; each browser session gets its own
``gr.State(Session())``; saved slices live in the browser (``gr.BrowserState``). Every event
handler is wrapped with `shown_as_gr_error`; handlers that run the model share one
``concurrency_id`` so decisions queue instead of running in parallel on the CPU.
"""

from __future__ import annotations

import importlib
import threading
from typing import Any

import gradio as gr

from app.studio.callbacks import Studio
from app.studio.compare import build_compare_tab
from app.studio.config import StudioConfig
from app.studio.curation import build_curation_tab
from app.studio.errors import shown_as_gr_error, warn
from app.studio.replay_panel import MODEL, NEWER_POLL_S, ReplayScreen, author_of, wire_edits
from app.studio.session import SCOPE_LABELS, Session
from app.studio.sweeps import build_sweeps_tab
from app.studio.tables import BROWSE_COLUMNS, BROWSE_WIDTHS, HISTORY_COLUMNS, HISTORY_WIDTHS, SORT_CHOICES
from app.studio.views import esc
from core.errors import ConfigError, LangNavError
from core.eval.browse import OUTCOMES, RowFilter

#: keeps the address bar on the open episode (?run=…&episode=…&step=…) so it can be shared or reloaded
_URL_SYNC = """(link) => { const m = /[?]run=[^&`)]*&episode=[^&`)]*&step=[0-9]+/.exec(link || "");
  if (m) { window.history.replaceState(null, "", window.location.pathname + m[0]); } }"""
#: after an episode opens, the keyboard focus goes to its heading on Replay (not back to the page top);
#: retried for a second while the page re-renders, as long as nothing else took the focus
_FOCUS_EPISODE = """() => { let tries = 0; const focus = () => {
  const heading = document.querySelector('#instruction .ln-instruction');
  const free = !document.activeElement || document.activeElement === document.body;
  if (heading && (free || document.activeElement === heading)) { heading.focus(); }
  if (++tries < 10) { setTimeout(focus, 100); } }; focus(); }"""
NO_EPISODE_HINT = "*No episode is open: click a row of the episodes table on **Browse**, or open one there by its instr_id.*"
SLICE_COLUMNS = ("slice", "filter", "episodes", "SR %", "SR 95 % CI", "SPL %", "NE (m)")


def _warm_statistics() -> None:
    """Import scipy.stats (about a second) in the background while the studio starts, so the
    first page's slice interval (and the first run comparison) does not wait for it."""
    threading.Thread(target=importlib.import_module, args=("scipy.stats",), name="import-scipy-stats", daemon=True).start()


def build_app(config: StudioConfig) -> gr.Blocks:
    """The studio for one dataset, database and policy (see `StudioConfig`)."""
    _warm_statistics()
    studio = Studio(config)
    with gr.Blocks(title=config.title) as demo:
        session = gr.State(Session())
        # saved slices live in each browser; the secret is per database, so they survive restarts
        slices = gr.BrowserState([], storage_key="langnav-slices", secret=f"langnav-{config.database.instance_id}")
        gr.HTML(f"<h1>{esc(config.title)}</h1>"
                f"<p>dataset <code>{esc(config.dataset.root)}</code></p>")
        with gr.Tabs() as tabs:
            with gr.Tab("Browse", id="browse"):
                browse = _browse_tab(studio)
            with gr.Tab("Replay", id="replay"):
                replay = _replay_tab(studio.ledger is not None)
            with gr.Tab("Corrections", id="corrections") as corrections_tab:
                curation = build_curation_tab(studio, author_of)
            curation["refresh_on_select"](corrections_tab)
            with gr.Tab("Sweeps", id="sweeps"):
                sweeps = build_sweeps_tab(studio, MODEL)
            with gr.Tab("Compare", id="compare"):
                compare = build_compare_tab(studio)
        _wire(demo, studio, config, session, slices, tabs, browse, replay, curation)
        sweeps["refresh_on"](demo)
        compare["refresh_on"](demo)
    return demo


def _browse_tab(studio: Studio) -> dict[str, Any]:
    runs = studio.runs()
    c: dict[str, Any] = {}
    with gr.Row():
        c["run"] = gr.Dropdown(runs, value=studio.default_run(runs), label="run", scale=3, elem_id="run-choice")
        c["outcome"] = gr.Radio(list(OUTCOMES), value="all", label="outcome", scale=2, elem_id="outcome")
        c["scan"] = gr.Dropdown([""], value="", label="scan", scale=2, allow_custom_value=True)
    with gr.Row():
        c["text"] = gr.Textbox(label="text contains (instruction, id, offered caption)", scale=3, elem_id="search")
        c["edited"] = gr.Checkbox(label="has edits only", value=False, scale=1)
        c["sort"] = gr.Dropdown(list(SORT_CHOICES), value="instr_id", label="sort by", scale=1, elem_id="sort-by")
        c["descending"] = gr.Checkbox(label="descending", value=False, scale=1, elem_id="descending")
    with gr.Row():
        c["open_id"] = gr.Textbox(label="open an episode by instr_id", placeholder="e.g. 1_0 (PATHID_K)", scale=3, elem_id="open-id")
        c["open"] = gr.Button("open", scale=1, elem_id="open-episode")
    c["summary"] = gr.HTML(elem_id="slice-summary")
    c["table"] = gr.Dataframe(headers=list(BROWSE_COLUMNS), interactive=False, wrap=False, max_height=560,
                              column_widths=list(BROWSE_WIDTHS), label="episodes (click a row to open it)", elem_id="episodes")
    with gr.Accordion("saved slices", open=False):
        with gr.Row():
            c["slice_name"] = gr.Textbox(label="slice name", scale=3, elem_id="slice-name")
            c["save_slice"] = gr.Button("save current filter as a slice", scale=1, elem_id="save-slice")
        c["slices"] = gr.Dataframe(headers=list(SLICE_COLUMNS), interactive=False, label="slices on this run", elem_id="slices")
    return c


def _replay_tab(has_ledger: bool) -> dict[str, Any]:
    c: dict[str, Any] = {}
    c["link"] = gr.Markdown(NO_EPISODE_HINT, elem_id="deep-link")
    c["instruction"] = gr.HTML(elem_id="instruction")
    # generated worlds only: the ledger knows which captions are wrong (off by default, to review blind)
    with gr.Row(visible=has_ledger):
        c["ledger"] = gr.Checkbox(label="show the world's ledger: which captions are truly corrupted, and their true text",
                                  value=False, scale=3, elem_id="show-ledger")
        c["restore"] = gr.Button("restore this step's true captions (probes)", scale=1, elem_id="restore-true")
    with gr.Row():
        c["prev"] = gr.Button("◀ previous", scale=0, min_width=110, elem_id="prev-step")
        c["slider"] = gr.Slider(1, 2, value=1, step=1, label="step", scale=6, elem_id="step-slider")
        c["next"] = gr.Button("next ▶", scale=0, min_width=90, elem_id="next-step")
        c["play"] = gr.Button("play", scale=0, min_width=80, elem_id="play")
    c["timer"] = gr.Timer(1.5, active=False)
    c["cards"] = gr.HTML(elem_id="cards")
    with gr.Row():
        with gr.Column(scale=1):
            c["probabilities"] = gr.Plot(label="scored probabilities", elem_id="probabilities")
            c["greedy"] = gr.HTML(elem_id="greedy")
        with gr.Column(scale=1):
            c["map"] = gr.Plot(label="top-down map", elem_id="map")
    with gr.Group():
        gr.Markdown("## Edit a caption and re-run")
        with gr.Row():
            c["candidate"] = gr.Dropdown([], label="candidate", scale=3, elem_id="edit-candidate")
            c["scope"] = gr.Radio([(label, key) for key, label in SCOPE_LABELS.items()], value="probe",
                                  label="scope", scale=2, elem_id="edit-scope")
        c["new_text"] = gr.Textbox(label="new caption", elem_id="new-caption")
        with gr.Row():
            c["apply"] = gr.Button("apply edit", variant="secondary", elem_id="apply-edit")
            c["rerun"] = gr.Button("re-run decision", variant="primary", elem_id="rerun-decision")
            c["rerollout"] = gr.Button("re-run from here", elem_id="rerun-from-here")
            c["undo"] = gr.Button("undo", elem_id="undo")
            c["explain"] = gr.Button("explain (caption occlusion)", elem_id="explain")
            c["attribute"] = gr.Button("token attributions", elem_id="attribute")
        c["pending"] = gr.HTML(elem_id="pending")
        c["newer"] = gr.HTML(elem_id="newer-edits")  # a teammate's edits this page does not show (polled)
        c["poll"] = gr.Timer(NEWER_POLL_S, active=False)  # started by an open episode
        c["poll_mark"] = gr.State(None)  # the log's key of the episode's scan when the poll last found nothing newer
    c["attributions"] = gr.HighlightedText(label="attributions of the choice per word (integrated gradients; a word's "
                                           "sub-word tokens summed, a token spanning words scores them together; red supports "
                                           "it, purple speaks against it; the deeper, the stronger; in words below)",
                                           combine_adjacent=False, show_legend=False, elem_id="attributions", visible=False)
    c["attribution_summary"] = gr.HTML(elem_id="attribution-summary")  # the same attributions in words
    with gr.Row():
        with gr.Column(scale=1):
            c["badge"] = gr.HTML(elem_id="badge")
            c["comparison"] = gr.Plot(label="before / after", elem_id="comparison")
        with gr.Column(scale=1):
            c["rerollout_metrics"] = gr.HTML(elem_id="rerollout-metrics")
    with gr.Accordion("blame: which caption caused this failure?", open=False):
        with gr.Row():
            c["blame"] = gr.Button("blame this failure", elem_id="blame")
            c["apply_fix"] = gr.Button("go to the step and apply the best fix", elem_id="apply-fix")
        c["blame_html"] = gr.HTML(elem_id="blame-summary")
    c["blame_state"] = gr.State(None)
    c["history"] = gr.Dataframe(headers=list(HISTORY_COLUMNS), interactive=False, wrap=True, column_widths=list(HISTORY_WIDTHS),
                                label="edit history of this episode", elem_id="history")
    return c


def _wire(demo: gr.Blocks, studio: Studio, config: StudioConfig, session: gr.State, slices: gr.BrowserState,
          tabs: gr.Tabs, b: dict[str, Any], r: dict[str, Any], curation: dict[str, Any]) -> None:
    screen = ReplayScreen(studio, r)
    _wire_browse(demo, studio, session, slices, tabs, b, screen)
    _wire_navigation(studio, session, r, screen)
    wire_edits(studio, config, session, r, screen)
    curation["refresh_on"](demo)


def _wire_browse(demo: gr.Blocks, studio: Studio, session: gr.State, slices: gr.BrowserState, tabs: gr.Tabs,
                 b: dict[str, Any], screen: ReplayScreen) -> None:
    """Filters, the episodes table, saved slices, opening an episode (row click, id, deep link)."""
    _wire_browse_filters(studio, slices, b)
    _wire_open_episode(studio, session, tabs, b, screen)
    _wire_page_load(demo, studio, session, slices, tabs, b, screen)


def _wire_browse_filters(studio: Studio, slices: gr.BrowserState, b: dict[str, Any]) -> None:
    """Any filter change re-lists the episodes table; "save slice" keeps the filter in the browser."""
    filters = [b["run"], b["outcome"], b["text"], b["scan"], b["edited"], b["sort"], b["descending"]]

    @shown_as_gr_error
    def do_browse(run_id, outcome, text, scan, edited, sort, descending):
        table, summary, scans = studio.browse(run_id, outcome, text, scan, edited, sort, descending)
        return table, summary, gr.update(choices=[""] + scans)

    for component in (b["run"], b["outcome"], b["scan"], b["edited"], b["sort"], b["descending"]):
        component.change(do_browse, filters, [b["table"], b["summary"], b["scan"]], api_visibility="private")
    b["text"].submit(do_browse, filters, [b["table"], b["summary"], b["scan"]], api_name="browse")

    @shown_as_gr_error
    def do_save_slice(saved, name, run_id, outcome, text, scan, edited):
        name = (name or "").strip()
        if not name:
            raise gr.Error("name the slice first", print_exception=False)
        entry = {"name": name, "filter": RowFilter(outcome or "all", text or "", scan or "", bool(edited)).as_dict()}
        saved = [s for s in (saved or []) if not isinstance(s, dict) or s.get("name") != name] + [entry]
        return saved, studio.slice_table(run_id, saved)

    b["save_slice"].click(do_save_slice, [slices, b["slice_name"], b["run"], b["outcome"], b["text"], b["scan"], b["edited"]],
                          [slices, b["slices"]])


def _wire_open_episode(studio: Studio, session: gr.State, tabs: gr.Tabs, b: dict[str, Any],
                       screen: ReplayScreen) -> None:
    """A table row click or a typed id opens the episode at step 1 on the Replay tab."""
    render, screen_outputs = screen.render, screen.outputs

    @shown_as_gr_error
    def do_open_row(state: Session, run_id, evt: gr.SelectData):
        instr_id = evt.row_value[0] if evt.row_value else None
        state = studio.open(state, run_id, instr_id, 1)
        return [state, gr.Tabs(selected="replay")] + render(state)

    b["table"].select(do_open_row, [session, b["run"]], [session, tabs] + screen_outputs).then(None, js=_FOCUS_EPISODE)

    @shown_as_gr_error
    def do_open_id(state: Session, run_id, instr_id):
        state = studio.open(state, run_id, (instr_id or "").strip(), 1)
        return [state, gr.Tabs(selected="replay")] + render(state)

    b["open"].click(do_open_id, [session, b["run"], b["open_id"]], [session, tabs] + screen_outputs,
                    api_name="open_episode").then(None, js=_FOCUS_EPISODE)
    b["open_id"].submit(do_open_id, [session, b["run"], b["open_id"]], [session, tabs] + screen_outputs,
                        api_visibility="private")


def _wire_page_load(demo: gr.Blocks, studio: Studio, session: gr.State, slices: gr.BrowserState, tabs: gr.Tabs,
                    b: dict[str, Any], screen: ReplayScreen) -> None:
    """Every page load lists the default (or linked) run's episodes and follows a deep link."""
    render, screen_outputs = screen.render, screen.outputs

    @shown_as_gr_error
    def do_load(state: Session, saved, request: gr.Request):
        """The page as its link asks (``?run=…&episode=…&step=…``); a link the studio cannot
        follow (unknown run or episode, a step past the end, another dataset's run) is a warning,
        and Browse still lists the default run's episodes (the launch run, else the newest)."""
        params = dict(request.query_params) if request is not None else {}
        runs = studio.runs()
        run_id, episode = _linked_run(studio, params, studio.default_run(runs))
        rows = studio.episode_rows(run_id)  # read once for the table and the saved slices
        table, summary, scans = studio.browse(run_id, "all", "", "", False, "instr_id", False, rows=rows)
        first = [table, summary, gr.update(choices=[""] + scans), studio.slice_table(run_id, saved or [], rows=rows)]
        run_choice = gr.update(choices=runs, value=run_id)
        if episode:
            try:
                state = studio.open(state, run_id, episode, _linked_step(params))
                return [state, gr.Tabs(selected="replay"), run_choice] + first + render(state)
            except LangNavError as exc:
                warn(f"the link's episode cannot be opened: {exc}")
        return [state, gr.update(), run_choice] + first + render(state)

    demo.load(do_load, [session, slices],
              [session, tabs, b["run"], b["table"], b["summary"], b["scan"], b["slices"]] + screen_outputs)


def _wire_navigation(studio: Studio, session: gr.State, r: dict[str, Any], screen: ReplayScreen) -> None:
    """Step scrubber: ◀ ▶, slider, play (a timer), and the address bar following the open step."""
    render, screen_outputs = screen.render, screen.outputs
    r["link"].change(None, [r["link"]], None, js=_URL_SYNC)

    @shown_as_gr_error
    def do_goto(state: Session, step):
        state = studio.goto(state, int(step))
        return [state] + render(state)

    @shown_as_gr_error
    def do_slide(state: Session, step):
        """The bar let go (or its box left) at a step: opened, unless it is the open one (then
        nothing is sent back, so a reply cannot move the bar back under a key pressed meanwhile)."""
        if state.instr_id is not None and step is not None and int(step) == state.step:
            return [gr.skip()] * (1 + len(screen_outputs))
        return do_goto(state, step)

    @shown_as_gr_error
    def do_step(state: Session, delta: int):
        state.require_episode()
        return do_goto(state, state.step + delta)

    r["prev"].click(lambda s: do_step(s, -1), [session], [session] + screen_outputs, api_name="previous_step")
    r["next"].click(lambda s: do_step(s, +1), [session], [session] + screen_outputs, api_name="next_step")
    r["slider"].release(do_slide, [session, r["slider"]], [session] + screen_outputs, api_name="goto_step",
                         trigger_mode="always_last")  # a step chosen while one opens is opened next, not dropped

    @shown_as_gr_error
    def do_play(state: Session):
        state.require_episode()
        return gr.Timer(active=True)

    @shown_as_gr_error
    def do_tick(state: Session):
        if state.instr_id is None:
            return [state, gr.Timer(active=False)] + render(state)
        steps = studio.step_count(state)
        if state.step >= steps:
            return [state, gr.Timer(active=False)] + [gr.update()] * len(screen_outputs)
        state = studio.goto(state, state.step + 1)
        return [state, gr.Timer(active=state.step < steps)] + render(state)

    r["play"].click(do_play, [session], [r["timer"]])
    r["timer"].tick(do_tick, [session], [session, r["timer"]] + screen_outputs)


def _linked_run(studio: Studio, params: dict[str, str], fallback: int | None) -> tuple[int | None, str | None]:
    """(run, episode) a page link asks for: the link's run if the studio can open it, else (with
    a warning saying why) the ``fallback`` run (the studio's default) and no episode."""
    if not params.get("run"):
        return fallback, params.get("episode") or None
    try:
        return studio.check_run(_int(params["run"], "run", None)), params.get("episode") or None
    except LangNavError as exc:
        warn(f"the link's run cannot be opened: {exc}; showing run {fallback} instead" if fallback is not None
             else f"the link's run cannot be opened: {exc}")
        return fallback, None


def _linked_step(params: dict[str, str]) -> int:
    """The link's ``step``; a malformed one is a warning and step 1 (the episode still opens)."""
    try:
        return _int(params.get("step"), "step") or 1
    except ConfigError as exc:
        warn(f"the link's step cannot be used: {exc}; showing step 1")
        return 1


def _int(value: str | None, name: str, default: int | None = 1) -> int | None:
    """A number from the URL's query (``?run=…&step=…``); `ConfigError` names a bad one."""
    if value in (None, ""):
        return default
    try:
        return int(value)  # type: ignore[arg-type]
    except ValueError:
        raise ConfigError(name, value, "a whole number (from the link ?run=…&episode=…&step=…)") from None


__all__ = ["build_app"]
