"""``langnav blame`` / ``sweep`` / ``compare`` end to end: a generated world, a tiny real LM saved
as a checkpoint directory, its run stored in a real SQLite file; bad input → one error line,
exit 2, nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from app.commands.loop import summary_text as loop_text
from app.identity import policy_identity
from core.eval.significance import SHORT_NAMES, format_p
from core.world import Dataset
from storage import blame_reports, open_database, run_source, sweep_reports

pytest.importorskip("torch")


def _reports(url):
    db = open_database(url)
    try:
        return blame_reports(db), sweep_reports(db)
    finally:
        db.close()


def test_blame_stores_a_report_and_prints_the_summary(setup, capsys):
    assert setup["failures"] >= 1
    code = main(["blame", "--run", str(setup["lm_run"]), "--db", setup["url"], "--limit", "2", "--json",
                 "--rule", "hallway -> staircase"])
    assert code == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    summary = out["summary"]
    done = min(2, setup["failures"])
    assert summary["failures"] == setup["failures"] and summary["blamed"] + len(out["skipped"]) == done
    assert f"{done}/{done}" in captured.err  # the progress bar counted every blamed failure (it was closed before)
    assert "ledger" in summary  # a generated world: blame is scored against the ledger
    (report,), _ = _reports(setup["url"])
    assert report.id == out["report"] and report.config["rules"] == ["hallway -> staircase"]
    assert main(["blame", "--run", str(setup["lm_run"]), "--db", setup["url"]]) == 0  # every failure
    printed = capsys.readouterr().out
    assert "fixable by one caption edit" in printed and "ledger precision by what chose the blamed views: " in printed
    assert "culprits (corrupted captions whose restoration alone gives the teacher's choice): " in printed


def test_sweep_and_compare(setup, capsys):
    assert main(["sweep", "--run", str(setup["lm_run"]), "--db", setup["url"], "--rule", "truncate", "--limit", "4",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["slices"]["all"]["episodes"] == 4 and "after" in out["slices"]["all"]
    assert any(s.id == out["sweep"] for s in _reports(setup["url"])[1])
    assert main(["compare", "--run", str(setup["lm_run"]), "--run", str(setup["oracle_run"]), "--db", setup["url"], "--json"]) == 0
    comparison = json.loads(capsys.readouterr().out)
    assert comparison["shared"] == 18 and comparison["means_b"]["sr"] == 1.0
    assert comparison["rows"][0]["delta"]["sr"] >= comparison["rows"][-1]["delta"]["sr"]
    sr = comparison["significance"]["sr"]
    assert sr["discordant"] == [0, comparison["improved"]] and sr["ci"][0] <= sr["delta"] <= sr["ci"][1]
    assert main(["compare", "--run", str(setup["lm_run"]), "--run", str(setup["oracle_run"]), "--db", setup["url"]]) == 0
    lines = capsys.readouterr().out.splitlines()
    sr_line = next(line for line in lines if line.strip().startswith("SR "))
    assert (f"-> 100.0, {100 * sr['delta']:+.1f}, 95 % CI [{100 * sr['ci'][0]:+.1f}, {100 * sr['ci'][1]:+.1f}], "
            f"{SHORT_NAMES[sr['test']]} {format_p(sr['p_value'])}") in sr_line
    ne_line = next(line for line in lines if line.strip().startswith("NE "))
    assert f"-> {comparison['means_b']['ne']:.2f}, {comparison['significance']['ne']['delta']:+.2f}" in ne_line
    assert any(line.strip().startswith("SPL ") and "sign-flip p" in line for line in lines)
    assert any("differ by training seed" in line for line in lines)  # what the test does not cover, said


@pytest.mark.parametrize(("extra", "message"), [
    (["--rule", "hallway ->"], "nothing after '->'"),
    (["--rule", "drop-details", "--rule", " "], "rule 2 '': an empty --rule"),
    (["--kinds", "restore,teleport"], "--kinds"),
    (["--limit", "0"], "--limit"),
])
def test_bad_blame_input_is_one_error_line_and_writes_nothing(setup, capsys, extra, message):
    before = len(_reports(setup["url"])[0])
    assert main(["blame", "--run", str(setup["lm_run"]), "--db", setup["url"], *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0]
    assert len(_reports(setup["url"])[0]) == before


def test_runs_without_failures_other_datasets_and_unknown_runs(setup, capsys, r2r_dir):
    before = len(_reports(setup["url"])[0])
    cases = [
        (["blame", "--run", str(setup["oracle_run"])], "has no failed episode"),
        (["blame", "--run", str(setup["lm_run"]), "--data", str(r2r_dir)], "was made on another dataset"),
        (["blame", "--run", "999"], "unknown run 999 in this database (it holds runs "),
        (["sweep", "--run", str(setup["lm_run"])], "at least one rule"),
        (["sweep", "--run", str(setup["oracle_run"]), "--rule", "truncate"], "cannot re-decide"),
        (["compare", "--run", str(setup["lm_run"])], "exactly two runs"),
        (["compare", "--run", str(setup["lm_run"]), "--run", str(setup["lm_run"])], "compared with itself"),
    ]
    for argv, message in cases:
        assert main([*argv, "--db", setup["url"]]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and message in err, (argv, err)
    assert len(_reports(setup["url"])[0]) == before


def test_propose_then_the_loop_finetunes_re_evaluates_and_compares(setup, capsys, tmp_path, monkeypatch):
    from storage import create_set, list_runs, review_item, set_items, submit_set

    url, run = setup["url"], str(setup["lm_run"])
    assert main(["blame", "--run", run, "--db", url, "--propose", "fixes", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    proposed = payload["proposed"]
    if proposed:  # a generated world: the ledger says how many of the fixed views were captioned correctly
        assert 0 <= payload["ledger_contradicts"] <= len(proposed)
    if not proposed:
        pytest.skip("the untrained tiny LM found no single-edit fix to propose in this world")
    db = open_database(url)
    try:
        reasons = [item.edit.reason.rsplit(": ", 1)[-1] for item in set_items(db, "fixes")]
        kinds = {reason.removesuffix(" (unverified)") for reason in reasons}
        assert kinds and kinds <= {"restore", "rule", "rewrite"}  # never a swap or a neutral caption
        assert all(reason.endswith(" (unverified)") == (not reason.startswith("restore")) for reason in reasons)
        submit_set(db, "fixes")
        for item in set_items(db, "fixes"):
            review_item(db, "fixes", item.edit.id, "accepted", "tester")
        runs_before = len(list_runs(db))
    finally:
        db.close()
    db = open_database(url)
    try:
        create_set(db, "nothing-accepted", "tester")
    finally:
        db.close()
    empty = tmp_path / "empty"
    assert main(["loop", "--set", "nothing-accepted", "--run", run, "--db", url, "--out", str(empty)]) == 2
    assert "has no submitted and accepted items" in capsys.readouterr().err and not empty.exists()
    out = tmp_path / "loop2"
    assert main(["loop", "--set", "fixes", "--run", run, "--db", url, "--out", str(out)]) == 2
    assert "--allow-eval-splits" in capsys.readouterr().err  # the fixes lie on val_unseen paths only
    assert not out.exists()  # the refused loop leaves no half-made export, nor an empty --out, behind
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "notes.txt").write_text("mine")
    assert main(["loop", "--set", "fixes", "--run", run, "--db", url, "--out", str(tmp_path / "taken")]) == 2
    assert "a new or empty directory" in capsys.readouterr().err and (tmp_path / "taken" / "notes.txt").is_file()
    monkeypatch.chdir(tmp_path)  # a relative --out: the runs still store the adapter's absolute path
    assert main(["loop", "--set", "fixes", "--run", run, "--db", url, "--out", "loop2",
                 "--allow-eval-splits", "--epochs", "1", "--disjoint-split", "val_seen", "--limit", "3", "--replay", "4",
                 "--corrected-captions", "--json"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert "loop: LoRA" in captured.err and "captions fixed + adapter" in captured.err  # progress of training and each evaluation
    assert (tmp_path / "loop2" / "adapter" / "adapter_config.json").is_file()
    trained = json.loads((tmp_path / "loop2" / "adapter" / "manifest.json").read_text())["data"]
    assert (result["replay_examples"], trained["replay_records"]) == (4, 4)
    assert trained["records"] == result["train_examples"] + 4 == trained["corrected_records"] + 4
    replayed = [json.loads(line) for line in (tmp_path / "loop2" / "export" / "replay.jsonl").read_text().splitlines()]
    assert {r["split"] for r in replayed} == {"train"}
    assert result["same_split"]["shared"] == 18 and result["disjoint"]["shared"] == 3
    db = open_database(url)
    try:
        runs = {r.id: r for r in list_runs(db)}
    finally:
        db.close()
    assert len(runs) == runs_before + 5 and runs[result["run_b"]].split == "val_unseen"
    assert result["adapter"] == str(out / "adapter")
    db = open_database(url)
    try:
        assert run_source(db, result["run_b"]).adapter == str(out / "adapter")
        assert run_source(db, result["run_b"]).model_path == str(Path(run_source(db, int(run)).model_path).resolve())
    finally:
        db.close()
    assert result["captions_fixed"]["shared"] == result["captions_fixed_adapter"]["shared"] == 18
    text = loop_text(result, "val_unseen", "val_seen").splitlines()  # what the command prints without --json
    assert sum(" SR " in line and " improved, " in line for line in text) == 4  # same split, two caption arms, disjoint
    assert f", {result['train_steps']} optimizer step(s), " in text[0]
    notes = [line for line in text if not line.startswith("warning: ")]
    assert "the adapter is one training run" in notes[-1]
    paths = result["trained_paths_on"]
    assert paths["val_unseen"] > 0 and paths["val_seen"] == 0  # the fixes lie on val_unseen paths (hence --allow-eval-splits)
    assert any(line.startswith(f"warning: the adapter was trained on {paths['val_unseen']} path(s) of val_unseen, "
                               "the split compared on") for line in text)
    assert ("warning: only" in " ".join(text)) == (result["train_steps"] < 20)
    from app.studio.callbacks import run_label

    assert run_label(runs[result["run_b"]]).endswith(f"· loop val_unseen · adapter trained on {paths['val_unseen']} of its paths")
    assert [runs[r].config["loop"] for r in result["disjoint_runs"]] == ["base disjoint", "loop disjoint"]
    _assert_runs_read_the_corrections(url, Dataset(setup["root"] / "world"), result)


def _assert_runs_read_the_corrections(url, dataset, result):
    """Runs C and D show every corrected view with its corrected caption; runs A and B with the original."""
    from storage import episode_steps, set_items
    from storage.browse import run_episodes

    db = open_database(url)
    try:
        corrected = {(i.edit.scan, i.edit.viewpoint, i.edit.view): i.edit.new_text for i in set_items(db, "fixes")}
        shown = {}
        for run in (result["run_a"], result["run_b"], *result["corrected_captions_runs"]):
            texts = []
            for episode in run_episodes(db, run):
                scan = dataset.episode("val_unseen", episode.instr_id)[0].scan
                texts += [(c["caption"], corrected[key]) for s in episode_steps(db, run, episode.instr_id)
                          for c in s["candidates"] if (key := (scan, s["viewpoint"], c["view"])) in corrected]
            shown[run] = texts
    finally:
        db.close()
    c, d = result["corrected_captions_runs"]
    assert shown[c] and all(caption == fixed for caption, fixed in shown[c] + shown[d])
    assert shown[result["run_a"]] and not any(caption == fixed for caption, fixed in shown[result["run_a"]] + shown[result["run_b"]])


def test_propose_skips_swaps_and_neutral_captions_for_the_best_correction_like_fix():
    from types import SimpleNamespace as NS

    from app.commands.blame import _fixes
    from core.counterfactual.edits import CandidateEdit

    def outcome(kind, text):
        return NS(edit=CandidateEdit(kind, ((("s", "v", 3), text),), f"{kind}: {text}"))

    ranked = [outcome("swap", "the other view's caption"), outcome("neutralise", "a view"), outcome("rewrite", "a kitchen")]
    blames = [NS(instr_id="1_0", step=2, search=NS(fixes=ranked)),
              NS(instr_id="2_0", step=1, search=NS(fixes=ranked[:2]))]  # only probes fix it: nothing proposed
    assert _fixes(blames) == [(("s", "v", 3), "a kitchen", "blame 1_0 step 2: rewrite (unverified)")]
    restored = [NS(instr_id="3_0", step=1, search=NS(fixes=[outcome("restore", "the true caption")]))]
    assert _fixes(restored) == [(("s", "v", 3), "the true caption", "blame 3_0 step 1: restore")]  # the ledger's truth


def test_the_proposal_line_counts_the_drafts_made_and_says_when_no_set_was_made():
    from types import SimpleNamespace as NS

    from app.commands.blame import proposal_text

    made = [NS(reason="blame 1_0 step 2: rewrite (unverified)"), NS(reason="blame 3_0 step 1: restore")]
    assert proposal_text("fixes", made, 5) == (
        "  proposed 2 correction edit(s) as drafts in set 'fixes'; 1 of them are rewrites fitted to the teacher's "
        "choice, marked '(unverified)' in their reason: check each against the view before accepting it")
    assert proposal_text("fixes", made[1:], 1) == "  proposed 1 correction edit(s) as drafts in set 'fixes'"
    assert proposal_text("set2", [], 0) == ("  proposed no edits: no failure's best fix is a caption correction (a swap "
                                            "or a neutral caption is never proposed); no set 'set2' was made")
    assert proposal_text("set2", [], 2) == ("  proposed no edits: the 2 view(s) the fixes touch already read the proposed "
                                            "text; no set 'set2' was made")
    assert proposal_text("S1", [], 7, set_exists=True).endswith("already read the proposed text; set 'S1' is unchanged")
    assert proposal_text("set3", [], 0, fixable=0) == ("  proposed no edits: the flip search found no caption edit that "
                                                       "flips any blamed failure's first wrong step; no set 'set3' was made")
    assert proposal_text("set3", [], 0, fixable=2).startswith("  proposed no edits: no failure's best fix is a caption correction")


def test_ledger_lines_follow_what_the_views_read():
    """A proposed fix contradicts the ledger where the view already reads its true caption (not
    merely where the ledger lists no corruption); a blame with no view reading a wrong caption (a
    run under --true-captions) says the ledger cannot score it instead of 'precision 0.0%'."""
    from app.commands.blame import _contradicted, summary_text
    from core.counterfactual.truth import Corruption, MappingTruth

    key, other = ("s", "v", 3), ("s", "v", 4)
    truth = MappingTruth({key: Corruption(key, "room_swap", "a kitchen", "a garage")})
    assert _contradicted(truth, {key: "a garage", other: "a sofa"}) == 1  # other: truthful, a fix makes it wrong
    assert _contradicted(truth, {key: "a kitchen"}) == 1  # already reads its true text (a correction, or true captions)
    assert _contradicted(None, {key: "a garage"}) is None
    summary = {"blamed": 1, "failures": 1, "fixable": 0, "fixable_share": 0.0, "fixable_without_truth": 0,
               "fixable_without_truth_share": 0.0, "rerollout_success": 0, "rerollout_success_share": 0.0,
               "edits_tried": 3, "search_seconds": 0.1, "fix_kinds": {}, "top_words": [], "top_rooms": [],
               "ledger": {"corrupted_views": 0, "precision": 0.0, "base_rate": 0.0, "recall": None, "hits": 0,
                          "blamed_views": 1, "by_basis": {}, "culprits": {}}}
    text = summary_text(1, 1, summary)
    assert "blame cannot be scored against it" in text and "precision" not in text


def _adapter_run_with_an_accepted_fix(setup, tmp_path, capsys) -> tuple[str, Path, Path, str]:
    """A copy of the setup's database with a run of its model + a LoRA adapter trained on the
    world's train split (``tmp_path/adapter``), and set "fix" holding one submitted and accepted
    correction of a view on a train path: (url, model, adapter, run id)."""
    import shutil

    from core.training.demonstrations import demonstrations
    from core.training.recipe import train_from_records
    from core.training.trainer import TrainConfig
    from core.world.simulator import Simulator
    from storage import add_items, create_set, record_edit, review_item, submit_set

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
        create_set(db, "fix", "ann")
        add_items(db, "fix", [edit.id])
        submit_set(db, "fix")
        review_item(db, "fix", edit.id, "accepted", "bob")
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
                                      str(out / "adapter"), "--split", "val_unseen", "--decode", "score", "--db", url])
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


def test_the_held_out_warning_points_at_the_disjoint_split_when_one_was_given():
    from app.commands.loop import loop_warnings

    result = {"trained_paths_on": {"val_unseen": 2, "val_seen": 0}, "train_steps": 50}
    assert loop_warnings(result, "val_unseen", None) == [
        "warning: the adapter was trained on 2 path(s) of val_unseen, the split compared on: its gains there are not "
        "held-out results (compare on another split with --disjoint-split)"]
    assert loop_warnings(result, "val_unseen", "val_seen")[0].endswith(
        "not held-out results (the val_seen comparison (--disjoint-split) is the held-out one)")
    touched = {"trained_paths_on": {"val_unseen": 2, "val_seen": 1}, "train_steps": 50}
    assert loop_warnings(touched, "val_unseen", "val_seen")[1].endswith(
        "(choose a --disjoint-split whose paths the corrections do not touch)")


def _run_with_accepted_fixes(setup, tmp_path, capsys, *eval_flags: str) -> tuple[str, str, tuple]:
    """A copy of the setup's database with run A: the setup's model (score decode) on val_unseen's
    first 3 instructions, made with ``eval_flags``; set "fix" holds two accepted corrections, one of
    a view on a train path and one of the first view run A showed: (url, run id, that view)."""
    import shutil

    from core.world.simulator import Simulator
    from storage import add_items, create_set, episode_steps, record_edit, review_item, submit_set
    from storage.browse import run_episodes

    url = f"sqlite:///{tmp_path / 'studio.db'}"
    shutil.copy(setup["root"] / "studio.db", tmp_path / "studio.db")
    dataset = Dataset(setup["root"] / "world")
    assert main(["eval", "--data", str(dataset.root), "--split", "val_unseen", "--policy", "lm", "--model",
                 str(setup["root"] / "model"), "--decode", "score", "--limit", "3", *eval_flags, "--record", "--db", url,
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
        create_set(db, "fix", "ann")
        add_items(db, "fix", [e.id for e in edits])
        submit_set(db, "fix")
        for e in edits:
            review_item(db, "fix", e.id, "accepted", "bob")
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
