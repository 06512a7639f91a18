"""Replay's token attributions per whole word and in words (app/studio/attribution_view.py), on the
tiny real LM: every expectation recomputed here from `token_attributions` itself."""

from __future__ import annotations

import html
import re

import pytest

from app.studio.attribution_view import cut_caption, whole_words
from app.studio.session import Session
from tests.studio.conftest import HOSTILE

pytest.importorskip("torch")

#: one candidate line of the summary: index, caption as shown (escaped), the score and its sign in words
ITEM = re.compile(r"<li>#(\d+) “(.*?)”: (?:([+-]\d+\.\d\d) (for the choice|against)|(0\.00) \(neither\))</li>")


def words_of(tokens, shown):
    """Check that each shown word is consecutive tokens of ``tokens``, joined only inside a word
    (no whitespace at the joint) and split only at whitespace; returns the raw sum of each word."""
    sums, k = [], 0
    for text, _ in shown:
        joined, total, first = "", 0.0, True
        while joined != text:
            assert k < len(tokens) and text.startswith(joined + tokens[k][0]), (text, joined, tokens[k:k + 2])
            piece = tokens[k][0]
            assert first or not (joined[-1].isspace() or piece[0].isspace())  # merged inside a word only
            joined, total, first, k = joined + piece, total + tokens[k][1], False, k + 1
        sums.append(total)
    assert k == len(tokens)
    for (left, _), (right, _) in zip(shown, shown[1:]):
        assert left[-1].isspace() or right[0].isspace()  # a word boundary between two shown words
    return sums


def strongest(words, sign):
    ranked = sorted(((t.strip(), s) for t, s in words if t.strip() and s * sign > 0), key=lambda w: -w[1] * sign)
    return ", ".join(f"“{html.escape(t)}” {s:+.2f}" for t, s in ranked[:3]) or "none"


def test_the_summary_says_each_captions_sum_its_sign_the_leaned_on_candidate_and_the_strongest_words(
        studio, studio_config, tiny_lm):
    from core.counterfactual.attribution import token_attributions

    session = studio.open(Session(), studio_config.run_id, "1_0")
    pieces, summary = studio.attribution_screen(session)
    context = studio._shown_context(session)  # noqa: SLF001
    choice = tiny_lm.decide(context.prompt, context.panorama).choice
    found = token_attributions(tiny_lm, context, candidate=choice)
    cut = pieces.index(("\n…\n", None))
    told, step = pieces[1:cut], pieces[cut + 1:]
    raw = words_of(found.instruction_pieces, told) + words_of(found.pieces, step)
    scale = max(abs(s) for s in raw)
    assert [s for _, s in told + step] == pytest.approx([s / scale for s in raw])
    assert len(told) + len(step) < len(found.instruction_pieces) + len(found.pieces)  # some tokens were merged into words
    items = ITEM.findall(summary)
    assert [int(i[0]) for i in items] == list(range(len(context.panorama.candidates)))  # the cards' order
    for index, caption, number, side, zero in items:
        expected = found.captions[int(index)] / scale
        assert caption == html.escape(cut_caption(studio.shown_caption(session, int(index))))
        if zero:
            assert round(expected, 2) == 0
        else:
            assert float(number) == pytest.approx(expected, abs=0.005) and side == ("for the choice" if expected > 0 else "against")
    assert html.escape(HOSTILE) in summary and HOSTILE not in summary  # the hostile caption, as text
    best = max(found.captions, key=found.captions.get)
    if found.captions[best] > 0:
        assert f"leaned most on #{best} “" in summary and f"({found.captions[best] / scale:+.2f})" in summary
    else:
        assert "No candidate's caption spoke for the choice." in summary
    assert f"strongest words for the choice: {strongest(told, 1)}; against: {strongest(told, -1)}." in summary


def test_whole_words_merge_the_pieces_of_both_tokenizers_and_sum_their_scores():
    """Pieces as the shipped byte-level BPE cuts an R2R step (merges across spaces) and as a
    LLaMA-style SentencePiece cuts one (a leading space, digits one by one)."""
    byte_level = [("To your 3", 1.0), ("0 degree righ", 2.0), ("t is, ", 3.0), ("\n", 0.5), ("a bed", 1.0),
                  ("room with a ", -2.0), ("c", 1.0), ("ross the ", 1.0)]
    assert whole_words(byte_level) == [("To your 30 degree right is, ", 6.0), ("\n", 0.5), ("a bedroom with a ", -1.0),
                                       ("cross the ", 2.0)]
    llama = [("S", 1.0), ("tep", 1.0), (" ", 0.25), ("1", 0.5), ("2", 0.5), (":", 1.0), ("\n", 0.0), ("To", 1.0),
             (" your", -1.0), (" left", 2.0), (",", 1.0)]
    assert whole_words(llama) == [("Step", 2.0), (" ", 0.25), ("12:", 2.0), ("\n", 0.0), ("To", 1.0), (" your", -1.0),
                                  (" left,", 3.0)]


def test_a_long_caption_is_cut_at_a_word_with_an_ellipsis():
    assert cut_caption("a kitchen") == "a kitchen"
    long = "a long hallway with a wooden floor, white walls and a painting of the sea"
    assert cut_caption(long) == "a long hallway with a wooden floor, white walls…" and len(cut_caption(long)) <= 50


def test_the_summary_names_each_candidate_by_its_caption_as_the_cards_show_it_a_pending_edit_included(studio, studio_config):
    session = studio.open(Session(), studio_config.run_id, "1_0")
    session = studio.apply_edit(session, 0, "a staircase going up to the landing", "probe", "tester")
    _, summary = studio.attribution_screen(session)
    assert "<li>#0 “a staircase going up to the landing”: " in summary and html.escape(HOSTILE) not in summary


def test_opening_another_step_hides_the_attributions_of_the_step_shown_before(studio, studio_config):
    """`ReplayScreen.render` (a step or episode opened) sends the token attributions hidden and
    their summary empty: shown, they would name the captions and the choice of another step."""
    import gradio as gr

    from app.studio.layout import _replay_tab
    from app.studio.replay_panel import ReplayScreen

    with gr.Blocks():
        r = _replay_tab(has_ledger=False)
    screen = ReplayScreen(studio, r)
    session = studio.open(Session(), studio_config.run_id, "1_0")
    sent = dict(zip((id(c) for c in screen.outputs), screen.render(session)))
    attributions, summary = sent[id(r["attributions"])], sent[id(r["attribution_summary"])]
    assert isinstance(attributions, gr.HighlightedText) and attributions.visible is False
    assert summary == ""


def _wired_edit_panel(studio, studio_config):
    """The Replay tab built in a Blocks with its edit panel wired (`wire_edits`), as the app wires
    it: (the tab's components, each wired handler by its API name)."""
    import gradio as gr

    from app.studio.layout import _replay_tab
    from app.studio.replay_panel import ReplayScreen, wire_edits

    with gr.Blocks() as demo:
        session = gr.State(None)
        r = _replay_tab(has_ledger=True)
        wire_edits(studio, studio_config, session, r, ReplayScreen(studio, r))
    return r, {fn.api_name: fn for fn in demo.fns.values()}


def _sent_attributions(r, wired, *args):
    """What calling the wired handler ``wired`` sends the attributions and their summary, mapped by
    the outputs it is wired with: "kept" for one it is not wired to or sends ``gr.skip()``,
    "hidden" for the attributions sent hidden, else the value."""
    import gradio as gr

    sent = dict(zip((id(c) for c in wired.outputs), wired.fn(*args)))
    said = []
    for value in (sent.get(id(r["attributions"]), gr.skip()), sent.get(id(r["attribution_summary"]), gr.skip())):
        if isinstance(value, dict) and value == gr.skip():
            said.append("kept")
        elif isinstance(value, gr.HighlightedText) and value.visible is False:
            said.append("hidden")
        else:
            said.append(value)
    return said


def test_a_change_of_the_cards_captions_hides_the_attributions_and_a_re_run_or_explanation_keeps_them(studio, studio_config):
    """The attributions and their summary are of the captions as the cards showed them: an applied
    edit, an undo, "restore true captions" and a re-run with a typed edit change those captions
    and send them hidden and empty; a re-run, a re-rollout or an explanation of the same captions,
    and showing the ledger (marks beside the captions), keep them."""
    from core.counterfactual.truth import Corruption, MappingTruth

    r, fns = _wired_edit_panel(studio, studio_config)
    session = studio.open(Session(), studio_config.run_id, "1_0")
    context, _ = studio._context(session)  # noqa: SLF001
    key = context.view_key(0)
    studio.ledger = MappingTruth({key: Corruption(key, "room_swap", "a wooden staircase", context.panorama.candidates[0].answer)})
    assert _sent_attributions(r, fns["token_attributions"], session)[0] != "kept"
    gone = ["hidden", ""]
    assert _sent_attributions(r, fns["apply_edit"], session, 0, "a staircase going up", "probe", None) == gone
    assert _sent_attributions(r, fns["undo"], session, None) == gone
    assert _sent_attributions(r, fns["restore_true_captions"], session, None) == gone
    assert session.edits and session.edits[-1].text == "a wooden staircase"
    kept = ["kept", "kept"]
    assert _sent_attributions(r, fns["rerun_decision"], session, None, "", "probe", None) == kept
    assert _sent_attributions(r, fns["rerun_from_here"], session, None, "", "probe", None) == kept
    assert _sent_attributions(r, fns["explain"], session, None) == kept
    assert _sent_attributions(r, fns["show_ledger"], session, True, None) == kept
    shown = studio.shown_caption(session, 0)
    assert _sent_attributions(r, fns["rerun_decision"], session, 0, shown, "probe", None) == kept  # its own caption: no edit
    assert _sent_attributions(r, fns["rerun_decision"], session, 0, "a narrow hallway", "probe", None) == gone
    assert _sent_attributions(r, fns["rerun_from_here"], session, 0, "a wide hallway", "probe", None) == gone
