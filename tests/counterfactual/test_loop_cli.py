"""``langnav loop`` end to end on runs made differently from a default one: an adapter's run (the
adapter trained further in every arm), a step cap, true captions, and the loop's refusals (an
adapter retrained in place, a changed ledger, a set of another dataset). A generated world, a
tiny real LM saved as a checkpoint directory, its runs stored in a real SQLite file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from app.commands.loop import summary_text as loop_text
from app.identity import policy_identity
from core.world import Dataset
from storage import open_database, run_source
from tests.counterfactual.conftest import accepted_set
from tests.studio.conftest import free_port

pytest.importorskip("torch")


def _adapter_run_with_an_accepted_fix(setup, tmp_path, capsys) -> tuple[str, Path, Path, str]:
    """A copy of the setup's database with a run of its model + a LoRA adapter trained on the
    world's train split (``tmp_path/adapter``), and set "fix" holding one submitted and accepted
    correction of a view on a train path: (url, model, adapter, run id)."""
    import shutil

    from core.training.demonstrations import demonstrations
    from core.training.recipe import train_from_records
    from core.training.trainer import TrainConfig
    from core.world.simulator import Simulator
    from storage import record_edit

    url = f"sqlite:///{tmp_path / 'studio.db'}"
    shutil.copy(setup["root"] / "studio.db", tmp_path / "studio.db")
    dataset, model, adapter = Dataset(setup["root"] / "world"), setup["root"] / "model", tmp_path / "adapter"
    train_from_records(list(demonstrations(dataset, "train", rho=0.0)), adapter,
                       TrainConfig(base=str(model), lora_rank=2, epochs=1, lr=1e-2, val_fraction=0.0))
    assert main(["eval", "--data", str(dataset.root), "--split", "val_unseen", "--policy", "lm", "--model", str(model),
                 "--adapter", str(adapter), "--decode", "score", "--record", "--db", url, "--json"]) == 0
    run = str(json.loads(capsys.readouterr().out)["run"])
    simulator = Simulator(dataset)
    state = simulator.reset(dataset.episodes("train")[0])
    db = open_database(url)
    try:
        edit = record_edit(db, dataset, state.scan, state.viewpoint, simulator.candidates()[0].view, "a red kitchen with a stove",
                           scope="correction", author="ann")
        accepted_set(db, "fix", [edit.id])
    finally:
        db.close()
    return url, model, adapter, run


def test_the_loop_trains_a_run_s_adapter_further_and_keeps_it_in_every_arm(setup, capsys, tmp_path, monkeypatch):
    """Found running train --lora -> eval --adapter -> loop: on a run of BASE + ADAPTER the loop
    trained a fresh adapter over the bare BASE and compared run A (with ADAPTER) against BASE +
    the new adapter (and, with --corrected-captions, against the bare BASE), silently dropping
    ADAPTER from every arm; then it refused such runs. Now it trains ADAPTER further (its rank
    kept, so --lora is refused) and run A's model is BASE + ADAPTER in every arm."""
    url, model, adapter, run = _adapter_run_with_an_accepted_fix(setup, tmp_path, capsys)
    out = tmp_path / "loop"
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(out), "--db", url, "--epochs", "0"]) == 2
    assert capsys.readouterr().err.startswith("error: --epochs=0.0: a positive number")
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(out), "--db", url, "--lora", "4"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --lora") and "trains further at its own rank" in err and not out.exists()
    import core.policy.lm

    loads, load = [], core.policy.lm.load_lm_policy
    monkeypatch.setattr(core.policy.lm, "load_lm_policy", lambda m, a=None, **kw: loads.append((m, a)) or load(m, a, **kw))
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(out), "--db", url, "--epochs", "1", "--corrected-captions",
                 "--disjoint-split", "val_seen", "--limit", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["trained_further"] == str(adapter) and result["train_examples"] > 0
    # five arms (B, C, D and both disjoint runs), two models, each loaded once (it was once per arm)
    assert sorted(loads) == [(str(model), str(adapter)), (str(model), str(out / "adapter"))]
    assert json.loads((out / "adapter" / "manifest.json").read_text())["continued_from"]["adapter"] == str(adapter.resolve())
    assert json.loads((out / "adapter" / "adapter_config.json").read_text())["r"] == 2
    db = open_database(url)
    try:
        kept = [run_source(db, r).adapter for r in (result["corrected_captions_runs"][0], result["disjoint_runs"][0])]
        tuned = [run_source(db, r).adapter for r in (result["run_b"], result["corrected_captions_runs"][1], result["disjoint_runs"][1])]
    finally:
        db.close()
    assert kept == [str(adapter)] * 2 and tuned == [str(out / "adapter")] * 3
    db = open_database(url)
    try:  # found by a verifier: the disjoint arm of base + ADAPTER was labelled "base disjoint", as if it held the bare base
        labels = [run_source(db, r).config["loop"] for r in result["disjoint_runs"]]
    finally:
        db.close()
    assert labels == [f"base + run {run}'s adapter disjoint", "loop disjoint"]
    assert f"(run {run}'s adapter {adapter}, trained further)" in loop_text(result, "val_unseen", "val_seen")


def test_the_studio_opens_the_loop_s_run_of_its_model_instead_of_evaluating_it_again(setup, capsys, tmp_path, monkeypatch):
    """Found running loop --out DIR, then studio --adapter DIR/adapter (the loop's base): the studio
    evaluated base + the loop's adapter on run A's split again and stored a duplicate of run B, as
    `find_run` skipped every loop arm (they stored no limit). Now an arm of a split's first N
    instructions on the dataset's captions is found for the same split, decode, limit and prompt
    layout; the corrected-captions arms (runs C, D: other captions) never are."""
    from app.cli import build_parser
    from app.commands.studio import prepare
    from app.identity import policy_identity
    from core.policy.lm import load_lm_policy
    from core.prompting.template import PromptOptions
    from storage import list_runs
    from storage.evaluated import find_run

    monkeypatch.setenv("LANGNAV_HOME", str(tmp_path / "home"))
    url, model, adapter, run = _adapter_run_with_an_accepted_fix(setup, tmp_path, capsys)
    out, dataset = tmp_path / "loop", Dataset(setup["root"] / "world")
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(out), "--db", url, "--epochs", "1", "--corrected-captions",
                 "--disjoint-split", "val_seen", "--limit", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    db = open_database(url)
    try:
        stored = len(list_runs(db))
        identity = {a: policy_identity(load_lm_policy(model, a), a) for a in (adapter, out / "adapter")}

        def found(a, split, limit, decode="score", options=PromptOptions()):
            return find_run(db, dataset, identity[a], split, decode, limit, options)

        assert found(adapter, "val_unseen", None) == int(run)  # run A, not run C (newer, other captions)
        assert found(out / "adapter", "val_unseen", None) == result["run_b"]  # not run D (newer, other captions)
        assert [found(a, "val_seen", 1) for a in identity] == result["disjoint_runs"]
        assert found(out / "adapter", "val_seen", None) is None and found(out / "adapter", "val_seen", 2) is None
        assert found(out / "adapter", "val_unseen", None, "greedy") is None
        assert found(out / "adapter", "val_unseen", None, options=PromptOptions(object_details=True)) is None
    finally:
        db.close()
    args = build_parser().parse_args(["studio", "--data", str(dataset.root), "--model", str(model), "--adapter",
                                      str(out / "adapter"), "--split", "val_unseen", "--decode", "score", "--db", url,
                                      "--port", str(free_port())])  # 7860 may be another studio's
    config, _ = prepare(args)
    try:
        assert config.launch_run == result["run_b"] and len(list_runs(config.database)) == stored  # reused, none added
    finally:
        config.database.close()
    assert f"run {result['run_b']} (reused;" in capsys.readouterr().err


def test_the_loop_refuses_a_run_whose_adapter_was_retrained_in_place_since(setup, capsys, tmp_path):
    """Found running eval --record --adapter A, then train --adapter A --out A --overwrite, then loop
    on the run: the loop trained the new A further and stored its corrected-captions and disjoint
    arms with the new A as "run N's model" (another weights digest than run N's), silently
    comparing another model with run N. A run whose weights digest no longer matches is refused."""
    url, model, adapter, run = _adapter_run_with_an_accepted_fix(setup, tmp_path, capsys)
    from core.training.demonstrations import demonstrations
    from core.training.recipe import train_from_records
    from core.training.trainer import TrainConfig

    records = list(demonstrations(Dataset(setup["root"] / "world"), "train", rho=0.0))
    train_from_records(records, adapter, TrainConfig(base=str(model), adapter=str(adapter), epochs=1, lr=1e-2, val_fraction=0.0))
    out = tmp_path / "loop"
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(out), "--db", url, "--epochs", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: run {run} was made by {model} + adapter {adapter} with other weights than those there now")
    assert not out.exists()


def _run_with_accepted_fixes(setup, tmp_path, capsys, *eval_flags: str, model: Path | None = None) -> tuple[str, str, tuple]:
    """A copy of the setup's database with run A: the setup's model (or ``model``; score decode) on
    val_unseen's first 3 instructions, made with ``eval_flags``; set "fix" holds two accepted
    corrections, one of a view on a train path and one of the first view run A showed: (url, run
    id, that view)."""
    import shutil

    from core.world.simulator import Simulator
    from storage import episode_steps, record_edit
    from storage.browse import run_episodes

    url = f"sqlite:///{tmp_path / 'studio.db'}"
    shutil.copy(setup["root"] / "studio.db", tmp_path / "studio.db")
    dataset = Dataset(setup["root"] / "world")
    assert main(["eval", "--data", str(dataset.root), "--split", "val_unseen", "--policy", "lm", "--model",
                 str(model or setup["root"] / "model"), "--decode", "score", "--limit", "3", *eval_flags, "--record", "--db", url,
                 "--json"]) == 0
    run = json.loads(capsys.readouterr().out)["run"]
    simulator = Simulator(dataset)
    state = simulator.reset(dataset.episodes("train")[0])
    db = open_database(url)
    try:
        first = run_episodes(db, run)[0]
        step = episode_steps(db, run, first.instr_id)[0]
        shown = (dataset.episode("val_unseen", first.instr_id)[0].scan, step["viewpoint"], step["candidates"][0]["view"])
        edits = [record_edit(db, dataset, state.scan, state.viewpoint, simulator.candidates()[0].view,
                             "a red kitchen with a stove", scope="correction", author="ann"),
                 record_edit(db, dataset, *shown, "a blue bathroom with a tub", scope="correction", author="ann")]
        accepted_set(db, "fix", [e.id for e in edits])
    finally:
        db.close()
    return url, str(run), shown


_LOOP_ARMS = ["--epochs", "1", "--allow-eval-splits", "--corrected-captions", "--disjoint-split", "val_seen", "--limit", "1",
              "--json"]


def _arms(result) -> list[int]:
    return [result["run_b"], *result["corrected_captions_runs"], *result["disjoint_runs"]]


def test_the_loop_evaluates_every_arm_with_run_a_s_step_cap(setup, capsys, tmp_path):
    """Found reading the loop: a run A of `eval --record --max-steps 2` was compared with arms run
    under the default cap (15), which stored no cap, so run B was even taken by the studio for a
    plain run of its model. Every arm now runs and stores run A's cap, and is no default-cap run."""
    from core.policy.lm import load_lm_policy
    from storage.browse import run_episodes
    from storage.evaluated import find_run

    url, run, _ = _run_with_accepted_fixes(setup, tmp_path, capsys, "--max-steps", "2")
    out, dataset = tmp_path / "loop", Dataset(setup["root"] / "world")
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(out), "--db", url, *_LOOP_ARMS]) == 0
    result = json.loads(capsys.readouterr().out)
    adapter = out / "adapter"
    db = open_database(url)
    try:
        assert [run_source(db, r).config["max_steps"] for r in _arms(result)] == [2] * 5
        assert all(e.n_steps <= 2 for r in _arms(result) for e in run_episodes(db, r))
        identity = policy_identity(load_lm_policy(setup["root"] / "model", adapter), adapter)
        assert find_run(db, dataset, identity, "val_unseen", "score", 3) is None  # run B: capped at 2, no plain run
        assert find_run(db, dataset, identity, "val_seen", "score", 1) is None
    finally:
        db.close()
    assert result["max_steps"] == 2
    assert (f"  (every arm evaluated as run {run} was made: at most 2 steps per episode)"
            in loop_text(result, "val_unseen", "val_seen").splitlines())


def _shown_captions(db, run, split) -> list[tuple[tuple, str]]:
    """((scan, viewpoint, view), caption) of every candidate every stored step of ``run`` showed."""
    from storage import episode_steps
    from storage.browse import run_episodes

    dataset = Dataset(run_source(db, run).dataset_path)
    shown = []
    for episode in run_episodes(db, run):
        scan = dataset.episode(split, episode.instr_id)[0].scan
        shown += [((scan, s["viewpoint"], c["view"]), c["caption"]) for s in episode_steps(db, run, episode.instr_id)
                  for c in s["candidates"]]
    return shown


def test_the_loop_s_arms_read_what_a_true_captions_run_a_read(setup, capsys, tmp_path):
    """Found reading the loop: on a run A of `eval --record --true-captions` (every corrupted caption
    restored), run B and both disjoint runs read the dataset's corrupted captions and runs C, D the
    set's corrections over them — each compared with a run A that read none of those. Now every arm
    reads the perfect captioner rebuilt over its instructions (true captions where it walks), runs C
    and D the set's corrections on top, and each stores so (``true_captions``, ``correction_set``);
    none is taken for a plain run, and a loop of run C (a set's corrections) is refused."""
    from core.counterfactual.ledger_truth import truth_for
    from core.policy.lm import load_lm_policy
    from storage import set_items
    from storage.evaluated import find_run

    url, run, shown = _run_with_accepted_fixes(setup, tmp_path, capsys, "--true-captions", "--limit", "18")
    out, dataset = tmp_path / "loop", Dataset(setup["root"] / "world")
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(out), "--db", url, *_LOOP_ARMS]) == 0
    result = json.loads(capsys.readouterr().out)
    truth, c, d = truth_for(dataset), *result["corrected_captions_runs"]
    db = open_database(url)
    try:
        fixes = {(i.edit.scan, i.edit.viewpoint, i.edit.view): i.edit.new_text for i in set_items(db, "fix")}
        read = {r: _shown_captions(db, r, "val_seen" if r in result["disjoint_runs"] else "val_unseen") for r in _arms(result)}
        configs = {r: run_source(db, r).config for r in _arms(result)}
        identity = policy_identity(load_lm_policy(setup["root"] / "model", out / "adapter"), out / "adapter")
        assert find_run(db, dataset, identity, "val_unseen", "score", None) is None
        assert find_run(db, dataset, identity, "val_seen", "score", 1) is None
    finally:
        db.close()

    def expected(key, corrected):
        corruption = next((k for k in truth.corruptions(key[0]) if k.key == key), None)
        return fixes[key] if corrected and key in fixes else corruption.true_text if corruption else \
            dataset.captions.caption(*key).global_cap

    corrupted = {k.key for scan in dataset.scans() for k in truth.corruptions(scan)}
    assert any(key in corrupted for key, _ in read[result["run_b"]])  # the arm walked past corrupted views
    for r, captions in read.items():
        assert all(text == expected(key, r in (c, d)) for key, text in captions), r
    assert all(dict(read[r]).get(shown) == fixes[shown] for r in (c, d))  # the set's correction on top
    assert [configs[r].get("true_captions") for r in _arms(result)] == [True] * 5
    assert [configs[r].get("correction_set") for r in _arms(result)] == [None, "fix", "fix", None, None]
    assert result["captions"] == "true"
    text = loop_text(result, "val_unseen", "val_seen")
    assert f"run {run} vs run {result['run_b']} (val_unseen, true captions): " in text
    assert f"(val_unseen, true + corrected captions, run {run}'s model)" in text and "(val_seen, disjoint, true captions)" in text
    assert main(["loop", "--set", "fix", "--run", str(c), "--out", str(tmp_path / "again"), "--db", url]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: run {c} (the loop arm 'captions fixed') read captions other than the dataset's and not "
                          "eval --true-captions'") and not (tmp_path / "again").exists()


def test_the_loop_refuses_a_true_captions_run_whose_ledger_changed_since(setup, capsys, tmp_path):
    """A run of `eval --true-captions` on a world whose ledger was edited since (the dataset's
    fingerprint does not cover it): its arms would read other true captions than it read."""
    import shutil

    url, run, _ = _run_with_accepted_fixes(setup, tmp_path, capsys, "--true-captions", "--limit", "18")
    db = open_database(url)
    try:
        assert run_source(db, int(run)).config["caption_overrides"]  # it showed corrupted views, read restored
    finally:
        db.close()
    world = tmp_path / "world"
    shutil.copytree(setup["root"] / "world", world)
    for ledger in (world / "ledger").glob("*.json"):
        data = json.loads(ledger.read_text())
        for corruption in data["corruptions"]:
            corruption["true_text"] = "a plain white wall"
        ledger.write_text(json.dumps(data))
    out = tmp_path / "loop"
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(out), "--db", url, "--data", str(world)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: run {run} was made with eval --true-captions, but the world's ledger now gives") and not out.exists()


def test_the_loop_refuses_a_set_that_corrects_another_dataset_than_run_a_s(setup, capsys, tmp_path):
    """Set "fix" corrects views of the setup's world; a run made on another world cannot be
    looped over it: the loop would train on the set's paths, evaluate the run's, and report a
    corrections' effect (and training on the compared split) that was neither."""
    from core.procgen.world import WorldConfig, build_world

    url, _, _ = _run_with_accepted_fixes(setup, tmp_path, capsys)
    other = tmp_path / "other-world"
    build_world(other, WorldConfig(seed=7, scans=2, train_paths=2, val_seen_paths=1, val_unseen_paths=2))
    assert main(["eval", "--data", str(other), "--split", "val_unseen", "--policy", "lm", "--model", str(setup["root"] / "model"),
                 "--decode", "score", "--limit", "1", "--record", "--db", url, "--json"]) == 0
    run_b = json.loads(capsys.readouterr().out)["run"]
    assert main(["loop", "--set", "fix", "--run", str(run_b), "--out", str(tmp_path / "loop"), "--db", url, *_LOOP_ARMS]) == 2
    err = capsys.readouterr().err
    assert f"correction set 'fix' corrects views of {setup['root'] / 'world'}, not of run {run_b}'s dataset ({other})" in err
    assert "both must be one dataset's" in err and not (tmp_path / "loop").exists()


def test_the_loop_takes_a_moved_run_s_model_where_it_is_now_and_only_its_weights(setup, capsys, tmp_path):
    """Asked by a researcher: a run whose model folder moved since could not be looped (blame and
    sweep take --model DIR, the loop had none). ``loop --model DIR`` trains over and evaluates the
    model there, every arm storing it, when it holds the run's weights (its digest); a folder of
    other weights is refused naming both, and so is an --adapter for a run made without one."""
    import shutil

    from safetensors.torch import load_file, save_file

    made = tmp_path / "model"
    shutil.copytree(setup["root"] / "model", made)
    url, run, _ = _run_with_accepted_fixes(setup, tmp_path, capsys, model=made)
    moved = tmp_path / "elsewhere" / "model"
    moved.parent.mkdir()
    made.rename(moved)
    loop = ["loop", "--set", "fix", "--run", run, "--db", url, "--epochs", "1", "--allow-eval-splits"]
    assert main([*loop, "--out", str(tmp_path / "gone")]) == 2
    assert ("a folder that is no longer there (moved or deleted?): the loop finetunes run A's own model; pass --model DIR"
            in capsys.readouterr().err) and not (tmp_path / "gone").exists()
    other = tmp_path / "other"
    shutil.copytree(moved, other)
    tensors = load_file(other / "model.safetensors")
    name = sorted(tensors)[0]
    save_file({**tensors, name: tensors[name] + 1}, other / "model.safetensors", metadata={"format": "pt"})
    assert main([*loop, "--out", str(tmp_path / "refused"), "--model", str(other)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: {other} holds other weights than {made}, which made run {run}: the loop finetunes and compares run A's own "
        f"model; pass --model (and --adapter) folders holding run {run}'s weights")
    assert main([*loop, "--out", str(tmp_path / "refused"), "--model", str(moved), "--adapter", str(other)]) == 2
    assert capsys.readouterr().err.startswith(f"error: --adapter='{other}': no adapter for run {run}: it was made without one")
    assert main([*loop, "--out", str(tmp_path / "refused"), "--run", str(setup["lm_run"]), "--model", str(moved)]) == 2
    assert (f"error: run {setup['lm_run']} stored no weights digest (it was stored before runs kept one), so {moved} cannot "
            "be checked") in capsys.readouterr().err
    assert not (tmp_path / "refused").exists()
    out = tmp_path / "loop"
    assert main([*loop, "--out", str(out), "--model", str(moved), "--disjoint-split", "val_seen", "--limit", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert json.loads((out / "adapter" / "manifest.json").read_text())["config"]["base"] == str(moved)
    db = open_database(url)
    try:
        assert {run_source(db, r).model_path for r in (result["run_b"], *result["disjoint_runs"])} == {str(moved)}
    finally:
        db.close()


def test_the_loop_trains_a_moved_run_s_adapter_further_where_it_is_now(setup, capsys, tmp_path):
    """A run of BASE + ADAPTER whose adapter folder moved: the loop said its weights were "retrained
    in place, replaced or removed since"; it now says the adapter folder is gone, and with
    ``--adapter DIR`` trains the adapter there further (checked to be the run's by its digest)."""
    url, model, adapter, run = _adapter_run_with_an_accepted_fix(setup, tmp_path, capsys)
    moved = tmp_path / "moved-adapter"
    adapter.rename(moved)
    loop = ["loop", "--set", "fix", "--run", run, "--db", url, "--epochs", "1"]
    assert main([*loop, "--out", str(tmp_path / "gone")]) == 2
    assert capsys.readouterr().err.startswith(f"error: run {run} was made with the adapter in {adapter}, a folder that is "
                                              "no longer there (moved or deleted?)")
    out = tmp_path / "loop"
    assert main([*loop, "--out", str(out), "--adapter", str(moved), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["trained_further"] == str(moved)
    assert json.loads((out / "adapter" / "manifest.json").read_text())["continued_from"]["adapter"] == str(moved)


def test_a_loop_stopped_by_its_time_cap_says_so(setup, capsys, tmp_path):
    """Found running loop --epochs 3 --max-minutes 0.05 on real R2R: training stopped at the cap
    after 4 of its 9 planned optimizer steps (the adapter's manifest: stopped_early), and the loop
    said nothing of it, its only warning "only 4 optimizer step(s) ... raise --epochs", which
    would not help. The result now keeps the planned steps and the stop, and the warning names the
    cap to raise."""
    from app.commands.loop import loop_warnings

    url, run, _ = _run_with_accepted_fixes(setup, tmp_path, capsys)
    out = tmp_path / "loop"
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(out), "--db", url, "--epochs", "400",
                 "--max-minutes", "0.002", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    training = json.loads((out / "adapter" / "manifest.json").read_text())["training"]
    assert training["stopped_early"] and result["stopped_early"] is True
    assert result["train_planned_steps"] == training["planned_steps"] > result["train_steps"]
    assert loop_warnings(result, "val_unseen", None)[-1] == (
        f"warning: training stopped at --max-minutes 0.002 after {result['train_steps']} of {training['planned_steps']} "
        "planned optimizer step(s): the adapter is not what the loop was asked to train; raise --max-minutes")
    assert not any("raise --epochs" in w for w in loop_warnings(result, "val_unseen", None))
