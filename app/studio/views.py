"""HTML fragments of the studio: candidate cards, instruction, badges, metrics lines.

Every text that came from data or from a user (captions, instructions, edit texts, viewpoint
ids) passes through `esc` before it is put into markup, so a caption such as
``<img src=x onerror=alert(1)>`` shows as text. Images are embedded as base64 data URLs.
"""

from __future__ import annotations

import base64
import html
import io
import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from core.textfiles import reveal_controls

#: The studio's stylesheet, written for Gradio's light theme; the ``.dark`` rules (Gradio puts
#: ``dark`` on <body> in its dark theme) give the cards, the instruction and the grey texts the
#: theme's dark fills and subdued text. One selector per ``.dark`` rule: Gradio's CSS prefixer
#: keeps ``.dark`` in front of only the first selector of a list (the others never match).
#: Gradio's light code theme (the Code component's CodeMirror, e.g. the exported manifest) colours
#: JSON's tokens 2.0-4.1:1 on white (strings and keys #d08770, numbers #88c0d0): in the light theme
#: each token's text is painted in its own colour mixed with 45% black (its hue kept; every colour
#: of that theme 4.8:1 or more), and in the dark theme, whose code colours pass, in its own colour.
STYLE = """
.ln-cards{display:flex;flex-wrap:wrap;gap:10px}
.ln-card{width:200px;border:2px solid #d0d7de;border-radius:8px;padding:6px;background:#fff;font-size:13px}
.ln-card.ln-chosen{border-color:#d62728}.ln-card.ln-teacher{border-color:#2ca02c}
.ln-card.ln-chosen.ln-teacher{border-color:#6f42c1}
.ln-crop{width:100%;height:135px;object-fit:cover;border-radius:4px;background:#eef1f4}
.ln-textcard{width:100%;height:135px;border-radius:4px;background:#eef1f4;display:flex;align-items:center;
 justify-content:center;text-align:center;padding:6px;box-sizing:border-box;font-style:italic;color:#57606a;overflow:hidden}
.ln-details summary{cursor:pointer;color:#57606a;font-size:12px}.ln-details div{font-size:12px;white-space:pre-line;
 max-height:160px;overflow-y:auto;overflow-wrap:anywhere}.ln-cap{overflow-wrap:anywhere}
.ln-dir{color:#57606a;font-size:12px}.ln-cap{font-weight:600;margin:2px 0}
.ln-old{text-decoration:line-through;color:#57606a;font-weight:400}
.ln-tag{display:inline-block;border-radius:10px;padding:0 7px;margin:2px 2px 0 0;font-size:11px;color:#fff}
.ln-t-model{background:#d62728}.ln-t-teacher{background:#1a7f37}.ln-t-amb{background:#9a6700}
.ln-t-edit{background:#0969da}.ln-t-occ{background:#57606a}.ln-t-wrong{background:#8250df}.ln-t-ok{background:#656d76}
.ln-true{font-weight:400;color:#8250df}
.ln-badge{display:inline-block;padding:6px 14px;border-radius:6px;font-weight:700;font-size:16px;color:#fff}
.ln-flipped{background:#d62728}.ln-unchanged{background:#57606a}
.ln-instruction{font-size:15px;padding:8px;border-left:4px solid #0969da;background:#f6f8fa}
.ln-instruction-text{white-space:pre-line}
.ln-metrics td,.ln-metrics th{padding:2px 10px;text-align:right}
code.ln-greedy{overflow-wrap:anywhere;white-space:pre-wrap}
.ln-instruction,#pending,#newer-edits,#badge,#blame-summary,#sweep-summary,#curation-status{overflow-wrap:anywhere}
.gradio-container input[type=range]:focus-visible{outline:2px solid #0969da;outline-offset:2px}
.dark .ln-card{background:var(--background-fill-secondary)}.dark .ln-instruction{background:var(--background-fill-secondary)}
.dark .ln-crop{background:var(--background-fill-primary)}
.dark .ln-textcard{background:var(--background-fill-primary);color:var(--body-text-color-subdued)}
.dark .ln-details summary{color:var(--body-text-color-subdued)}.dark .ln-dir{color:var(--body-text-color-subdued)}
.dark .ln-old{color:var(--body-text-color-subdued)}.dark .ln-true{color:#d2a8ff}
.cm-line span{-webkit-text-fill-color:color-mix(in srgb,currentColor 55%,black)}
.dark .cm-line span{-webkit-text-fill-color:currentColor}
"""


#: The most opaque an attribution's colour is shown. Gradio's HighlightedText paints a score s
#: behind the theme's body text in red (s > 0, rgba(239, 68, 60, s)) or purple (s < 0,
#: rgba(128, 90, 213, -s)): at full opacity that text falls to 3.1:1 (purple, light theme) and
#: 3.4:1 (red, dark theme), under WCAG 2's 4.5:1; at 0.75 the least is 4.8:1 (every shade below more).
ATTRIBUTION_SHADE = 0.75


def attribution_shades(pieces: Sequence[tuple[str, float | None]]) -> list[tuple[str, float | None]]:
    """Token attributions scaled to [-1, 1] (`Studio.attributions`) as the HighlightedText shows
    them: each score times `ATTRIBUTION_SHADE` (its sign and the proportions between tokens kept:
    the strongest token is still the most coloured), an unscored piece (None) as it is."""
    return [(text, None if score is None else score * ATTRIBUTION_SHADE) for text, score in pieces]


def shown_cells(rows: list[list[Any]]) -> list[list[Any]]:
    """Table rows with every text cell's bidirectional controls shown as ``⟨U+202E⟩`` (Gradio
    escapes cell markup, but a control would still reverse the rest of its cell)."""
    return [[reveal_controls(cell) if isinstance(cell, str) else cell for cell in row] for row in rows]


def esc(text: object) -> str:
    """Text made safe for HTML content and attribute values: markup escaped, and bidirectional
    controls shown as ``⟨U+202E⟩`` (`core.textfiles.reveal_controls`), so untrusted text cannot
    reorder the studio's own words after it."""
    return html.escape(reveal_controls(str(text)), quote=True)


@dataclass(frozen=True)
class CandidateCard:
    """What one candidate card shows (all plain values; the view renders them escaped)."""

    index: int
    direction: str
    caption: str
    original_caption: str | None = None  # set when a pending edit replaced the caption
    image_png: bytes | None = None
    chosen: bool = False
    teacher: bool = False
    shares_view: bool = False
    identical_caption: bool = False
    probability: float | None = None
    masked: bool = False  # its answer needs a token the model masks (logit -inf): probability exactly 0
    occlusion_delta: float | None = None
    ledger_shown: bool = False  # the world's ledger is being shown (generated worlds only)
    corruption_kind: str | None = None  # set (with true_caption) when the ledger marks this caption corrupted
    true_caption: str | None = None
    picture_problem: str | None = None  # why the view's picture could not be read (the card shows the caption)
    details: str | None = None  # the view's object details as the prompt lists them (runs with object details)


#: the size a card's picture is reduced to fit (cards show it at 188x135 px)
CARD_PICTURE_SIZE = (240, 180)


def image_bytes(image: Any, size: tuple[int, int] = CARD_PICTURE_SIZE) -> bytes | None:
    """A PIL image as JPEG bytes, downscaled to fit ``size`` (cards show 188x135 px; None passes through)."""
    if image is None:
        return None
    copy = image.convert("RGB")
    copy.thumbnail(size)
    buffer = io.BytesIO()
    copy.save(buffer, format="JPEG", quality=75)
    return buffer.getvalue()


def _crop(card: CandidateCard) -> str:
    if card.image_png is None:  # the caption is the card's text, under the placeholder (not repeated in it)
        what = "picture unreadable" if card.picture_problem is not None else "no picture: the model reads the caption"
        return f'<div class="ln-textcard">{what}</div>'
    data = base64.b64encode(card.image_png).decode("ascii")
    alt = f"picture of candidate {card.index}: {card.direction.strip().rstrip(',')}"
    return f'<img class="ln-crop" alt="{esc(alt)}" src="data:image/jpeg;base64,{data}">'


def candidate_card(card: CandidateCard) -> str:
    """One card: crop (or caption card), index and direction, caption, tags."""
    classes = "ln-card" + (" ln-chosen" if card.chosen else "") + (" ln-teacher" if card.teacher else "")
    tags = []
    if card.chosen:
        tags.append('<span class="ln-tag ln-t-model">model</span>')
    if card.teacher:
        tags.append('<span class="ln-tag ln-t-teacher">teacher</span>')
    if card.shares_view:
        tags.append('<span class="ln-tag ln-t-amb" title="another candidate has the same view">shared view</span>')
    if card.identical_caption:
        tags.append('<span class="ln-tag ln-t-amb" title="another view has the same caption">identical caption</span>')
    if card.original_caption is not None:
        tags.append('<span class="ln-tag ln-t-edit">edited</span>')
    if card.picture_problem is not None:
        tags.append(f'<span class="ln-tag ln-t-wrong" title="{esc(card.picture_problem)}">picture unreadable</span>')
    if card.probability is not None:
        tags.append(probability_tag(card.probability, card.masked))
    if card.occlusion_delta is not None:
        tags.append(f'<span class="ln-tag ln-t-occ" title="change of log p(choice) when this caption is '
                    f'replaced by a neutral text">Δlog p {_delta_text(card.occlusion_delta)}</span>')
    tags += _ledger_tags(card)
    old = f'<div class="ln-cap ln-old">{esc(card.original_caption)}</div>' if card.original_caption is not None else ""
    true = (f'<div class="ln-cap ln-true" data-testid="true-caption">true: {esc(card.true_caption)}</div>'
            if card.corruption_kind is not None else "")
    return (f'<div class="{classes}" data-candidate="{card.index}">{_crop(card)}'
            f'<div class="ln-dir">#{card.index} · {esc(card.direction.strip().rstrip(","))}</div>'
            f'{old}<div class="ln-cap">{esc(card.caption)}</div>{true}{_details(card.details)}<div>{"".join(tags)}</div></div>')


def _delta_text(delta: float) -> str:
    """An occlusion's Δ log p(choice): ``-0.42``, or -∞ with why when the neutral text leaves the
    choice's answer needing a token the model masks (its probability 0)."""
    return f"{delta:+.2f}" if math.isfinite(delta) else f"−∞: the choice is {MASKED_TEXT}"


def _details(details: str | None) -> str:
    """The view's object details (what the prompt lists under ``Details:``), folded."""
    if details is None:
        return ""
    lines = [line for line in details.split("\n") if line.strip()]
    return (f'<details class="ln-details" data-testid="details"><summary>details the model read ({len(lines)})</summary>'
            f'<div>{esc(chr(10).join(lines)) or "<i>none</i>"}</div></details>')


def _ledger_tags(card: CandidateCard) -> list[str]:
    """With the ledger shown: 'ledger: KIND' on a corrupted caption, 'ledger: correct' otherwise."""
    if not card.ledger_shown:
        return []
    if card.corruption_kind is None:
        return ['<span class="ln-tag ln-t-ok" title="the world\'s ledger has this caption as true">ledger: correct</span>']
    return [f'<span class="ln-tag ln-t-wrong" data-testid="ledger-wrong" title="the world\'s ledger marks this caption '
            f'corrupted ({esc(card.corruption_kind)})">ledger: {esc(card.corruption_kind)}</span>']


MASKED_TEXT = "masked (p = 0)"
MASKED_TITLE = "its answer needs a token whose logit the model masks (-inf): probability exactly 0"


def probability_tag(probability: float, masked: bool = False) -> str:
    """A card's probability tag: ``p=0.123``, or `MASKED_TEXT` for an option the model masks
    (not ``p=0.000``, which a probability under 0.0005 shows too)."""
    if masked:
        return f'<span class="ln-tag ln-t-occ" title="{MASKED_TITLE}">{MASKED_TEXT}</span>'
    return f'<span class="ln-tag ln-t-occ">p={probability:.3f}</span>'


def candidate_cards(cards: Sequence[CandidateCard], stop_chosen: bool, stop_teacher: bool,
                    stop_probability: float | None = None, stop_masked: bool = False) -> str:
    """All candidate cards of a step, then the Stop option as a card of its own (``stop_masked``:
    Stop's answer needs a token the model masks)."""
    parts = [candidate_card(c) for c in cards]
    tags = ""
    if stop_chosen:
        tags += '<span class="ln-tag ln-t-model">model</span>'
    if stop_teacher:
        tags += '<span class="ln-tag ln-t-teacher">teacher</span>'
    if stop_probability is not None:
        tags += probability_tag(stop_probability, stop_masked)
    classes = "ln-card" + (" ln-chosen" if stop_chosen else "") + (" ln-teacher" if stop_teacher else "")
    parts.append(f'<div class="{classes}" data-candidate="stop"><div class="ln-textcard">Stop</div>'
                 f'<div class="ln-cap">Stop</div><div>{tags}</div></div>')
    return f'<div class="ln-cards">{"".join(parts)}</div>'


def instruction_block(instr_id: str, instruction: str, step: int, steps: int, viewpoint: str) -> str:
    """The open episode's heading (focusable, so opening an episode can move the focus to it); the
    instruction keeps its line breaks, as the prompt does."""
    return (f'<div class="ln-instruction" tabindex="-1"><b>{esc(instr_id)}</b> · step {step} of {steps} · at '
            f'<code>{esc(viewpoint)}</code><br><span class="ln-instruction-text">{esc(instruction)}</span></div>')


def greedy_line(text: str | None, kind: str | None, matched_choice: bool | None, truncated_tokens: int = 0,
                mode: str | None = None) -> str:
    """The greedy generation and whether it matched a candidate / the scored choice; a warning
    when the step's prompt was longer than the model's context (its oldest history was cut). With
    ``mode`` "score" (a score-decoded run) it says the greedy reading did not move the agent."""
    cut = (f'<br><span class="ln-tag ln-t-wrong" data-testid="prompt-cut">prompt cut</span> the prompt was longer than '
           f"the model's context: its {truncated_tokens} oldest history tokens were dropped" if truncated_tokens else "")
    if text is None:
        return "<i>no generated text (this policy does not generate)</i>" + cut
    by_score = mode == "score"
    verdict = {"move": "matched a candidate", "stop": "read as Stop",
               "unmatched": "UNMATCHED" + ("" if by_score else " (executed as Stop)")}
    agree = "" if matched_choice is None else (" · agrees with the scored choice" if matched_choice
                                               else " · differs from the scored choice")
    agree += " · not used: this run decides by the scored reading" if by_score else ""
    shown = f'<code class="ln-greedy">{esc(text)}</code>' if text.strip() else "<i>(empty)</i>"  # a long unbroken answer wraps
    return f'greedy text: {shown} — {esc(verdict.get(kind or "", kind or ""))}{agree}{cut}'


def choice_text(captions: Sequence[str], choice: int | None) -> str:
    """``Stop`` or ``#i caption`` (the caption as the decision read it: before or after an edit)."""
    return "Stop" if choice is None else f"#{choice} {captions[choice]}"


def rerun_greedy_line(after: Mapping[str, Any]) -> str:
    """The re-decision's greedy text and how it reads (a ``Decision.as_dict()``), under the badge;
    "" for a decision without generated text."""
    if after.get("greedy_text") is None:
        return ""
    scored = after.get("scored_choice", "missing")
    agree = None if scored == "missing" else after.get("greedy_choice") == scored
    line = greedy_line(after["greedy_text"], after.get("greedy_kind"), agree, int(after.get("truncated_tokens") or 0),
                       after.get("mode"))
    return f'<br><span data-testid="rerun-greedy">after the edit, {line}</span>'


def flip_badge(flipped: bool, before: str, after: str) -> str:
    """FLIPPED / unchanged badge with the choice before and after."""
    label, css = ("FLIPPED", "ln-flipped") if flipped else ("unchanged", "ln-unchanged")
    return (f'<span class="ln-badge {css}" data-testid="flip-badge">{label}</span> '
            f'choice before: <b>{esc(before)}</b> → after: <b>{esc(after)}</b>')


def announced(html_text: str) -> str:
    """``html_text`` in a polite live region: a screen reader reads a re-run's result out when it
    arrives, without moving the focus."""
    return f'<div role="status" aria-live="polite">{html_text}</div>'


def note_html(note: str) -> str:
    """A note under a result, escaped, in italics; "" for no note."""
    return f'<p class="ln-note"><i>{esc(note)}</i></p>' if note else ""


def metrics_table(rows: Mapping[str, Mapping[str, float]]) -> str:
    """A small table: one row per named trajectory (original, re-rollout…), NE/SR/SPL/steps. Every
    header cell has text and a scope, so a screen reader names each value's row and column."""
    head = "".join(f"<th scope='col'>{name}</th>" for name in ("trajectory", "success", "NE (m)", "SPL", "nDTW", "TL (m)"))
    body = "".join(
        f"<tr><th scope='row'>{esc(name)}</th><td>{'yes' if m.get('sr') else 'no'}</td><td>{m.get('ne', 0):.2f}</td>"
        f"<td>{m.get('spl', 0):.2f}</td><td>{m.get('ndtw', 0):.2f}</td><td>{m.get('tl', 0):.2f}</td></tr>"
        for name, m in rows.items())
    return f'<table class="ln-metrics"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def blame_summary(blame: Mapping[str, Any]) -> str:
    """The blame of a failed episode: where it went wrong, what fixes it, what the fix does."""
    def option(index: Any) -> str:
        return "Stop" if index is None else f"#{index}"

    source = "stored by langnav blame" if blame.get("stored") else "computed now"
    lines = [f"<b>first wrong step {esc(blame.get('step'))}</b> ({esc(source)}): the model chose "
             f"{esc(option(blame.get('choice')))}, the teacher {esc(option(blame.get('teacher_choice')))}; "
             f"p(teacher) {_p_teacher(blame, 'before')}"]
    lines += _not_reproduced(blame, option)
    best = blame.get("best_edit")
    if best:
        lines.append(f"best fix ({esc(best.get('kind'))}: {esc(best.get('description'))}) → p(teacher) "
                     f"{_p_teacher(blame, 'after')}{_unmasked_note(blame)}; re-rolled from there it "
                     f"{'succeeds' if blame.get('rerollout_success') else 'still fails'}")
        for item in best.get("overrides", []):
            lines.append(f"&nbsp;&nbsp;{esc(item.get('viewpoint'))} view {esc(item.get('view'))} → "
                         f"<b>{esc(item.get('text'))}</b>")
    elif blame.get("choice") != blame.get("teacher_choice"):
        lines.append("no single caption edit tried here makes the teacher's choice win")
    for item in blame.get("blamed", []):
        lines.append(f"blamed caption: {esc(item.get('viewpoint'))} view {esc(item.get('view'))}: "
                     f"<i>{esc(item.get('caption'))}</i>")
    if blame.get("corrupted"):
        lines.append(f"{len(blame['corrupted'])} caption(s) of this step are corrupted in the world's ledger")
    return '<div class="ln-blame">' + "<br>".join(lines) + "</div>"


def _not_reproduced(blame: Mapping[str, Any], option: Any) -> list[str]:
    """Where the model, re-deciding the step unedited, does not make the run's recorded choice: say
    so, and, where it now takes the teacher's, that no edit was tried (the step is not wrong now)."""
    if blame.get("reproduced") is not False:
        return []
    recorded = (blame.get("context") or {}).get("recorded_choice")
    line = (f"the run recorded {esc(option(recorded))}: re-decided now the model chooses {esc(option(blame.get('choice')))} "
            "(not the run's model, decode mode or captions?)")
    if blame.get("choice") == blame.get("teacher_choice"):
        line += ", the teacher's choice: the step is not wrong now, so no edit was tried"
    return [line]


def _p_teacher(blame: Mapping[str, Any], when: str) -> str:
    """A blame's p(teacher) ``before`` or ``after`` its best fix: ``0.123``, or `MASKED_TEXT` where the
    teacher's answer needs a token the model masks (``p_teacher_*_masked``; a blame stored before
    langnav recorded it shows the number)."""
    if blame.get(f"p_teacher_{when}_masked"):
        return f'<span title="{MASKED_TITLE}">{MASKED_TEXT}</span>'
    return f"{float(blame.get(f'p_teacher_{when}') or 0):.3f}"


def _unmasked_note(blame: Mapping[str, Any]) -> str:
    """Beside a best fix of a step whose teacher option was masked: it is the fix's text that lets
    the teacher's answer be scored at all."""
    if blame.get("p_teacher_before_masked") and blame.get("p_teacher_after_masked") is False:
        return f" (from {MASKED_TEXT}: the edited answer needs no masked token)"
    return ""


def describe_filter(data: dict[str, Any]) -> str:
    parts = [data.get("outcome", "all")]
    if data.get("text"):
        parts.append(f"text~{data['text']!r}")
    if data.get("scan"):
        parts.append(f"scan={data['scan']}")
    if data.get("edited_only"):
        parts.append("edited")
    return ", ".join(parts)


def interval_text(interval: tuple[float, float] | None) -> str:
    """An SR interval in percent, ``"5.0–40.0"``; "" without one."""
    return "" if interval is None else f"{100 * interval[0]:.1f}–{100 * interval[1]:.1f}"


def metrics_table_of_slice(metrics: dict[str, float], total: int, sr_interval: tuple[float, float] | None = None) -> str:
    """The slice line: how many of the run's episodes match, their SR (with its 95 % path-bootstrap
    interval when given), SPL and NE."""
    count = int(metrics["count"])
    if not count:
        return f"<p>0 of {total} episodes match.</p>"
    interval = f" (95 % CI {interval_text(sr_interval)})" if sr_interval is not None else ""
    return (f"<p><b>{count}</b> of {total} episodes · SR <b>{100 * metrics['sr']:.1f}%</b>{interval} · "
            f"SPL <b>{100 * metrics['spl']:.1f}%</b> · NE <b>{metrics['ne']:.2f} m</b></p>")
