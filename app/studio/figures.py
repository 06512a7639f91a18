"""Plotly figures of the studio: probability bars, before/after bars, the top-down map.

Pure presentation: each function takes plain values (labels, probabilities, a `TopDownMap`,
paths) and returns a ``plotly.graph_objects.Figure``. Every text that came from data (captions,
viewpoint ids) is HTML-escaped first (`plot_text`), because Plotly interprets a few tags in labels.
"""

from __future__ import annotations

from typing import Collection, Mapping, Sequence

import plotly.graph_objects as go

from app.studio.views import MASKED_TEXT, esc
from core.world.topdown import TopDownMap

CHOSEN = "#d62728"
TEACHER = "#2ca02c"
OTHER = "#9aa5b1"
PATH_STYLES = {
    "reference": dict(color=TEACHER, width=5, dash="solid"),
    "predicted": dict(color=CHOSEN, width=3, dash="solid"),
    "re-rollout": dict(color="#ff7f0e", width=3, dash="dash"),
}
_LABEL_CHARS = 48


def plot_text(text: object) -> str:
    """Untrusted text for a Plotly label, title or hover: `esc` (markup escaped, bidi controls
    revealed), with ``"`` as ``&#34;``: Plotly decodes numeric entities and only a few named ones
    (``&lt;``, ``&gt;``, ``&amp;``…), so ``&quot;`` would show as those six characters."""
    return esc(text).replace("&quot;", "&#34;")


def short_label(text: str, limit: int = _LABEL_CHARS) -> str:
    """An escaped label, cut to ``limit`` characters with an ellipsis."""
    cut = text if len(text) <= limit else text[: limit - 1] + "…"
    return plot_text(cut)


def _layout(fig: go.Figure, title: str, height: int) -> go.Figure:
    """Title, size and a light style (set directly: a named template costs ~60 ms per figure)."""
    fig.update_layout(title=dict(text=plot_text(title), x=0.01), height=height, template="none",
                      margin=dict(l=10, r=10, t=40, b=10), plot_bgcolor="white", paper_bgcolor="white",
                      font=dict(family="sans-serif", size=12, color="#24292f"))
    fig.update_xaxes(gridcolor="#eaeef2", linecolor="#d0d7de", automargin=True)
    fig.update_yaxes(gridcolor="#eaeef2", linecolor="#d0d7de", automargin=True)
    return fig


#: what marks an option with a pending edit on the chart of the recorded decision: its bar and
#: label are the caption the run read, not the edited one the card shows
RECORDED_MARK = " (as recorded; edited since)"
#: what marks an option the edit changed on the before/after chart: "before" was its old caption's
EDITED_MARK = " (edited)"


def option_labels(captions: Sequence[str], marked: Collection[int] = (), mark: str = "") -> list[str]:
    """Bar labels ``#i caption`` for candidates in order, then ``Stop`` (unique and escaped);
    candidates in ``marked`` get ``mark`` after the (cut) caption."""
    return [f"#{i} {short_label(c)}{mark if i in marked else ''}" for i, c in enumerate(captions)] + ["Stop"]


def probability_figure(captions: Sequence[str], probabilities: Sequence[float], chosen: int | None,
                       teacher: int | None, title: str = "Scored probabilities", edited: Collection[int] = (),
                       masked: Collection[int] = ()) -> go.Figure:
    """Horizontal bars, one per candidate then Stop; the model's choice red, the teacher's green.

    ``chosen``/``teacher`` are candidate indices, or None for Stop. ``edited``: candidates whose
    caption has a pending edit (their labels say the bar is the recorded caption's, `RECORDED_MARK`).
    ``masked``: options (positions, Stop last) whose answer needs a token the model masks: their
    bar reads `MASKED_TEXT`, not 0.000.
    """
    labels = option_labels(captions, edited, RECORDED_MARK)
    stop = len(captions)
    colours = []
    for i in range(len(labels)):
        if i == (stop if chosen is None else chosen):
            colours.append(CHOSEN)
        elif i == (stop if teacher is None else teacher):
            colours.append(TEACHER)
        else:
            colours.append(OTHER)
    fig = go.Figure(go.Bar(x=list(probabilities), y=labels, orientation="h", marker_color=colours,
                           text=[MASKED_TEXT if i in masked else f"{p:.3f}" for i, p in enumerate(probabilities)],
                           textposition="auto",
                           hovertemplate="%{y}: %{x:.4f}<extra></extra>"))
    fig.update_yaxes(autorange="reversed")
    fig.update_xaxes(range=[0, 1], title="probability")
    return _layout(fig, title, 80 + 34 * len(labels))


def comparison_figure(captions: Sequence[str], before: Sequence[float], after: Sequence[float],
                      title: str = "Before / after the edit", edited: Collection[int] = (),
                      masked: tuple[Collection[int], Collection[int]] = ((), ())) -> go.Figure:
    """Grouped bars of the probabilities before and after an edit (labels: the captions after the
    edit; ``edited``: the candidates it changed, marked `EDITED_MARK`: their "before" bar is the old caption's).
    ``masked``: (before, after) positions of options whose answer needs a token the model masks:
    such a bar (of width 0) reads `MASKED_TEXT`."""
    labels = option_labels(captions, edited, EDITED_MARK)
    fig = go.Figure([
        go.Bar(name=name, x=list(values), y=labels, orientation="h", marker_color=colour,
               text=[MASKED_TEXT if i in marked else "" for i in range(len(values))], textposition="outside",
               hovertemplate=f"{name} %{{y}}: %{{x:.4f}}<extra></extra>")
        for name, values, colour, marked in (("before", before, OTHER, masked[0]), ("after", after, CHOSEN, masked[1]))
    ])
    fig.update_layout(barmode="group", legend=dict(orientation="h", x=1.0, xanchor="right", y=1.0, yanchor="bottom"))
    fig.update_yaxes(autorange="reversed")
    fig.update_xaxes(range=[0, 1], title="probability")
    return _layout(fig, title, 110 + 48 * len(labels))


def map_figure(world_map: TopDownMap, paths: Mapping[str, Sequence[str]], start: str, goal: str,
               current: str | None = None, title: str | None = None) -> go.Figure:
    """The scan from above: edges and viewpoints per floor (a legend group and a floor menu
    each), the named paths (``reference``, ``predicted``, ``re-rollout``…), start, goal, current.
    """
    fig = go.Figure()
    floor_traces: list[int] = []
    for floor in world_map.floors:
        xs: list[float | None] = []
        ys: list[float | None] = []
        for a, b in world_map.edges:
            na, nb = world_map.nodes[a], world_map.nodes[b]
            if na.floor == floor.index or nb.floor == floor.index:
                xs += [na.x, nb.x, None]
                ys += [na.y, nb.y, None]
        members = [n for n in world_map.nodes.values() if n.floor == floor.index]
        group = f"floor{floor.index}"
        fig.add_trace(go.Scatter(x=xs, y=ys, mode="lines", line=dict(color="#d0d7de", width=1),
                                 legendgroup=group, showlegend=False, hoverinfo="skip"))
        fig.add_trace(go.Scatter(x=[n.x for n in members], y=[n.y for n in members], mode="markers",
                                 marker=dict(size=6, color="#8c959f"), name=floor.label, legendgroup=group,
                                 text=[plot_text(n.viewpoint) for n in members],
                                 hovertemplate="%{text}<extra></extra>"))
        floor_traces += [len(fig.data) - 2, len(fig.data) - 1]
    for name, path in paths.items():
        points = world_map.path_points(path)
        style = PATH_STYLES.get(name, dict(color="#9467bd", width=3, dash="dot"))
        fig.add_trace(go.Scatter(x=[p.x for p in points], y=[p.y for p in points], mode="lines+markers",
                                 line=style, marker=dict(size=7), name=plot_text(name)))
    for label, viewpoint, symbol, colour, size in (("start", start, "star", "#1f77b4", 16),
                                                   ("goal", goal, "x", TEACHER, 16),
                                                   ("current", current, "circle-open", "#111111", 20)):
        if viewpoint is None:
            continue
        node = world_map.nodes[viewpoint]
        fig.add_trace(go.Scatter(x=[node.x], y=[node.y], mode="markers", name=label,
                                 marker=dict(symbol=symbol, size=size, color=colour, line=dict(width=2, color=colour))))
    if len(world_map.floors) > 1:
        fig.update_layout(updatemenus=[_floor_menu(world_map, floor_traces, len(fig.data))])
    fig.update_yaxes(scaleanchor="x", scaleratio=1, showgrid=False, zeroline=False)
    fig.update_xaxes(showgrid=False, zeroline=False)
    fig.update_layout(legend=dict(orientation="h", y=-0.08))
    return _layout(fig, title or f"Top-down map of {world_map.scan}", 460)


def _floor_menu(world_map: TopDownMap, floor_traces: list[int], total: int) -> dict:
    """A dropdown that shows all floors or one floor's edges and viewpoints (paths stay)."""
    buttons = [dict(label="all floors", method="restyle", args=[{"visible": [True] * total}])]
    for floor in world_map.floors:
        visible = [True] * total
        for position, trace in enumerate(floor_traces):
            visible[trace] = position // 2 == floor.index
        buttons.append(dict(label=plot_text(floor.label), method="restyle", args=[{"visible": visible}]))
    return dict(buttons=buttons, direction="down", x=1.0, xanchor="right", y=1.12, yanchor="top")


def sweep_figure(slices: Mapping[str, Mapping], title: str = "Sweep") -> go.Figure:
    """Bars of a sweep's per-slice SR change in percentage points (``SweepReport.slices()``:
    ``change["sr"]``); for a sweep without re-rollouts (no ``change``), the flip rate in %."""
    labels = [short_label(label, 32) for label in slices]
    rerolled = bool(slices) and all("change" in s for s in slices.values())
    if rerolled:
        values = [100 * s["change"]["sr"] for s in slices.values()]
        colours = [TEACHER if v > 0 else CHOSEN if v < 0 else OTHER for v in values]
        axis, heading = "SR change (percentage points)", f"{title}: SR change per slice"
    else:
        values = [100 * (s["flip_rate"] or 0.0) for s in slices.values()]
        colours = [OTHER] * len(values)
        axis, heading = "flipped decisions (%)", f"{title}: flip rate per slice (no re-rollout)"
    fig = go.Figure(go.Bar(x=values, y=labels, orientation="h", marker_color=colours,
                           text=[f"{v:+.1f}" if rerolled else f"{v:.1f}" for v in values], textposition="auto",
                           hovertemplate="%{y}: %{x:.1f}<extra></extra>"))
    fig.update_yaxes(autorange="reversed")
    fig.update_xaxes(title=axis, zeroline=True, zerolinecolor="#57606a")
    return _layout(fig, heading, 90 + 30 * max(1, len(labels)))
