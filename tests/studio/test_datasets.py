"""The studio on the two kinds of data it serves: a generated world (rendered view crops) and
the real R2R layout (no images: caption cards)."""

from __future__ import annotations

import base64
import html
import io

import pytest
from PIL import Image

from app.studio import StudioConfig
from app.studio.callbacks import Studio
from app.studio.session import EditError, Session
from core.counterfactual.truth import Corruption, MappingTruth
from core.world import Dataset
from core.world.images import open_image_source
from storage.database import open_database
from tests.studio.conftest import OraclePolicy, record_lm_run


def _first_image(html: str) -> Image.Image:
    data = html.split('src="data:image/jpeg;base64,', 1)[1].split('"', 1)[0]
    return Image.open(io.BytesIO(base64.b64decode(data)))


def test_generated_world_shows_rendered_crops(tmp_path, tiny_lm):
    from core.procgen.world import WorldConfig, build_world

    root = build_world(tmp_path / "world", WorldConfig(seed=3, scans=2, train_paths=1, val_seen_paths=1, val_unseen_paths=2))
    dataset = Dataset(root)
    db = open_database(f"sqlite:///{tmp_path / 'studio.db'}")
    run_id = record_lm_run(db, dataset, OraclePolicy(dataset), split="val_unseen")
    images = open_image_source(root, tmp_path / "cache")
    studio = Studio(StudioConfig(dataset, db, lambda: tiny_lm, images=images, export_dir=tmp_path / "exports"))
    instr_id = studio.browse(run_id, "all", "", "", False, "instr_id", False)[0][0][0]
    screen = studio.screen(studio.open(Session(), run_id, instr_id))
    context, _ = studio._context(studio.open(Session(), run_id, instr_id))  # noqa: SLF001
    crops = screen.cards_html.count('src="data:image/jpeg;base64,')
    assert crops == len(context.panorama.candidates) > 0  # one crop per candidate, Stop has none
    crop = _first_image(screen.cards_html)
    assert crop.size[0] <= 240 and crop.size[1] <= 180 and len(crop.getcolors(1 << 24)) > 20  # a real picture (distinct colours)
    assert 'alt="picture of candidate 0: ' in screen.cards_html

    from core.world.images import DirectoryImages  # one damaged picture: its card shows the caption, the rest stay pictures
    obs, first = context.observation, context.panorama.candidates[0]
    pictures = tmp_path / "pictures" / obs.scan
    pictures.mkdir(parents=True)
    for item in context.panorama.candidates:
        images.view_image(obs.scan, obs.viewpoint, item.candidate.view).save(pictures / f"{obs.viewpoint}_{item.candidate.view}.png")
    (pictures / f"{obs.viewpoint}_{first.candidate.view}.png").write_bytes(b"not a png")
    damaged = Studio(StudioConfig(dataset, db, lambda: tiny_lm, images=DirectoryImages(tmp_path / "pictures"),
                                  export_dir=tmp_path / "exports"))
    screen = damaged.screen(damaged.open(Session(), run_id, instr_id))
    assert screen.cards_html.count('src="data:image/jpeg;base64,') == len(context.panorama.candidates) - 1
    assert "picture unreadable" in screen.cards_html and "not a readable image" in screen.cards_html
    db.close()


@pytest.mark.real_data
def test_real_r2r_layout_shows_caption_cards(r2r_dir, tmp_path, tiny_lm):
    dataset = Dataset(r2r_dir)
    db = open_database(f"sqlite:///{tmp_path / 'studio.db'}")
    from core.eval import run_rollouts, score_rollouts
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    instructions = dataset.instructions("val_seen")[:3]
    rollouts = run_rollouts(dataset, instructions, OraclePolicy(dataset))
    metrics, _ = score_rollouts(dataset, "val_seen", rollouts)
    run_id = record_run(db, dataset, ModelInfo("oracle"), "val_seen", "oracle", rollouts, metrics)
    studio = Studio(StudioConfig(dataset, db, lambda: tiny_lm, images=open_image_source(r2r_dir),
                                 export_dir=tmp_path / "exports"))
    table = studio.browse(run_id, "all", "", "", False, "instr_id", False)[0]
    assert len(table) == 3 and {row[1] for row in table} == {"success"}  # the oracle reaches every goal
    session = studio.open(Session(), run_id, table[0][0], 2)
    screen = studio.screen(session)
    assert "data:image" not in screen.cards_html and "ln-textcard" in screen.cards_html
    context, _ = studio._context(session)  # noqa: SLF001
    for candidate in context.panorama.candidates:
        assert candidate.answer.replace("'", "&#x27;") in screen.cards_html
    db.close()


def _ledger_studio(tmp_path, tiny_lm):
    """(database, run id, studio) of an oracle's run on a small generated world whose captions are
    half corrupted (so its ledger has much to say)."""
    from core.procgen.world import WorldConfig, build_world

    root = build_world(tmp_path / "world", WorldConfig(seed=3, scans=2, train_paths=1, val_seen_paths=1, val_unseen_paths=3,
                                                       caption_error_rate=0.5))
    dataset = Dataset(root)
    db = open_database(f"sqlite:///{tmp_path / 'studio.db'}")
    run_id = record_lm_run(db, dataset, OraclePolicy(dataset), split="val_unseen")
    return db, run_id, Studio(StudioConfig(dataset, db, lambda: tiny_lm, export_dir=tmp_path / "exports"))


def test_generated_world_shows_its_ledger_on_request(tmp_path, tiny_lm):
    db, run_id, studio = _ledger_studio(tmp_path, tiny_lm)
    assert studio.ledger is not None
    instr_id = studio.browse(run_id, "all", "", "", False, "instr_id", False)[0][0][0]
    session = studio.open(Session(), run_id, instr_id)
    context, _ = studio._context(session)  # noqa: SLF001
    corrupted = [studio.ledger.corruption(context.view_key(i)) for i in range(len(context.panorama.candidates))]
    wrong = [c for c in corrupted if c is not None]
    assert wrong and len(wrong) < len(corrupted)  # this step shows both kinds (error rate 0.5)
    hidden = studio.screen(session).cards_html
    assert "ledger:" not in hidden and "true: " not in hidden
    shown = studio.screen(studio.show_ledger(session, True)).cards_html
    assert shown.count('data-testid="ledger-wrong"') == len(wrong)
    assert shown.count("ledger: correct") == len(corrupted) - len(wrong)
    for c in wrong:
        assert f"true: {html.escape(c.true_text)}" in shown and f"ledger: {c.kind}" in shown
    assert "ledger:" not in studio.screen(studio.show_ledger(session, False)).cards_html

    session = studio.apply_true_captions(session, "tester")  # one click: the true captions as probes of this step
    assert {(e.key, e.text, e.scope) for e in session.edits} == {(c.key, c.true_text, "probe") for c in wrong}
    badge, _, _ = studio.rerun_decision(session)
    assert "flip-badge" in badge
    while session.edits:  # the probes undone: a reopened episode shows what the run read
        session = studio.undo(session, "tester")
    studio.ledger = MappingTruth()  # a ledger that has every caption as true
    with pytest.raises(EditError, match="nothing to restore"):
        studio.apply_true_captions(session, "tester")
    key, text = context.view_key(0), context.panorama.candidates[0].answer
    studio.ledger = MappingTruth({key: Corruption(key, "room_swap", text, "a wrong text")})  # the run read its true text
    shown = studio.screen(studio.show_ledger(studio.open(Session(), run_id, instr_id), True)).cards_html
    assert 'data-testid="ledger-wrong"' not in shown and shown.count("ledger: correct") == len(corrupted)
    db.close()


def test_a_dataset_without_a_ledger_refuses_to_show_one(studio_config):
    studio = Studio(studio_config)
    assert studio.ledger is None
    with pytest.raises(EditError, match="no ledger"):
        studio.show_ledger(Session(), True)
    with pytest.raises(EditError, match="no ledger"):
        studio.apply_true_captions(studio.open(Session(), studio_config.run_id, "1_0"), "tester")
    assert studio.show_ledger(Session(), False).show_ledger is False


def replayed_prompts(studio, db, run_id, rollouts) -> list[str]:
    """Every step's prompt as the studio rebuilds it, each checked against the run's stored hash
    (the studio shows what the model read)."""
    from storage.replay import prompt_hash
    from storage.runs import episode_steps

    prompts = []
    for rollout in rollouts:
        session = studio.open(Session(), run_id, rollout.instr_id)
        for stored in episode_steps(db, run_id, rollout.instr_id):
            context, _ = studio._context(studio.goto(session, stored["step"]))  # noqa: SLF001
            assert prompt_hash(context.prompt) == stored["prompt_hash"]
            prompts.append(context.prompt)
    return prompts


def test_a_run_made_under_other_captions_is_replayed_and_blamed_with_them(tmp_path, tiny_lm):
    from core.counterfactual import true_captions
    from core.eval import run_rollouts, score_rollouts
    from core.procgen.world import WorldConfig, build_world
    from storage.blames import run_source
    from storage.evaluated import find_run
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    dataset = Dataset(build_world(tmp_path / "world", WorldConfig(seed=3, scans=2, train_paths=1, val_seen_paths=1,
                                                                  val_unseen_paths=3, caption_error_rate=0.5)))
    captions = true_captions(dataset)
    instructions = dataset.instructions("val_unseen")
    rollouts = run_rollouts(dataset, instructions, tiny_lm, captions)
    db = open_database(f"sqlite:///{tmp_path / 'studio.db'}")
    model = ModelInfo("tiny-lm", revision="test")
    run_id = record_run(db, dataset, model, "val_unseen", tiny_lm.decode, rollouts,
                        score_rollouts(dataset, "val_unseen", rollouts)[0], captions=captions, config={"limit": None})
    overlay = run_source(db, run_id).captions(dataset)
    assert overlay is not None and overlay.overrides and set(overlay.overrides.items()) <= set(captions.overrides.items())
    studio = Studio(StudioConfig(dataset, db, lambda: tiny_lm, export_dir=tmp_path / "exports"))
    assert len(replayed_prompts(studio, db, run_id, rollouts)) == sum(len(r.steps) for r in rollouts)
    failed = next(row.instr_id for row in studio.episode_rows(run_id) if not row.success)
    assert studio.blame(studio.open(Session(), run_id, failed))["reproduced"]
    assert find_run(db, dataset, model, "val_unseen", tiny_lm.decode, None) is None  # never reused as the plain run
    db.close()


def test_a_run_made_with_object_details_is_replayed_and_blamed_with_them(tmp_path, tiny_lm):
    from core.eval import run_rollouts, score_rollouts
    from core.procgen.world import WorldConfig, build_world
    from core.prompting.template import PromptOptions
    from storage.blames import run_source
    from storage.evaluated import find_run
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    dataset = Dataset(build_world(tmp_path / "world", WorldConfig(seed=4, scans=2, train_paths=1, val_seen_paths=1,
                                                                  val_unseen_paths=3, caption_error_rate=0.3)))
    objects = PromptOptions(object_details=True)
    rollouts = run_rollouts(dataset, dataset.instructions("val_unseen"), tiny_lm, options=objects)
    db = open_database(f"sqlite:///{tmp_path / 'studio.db'}")
    model = ModelInfo("tiny-lm", revision="test")
    run_id = record_run(db, dataset, model, "val_unseen", tiny_lm.decode, rollouts,
                        score_rollouts(dataset, "val_unseen", rollouts)[0], options=objects, config={"limit": None})
    assert run_source(db, run_id).options() == objects
    studio = Studio(StudioConfig(dataset, db, lambda: tiny_lm, export_dir=tmp_path / "exports"))
    assert any("\nDetails:\n" in prompt for prompt in replayed_prompts(studio, db, run_id, rollouts))
    failed = next(row.instr_id for row in studio.episode_rows(run_id) if not row.success)
    assert studio.blame(studio.open(Session(), run_id, failed))["reproduced"]
    assert find_run(db, dataset, model, "val_unseen", tiny_lm.decode, None) is None  # not the run of plain prompts
    assert find_run(db, dataset, model, "val_unseen", tiny_lm.decode, None, objects) == run_id
    db.close()


def test_the_ledger_judges_the_caption_a_card_shows_pending_edits_included(tmp_path, tiny_lm):
    """With edits pending, a card shows the edited text, but the ledger tag judged the text the run
    read: a wrong edit of a true caption (a blame rewrite from the log) was tagged "ledger:
    correct", and a corrupted view edited to its true text still "ledger: vague", true text beside
    it. The tag now judges the text shown against the view's true caption."""
    db, run_id, studio = _ledger_studio(tmp_path, tiny_lm)
    instr_id = studio.browse(run_id, "all", "", "", False, "instr_id", False)[0][0][0]
    session = studio.show_ledger(studio.open(Session(), run_id, instr_id), True)
    context, _ = studio._context(session)  # noqa: SLF001
    found = [(i, studio.ledger.corruption(context.view_key(i))) for i in range(len(context.panorama.candidates))]
    (bad, corruption) = next((i, c) for i, c in found if c is not None)
    good = next(i for i, c in found if c is None)
    true_good = context.panorama.candidates[good].answer
    session = studio.apply_edit(session, bad, corruption.true_text, "probe", "tester")
    session = studio.apply_edit(session, good, "a wrong text", "correction", "tester")
    cards = studio.screen(session).cards_html
    card = {i: cards.split(f'data-candidate="{i}"')[1].split("data-candidate=")[0] for i in (bad, good)}
    assert "ledger: correct" in card[bad] and "true: " not in card[bad]
    assert 'data-testid="ledger-wrong"' in card[good] and f"true: {html.escape(true_good)}" in card[good]
    db.close()
