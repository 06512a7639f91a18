"""``langnav blame`` / ``sweep`` / ``compare`` end to end: a generated world, a tiny real LM saved
as a checkpoint directory, its run stored in a real SQLite file; bad input → one error line,
exit 2, nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from app.commands.loop import summary_text as loop_text
from core.eval.significance import SHORT_NAMES, format_p
from core.world import Dataset
from storage import blame_report, blame_reports, open_database, run_source, sweep_reports
from tests.counterfactual.conftest import imported_run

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
    db = open_database(setup["url"])
    try:  # each blamed episode's result, as stored (what the studio shows), not the summary alone
        assert out["episodes"] == list(blame_report(db, report.id).episodes) and len(out["episodes"]) == summary["blamed"]
    finally:
        db.close()
    for episode in out["episodes"]:
        assert {"instr_id", "step", "blamed", "fixable", "best_edit", "rerollout_success", "search"} <= set(episode)
    assert main(["blame", "--run", str(setup["lm_run"]), "--db", setup["url"]]) == 0  # every failure
    printed = capsys.readouterr().out
    assert "fixable by one edit at the first wrong step (a caption correction" in printed and "ledger precision by what chose the blamed views: " in printed
    assert "only an edit that gives the teacher's choice is re-rolled)" in printed  # not a flip elsewhere that may succeed
    assert "culprits (corrupted captions whose restoration alone gives the teacher's choice): " in printed


def test_sweep_and_compare(setup, capsys):
    import torch

    previous = torch.get_num_threads()
    try:  # --threads as eval's (blame and sweep had none: a large model decided on torch's default)
        assert main(["sweep", "--run", str(setup["lm_run"]), "--db", setup["url"], "--rule", "truncate", "--limit", "4",
                     "--threads", "2", "--json"]) == 0
        assert torch.get_num_threads() == 2  # the tiny model's own rule would be 1
    finally:
        torch.set_num_threads(previous)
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
    (["--threads", "0"], "--threads=0: at least 1 CPU thread"),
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


def test_a_run_whose_model_folder_is_gone_is_said_so(setup, capsys, tmp_path):
    """A run of a model since moved or deleted: blame and sweep said it "cannot re-decide a step;
    ... or blame an LM run" and the loop "not a model directory: the loop finetunes an LM run",
    as if it were a baseline's; each now says the folder is no longer there."""
    from core.eval import score_rollouts
    from storage import ModelInfo, record_run, run_rollouts

    gone = tmp_path / "moved-model"
    db = open_database(setup["url"])
    try:
        dataset = Dataset(setup["root"] / "world")
        rollouts = run_rollouts(db, setup["lm_run"])
        run = record_run(db, dataset, ModelInfo("tiny", str(gone)), "val_unseen", "score", rollouts,
                         score_rollouts(dataset, "val_unseen", rollouts)[0])
    finally:
        db.close()
    folder = f"run {run} was made by the model in {gone}, a folder that is no longer there (moved or deleted?)"
    for argv, then in ((["blame", "--run", str(run)], "; pass --model DIR (a causal LM directory: the run's weights"),
                       (["sweep", "--run", str(run), "--rule", "truncate"], "; pass --model DIR"),
                       (["loop", "--set", "any", "--run", str(run), "--out", str(tmp_path / "loop")],
                        ": the loop finetunes run A's own model")):
        assert main([*argv, "--db", setup["url"]]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"error: {folder}{then}") and err.count("\n") == 0, err
    assert main(["sweep", "--run", str(setup["oracle_run"]), "--rule", "truncate", "--db", setup["url"]]) == 2
    assert "was made by 'shortest', which cannot re-decide a step; pass --model DIR (a causal LM directory) or blame an LM run" \
        in capsys.readouterr().err


def test_propose_then_the_loop_finetunes_re_evaluates_and_compares(setup, capsys, tmp_path, monkeypatch):
    from storage import create_set, list_runs, review_item, set_items, submit_set

    url, run = setup["url"], str(setup["lm_run"])
    assert main(["blame", "--run", run, "--db", url, "--propose", "fixes", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    proposed, merges = payload["proposed"], payload["proposal"]  # how the failures' fixes became one proposal
    assert merges["views"] == merges["fixes"] - merges["merged"] >= len(proposed)
    assert all(c["kept"]["text"] != d["text"] for c in merges["conflicts"] for d in c["dropped"])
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
    from app.studio.run_labels import run_label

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
    assert _fixes(blames) == [(("s", "v", 3), "a kitchen", "blame 1_0 step 2: rewrite (unverified)", "1_0", 2)]
    restored = [NS(instr_id="3_0", step=1, search=NS(fixes=[outcome("restore", "the true caption")]))]
    assert _fixes(restored) == [(("s", "v", 3), "the true caption", "blame 3_0 step 1: restore", "3_0", 1)]  # the ledger's truth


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


def test_a_sweep_whose_rules_change_no_prompt_says_so(setup, capsys):
    """Found running sweep --rule 'zebra -> horse' on real R2R: a table of 0/15 flips and SR
    unchanged, every episode re-rolled, and nothing saying the rule matched no caption the run's
    decisions read, which a researcher reads as "the rewrite makes no difference". Each slice now
    counts the decisions whose prompt the rules changed (``changed``), and the output says when
    none did."""
    args = ["sweep", "--run", str(setup["lm_run"]), "--db", setup["url"], "--limit", "2", "--no-rerollout"]
    assert main([*args, "--rule", "zebra -> horse", "--json"]) == 0
    slices = json.loads(capsys.readouterr().out)["slices"]
    assert slices["all"]["changed"] == 0 and slices["all"]["decisions"] > 0
    assert main([*args, "--rule", "zebra -> horse"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        f"note: the rules changed none of the {slices['all']['decisions']} recorded decisions' prompts (they match no caption "
        "these episodes read; a rule matches whole words, in any case), so nothing could flip")
    assert main([*args, "--rule", "truncate", "--json"]) == 0
    changed = json.loads(capsys.readouterr().out)["slices"]["all"]
    assert 0 < changed["changed"] <= changed["decisions"] and changed["flips"] <= changed["changed"]


def test_blame_and_sweep_of_an_imported_run_see_every_step_of_its_episodes(setup, capsys, tmp_path):
    """Found running export, import into a second database, then blame and sweep of the imported
    run on real R2R: an imported episode keeps only its records' decisions (here step 2 of 3), so
    blame stopped with 'episode 711_1 has steps 1..1, not 2' and sweep re-decided its stored
    step 2 as if it were step 1 (the first panorama) and counted one decision. The steps an
    imported episode lacks are now rebuilt from its trajectory (as the export rebuilds them)."""
    from storage import episode_steps

    target, imported, episode = imported_run(
        setup, tmp_path, capsys, lambda episodes: next(e for e in episodes if e.n_steps >= 3 and not e.success), step_index=1)
    db = open_database(target)
    try:
        assert len(episode_steps(db, imported, episode.instr_id)) == 1  # only the record's decision is stored
    finally:
        db.close()
    assert main(["sweep", "--run", str(imported), "--db", target, "--rule", "truncate", "--no-rerollout", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["slices"]["all"]["decisions"] == episode.n_steps  # it was 1
    assert main(["blame", "--run", str(imported), "--db", target, "--json"]) == 0, capsys.readouterr().err
    blamed = json.loads(capsys.readouterr().out)["episodes"]
    assert [b["instr_id"] for b in blamed] == [episode.instr_id]
