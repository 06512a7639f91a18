"""``langnav eval --record`` stores the run (with every step's decision) where `langnav blame`,
`langnav compare` and the studio find it."""

from __future__ import annotations

import json

from app.cli import main
from storage.database import open_database
from storage.runs import episode_steps, list_runs
from tests.open_files import assert_none_open_under


def test_eval_record_stores_the_run_and_its_decisions(synthetic_world, capsys, tmp_path):
    url = f"sqlite:///{tmp_path / 'studio.db'}"
    argv = ["eval", "--data", str(synthetic_world.root), "--policy", "random", "--seed", "3", "--record", "--db", url, "--json"]
    assert main(argv) == 0
    payload = json.loads(capsys.readouterr().out)
    assert not (tmp_path / "studio.db-wal").exists()  # the database was closed: its write-ahead log folded back in
    with open_database(url) as db:
        runs = list_runs(db)
        steps = episode_steps(db, payload["run"], "1_0")
    assert [r.id for r in runs] == [payload["run"]]
    assert steps and all("teacher_choice" in s for s in steps)


def test_eval_without_record_writes_no_database(synthetic_world, capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("LANGNAV_HOME", str(tmp_path / "home"))
    assert main(["eval", "--data", str(synthetic_world.root), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["run"] is None
    assert not (tmp_path / "home" / "studio.db").exists()


def test_compare_two_recorded_runs(synthetic_world, capsys, tmp_path):
    url = f"sqlite:///{tmp_path / 'studio.db'}"
    ids = []
    for policy in ("random", "shortest"):
        assert main(["eval", "--data", str(synthetic_world.root), "--policy", policy, "--record", "--db", url, "--json"]) == 0
        ids.append(json.loads(capsys.readouterr().out)["run"])
    assert main(["compare", "--run", str(ids[0]), "--run", str(ids[1]), "--db", url, "--json"]) == 0
    comparison = json.loads(capsys.readouterr().out)
    assert comparison["means_b"]["sr"] == 1.0 and comparison["delta"]["sr"] == 1.0 - comparison["means_a"]["sr"]
    assert comparison["improved"] == sum(1 for row in comparison["rows"] if row["delta"]["sr"] > 0)
    assert comparison["significance"]["sr"]["discordant"] == [0, comparison["improved"]]  # shortest never fails


def test_a_bad_record_database_fails_before_the_evaluation(synthetic_world, capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="utf-8")
    out = tmp_path / "results.json"
    argv = ["eval", "--data", str(synthetic_world.root), "--policy", "random", "--out", str(out), "--record",
            "--db", f"sqlite:///{blocker}/inside/studio.db"]
    assert main(argv) == 2
    assert "cannot open the database" in capsys.readouterr().err
    assert not out.exists()  # refused before any rollout, not after the whole evaluation
    assert main([*argv[:-1], "mysql://someone@host/db"]) == 2
    assert "a database this install can reach" in capsys.readouterr().err
    for memory in ("sqlite://", "sqlite:///:memory:", "sqlite:///file::memory:?uri=true"):
        assert main([*argv[:-1], memory]) == 2  # it printed "stored as run 1", and the run was gone at exit
        assert "an in-memory database is gone when this command exits" in capsys.readouterr().err and not out.exists()


def test_eval_says_how_many_answers_matched_nothing_and_how_many_prompts_were_cut():
    from types import SimpleNamespace

    from app.commands.eval import reading_summary, reading_text

    def rollout(*details):
        return SimpleNamespace(steps=[SimpleNamespace(details=d) for d in details])

    rollouts = [rollout({"greedy_kind": "move", "truncated_tokens": 0}, {"greedy_kind": "unmatched", "truncated_tokens": 12}),
                rollout({"greedy_kind": "unmatched", "truncated_tokens": 40}, {"greedy_kind": "stop"})]
    reading = reading_summary(rollouts)
    assert reading == {"decisions": 4, "unmatched": 2, "unmatched_drove": 2, "truncated": 2, "truncated_tokens_max": 40}
    text = reading_text(reading)
    assert "unmatched: 2 of 4 greedy answers matched no offered caption (executed as Stop" in text
    scored = reading_text(reading_summary([rollout({"greedy_kind": "unmatched", "mode": "score"}, {"greedy_kind": "move"})]))
    assert "unmatched: 1 of 2 greedy answers matched no offered caption (not used: this run decides by the scored" in scored
    assert "executed as Stop" not in scored  # a score-decoded run moved by its scores
    assert "warning: 2 of 4 prompts were longer than the model's context" in text and "up to 40 tokens" in text
    assert reading_text(reading_summary([rollout({}, {})])) == ""  # a baseline: nothing to say


def test_an_error_with_json_is_also_one_json_object_on_stdout(synthetic_world, capsys):
    assert main(["eval", "--data", str(synthetic_world.root), "--split", "nope", "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("error: ") and json.loads(captured.out) == {"error": captured.err[7:].strip(), "exit": 2}
    assert main(["eval", "--data", str(synthetic_world.root), "--split", "nope"]) == 2
    assert capsys.readouterr().out == ""  # without --json stdout stays empty


def test_commands_that_read_recorded_work_refuse_a_database_file_that_is_not_there(synthetic_world, capsys, tmp_path):
    """A typo'd file name in an existing folder names the path and creates no empty database
    (which then reported "unknown run 1"); writers such as ``eval --record`` still create one."""
    url = f"sqlite:///{tmp_path / 'stuido.db'}"
    data = ["--data", str(synthetic_world.root)]
    for argv in (["export", "--set", "fixes", "--out", str(tmp_path / "out")], ["review", "--set", "fixes", "--submit"],
                 ["compare", "--run", "1", "--run", "2"], ["blame", "--run", "1", *data], ["sweep", "--run", "1", *data, "--rule", "hallway -> staircase"]):
        assert main([*argv, "--db", url]) == 2, argv
        err = capsys.readouterr().err
        assert f"{tmp_path / 'stuido.db'} does not exist; check the path" in err and "unknown" not in err, (argv, err)
        assert not (tmp_path / "stuido.db").exists() and not (tmp_path / "out").exists(), argv
    (tmp_path / "empty.db").touch()  # an empty file is no database either (SQLite would quietly make it one)
    assert main(["review", "--set", "fixes", "--db", f"sqlite:///{tmp_path / 'empty.db'}"]) == 2
    assert "empty.db is an empty file; check the path" in capsys.readouterr().err
    assert (tmp_path / "empty.db").stat().st_size == 0
    assert main(["import", str(tmp_path / "nowhere" / "records.jsonl"), "--db", url]) == 2  # the file first, then the db
    assert "records file not found" in capsys.readouterr().err and not (tmp_path / "stuido.db").exists()
    assert main(["eval", *data, "--policy", "random", "--record", "--db", url, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["run"] == 1
    assert main(["review", "--set", "fixes", "--db", url]) == 2  # the database is there now: the set is what is missing
    assert "unknown correction set 'fixes'" in capsys.readouterr().err


def test_an_out_path_that_cannot_be_written_fails_before_the_evaluation(synthetic_world, capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="utf-8")
    argv = ["eval", "--data", str(synthetic_world.root), "--policy", "random", "--out", str(blocker / "results.json")]
    assert main(argv) == 2
    assert f"--out='{blocker / 'results.json'}': a results file this user can write ({blocker} is not a writable folder)" \
        in capsys.readouterr().err


def test_an_existing_results_file_is_kept_unless_overwrite(synthetic_world, capsys, tmp_path):
    """``eval --out`` over an earlier results file replaced it silently (a long LM run's results lost to
    a re-used name); now it is refused before the evaluation, the file untouched, and --overwrite
    replaces it."""
    out = tmp_path / "results.json"
    out.write_text("[]", encoding="utf-8")
    argv = ["eval", "--data", str(synthetic_world.root), "--policy", "random", "--out", str(out)]
    assert main(argv) == 2
    assert f"--out='{out}': a new file (it exists: an earlier results file? pass --overwrite to replace it)" \
        in capsys.readouterr().err
    assert out.read_text(encoding="utf-8") == "[]"
    assert main([*argv, "--overwrite"]) == 0
    assert out.read_text(encoding="utf-8") != "[]"


def test_an_evaluation_that_fails_leaves_no_new_database_behind(synthetic_world, capsys, tmp_path):
    """A caption file found broken half-way through ``eval --record``: the new, empty database it
    made before the evaluation is removed again (an existing one is kept)."""
    import json

    path = synthetic_world.root / synthetic_world.captions_file
    captions = json.loads(path.read_text(encoding="utf-8"))
    captions["b"].pop("7")  # met only when an episode reaches b
    path.write_text(json.dumps(captions), encoding="utf-8")
    argv = ["eval", "--data", str(synthetic_world.root), "--split", "val_seen", "--record"]
    folder = tmp_path / "dbs"
    folder.mkdir()
    assert main([*argv, "--db", f"sqlite:///{folder / 'new.db'}"]) == 2
    assert "b.7: missing view" in capsys.readouterr().err
    assert sorted(p.name for p in folder.iterdir()) == []  # nor its -wal and -shm
    assert_none_open_under(folder)  # closed before it was removed, not held open as a deleted file
    kept = open_database(f"sqlite:///{folder / 'kept.db'}")
    kept.close()
    assert main([*argv, "--db", f"sqlite:///{folder / 'kept.db'}"]) == 2
    assert (folder / "kept.db").is_file()
    assert_none_open_under(folder)  # the failed command closed the database it kept


def test_a_db_that_is_a_plain_path_names_the_flag_and_the_url_to_give(synthetic_world, capsys, tmp_path):
    """The library's "database URL" error reads as the flag the user typed, with the URL to use."""
    plain = str(tmp_path / "x.db")
    for argv in (["eval", "--data", str(synthetic_world.root), "--policy", "random", "--record"], ["review", "--set", "fixes"]):
        assert main([*argv, "--db", plain]) == 2
        err = capsys.readouterr().err
        assert err == f"error: --db='{plain}': a SQLAlchemy URL, not a file path; give sqlite:///{plain}\n", (argv, err)
    assert not (tmp_path / "x.db").exists()


def test_an_instr_id_longer_than_its_column_fails_before_the_evaluation(synthetic_world, capsys, tmp_path):
    """A 300-character instr_id (path_id of 298 digits) was stored by SQLite and refused by
    PostgreSQL half way through the write, after the whole evaluation; now it is one error line
    naming the file and the entry, before any rollout, and no database file is left."""
    episodes = synthetic_world.load("annotations/R2R_val_seen.json")
    episodes[0]["path_id"] = int("9" * 298)
    synthetic_world.save("annotations/R2R_val_seen.json", episodes)
    out, db = tmp_path / "results.json", tmp_path / "studio.db"
    argv = ["eval", "--data", str(synthetic_world.root), "--policy", "shortest", "--out", str(out), "--record",
            "--db", f"sqlite:///{db}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {synthetic_world.root / 'annotations' / 'R2R_val_seen.json'}: [0].path_id: the instr_id ")
    assert "is 300 characters, longer than the 64 the database's episode_results.instr_id holds" in err
    assert not out.exists() and not db.exists()
