"""``langnav studio``: evaluate once and reuse, bad arguments as one ``error:`` line, and a real
served process (127.0.0.1 only, basic auth) started from the command line."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from app.cli import main
from app.commands.studio import parse_auth, parse_logins, prepare
from core.errors import ConfigError
from storage.database import open_database
from storage.runs import list_runs
from tests.open_files import assert_none_open_under
from tests.storage.conftest import pg_server  # noqa: F401  (the throwaway PostgreSQL server; skips without one)
from tests.studio.conftest import free_port, stop_client

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def model_dir(tiny_lm, tmp_path_factory) -> Path:
    """The tiny LM saved as a Hugging Face directory (safetensors + tokenizer)."""
    root = tmp_path_factory.mktemp("tiny-model")
    tiny_lm.model.save_pretrained(root, safe_serialization=True)
    tiny_lm.tokenizer.save_pretrained(root)
    return root


@pytest.fixture(autouse=True)
def _home(tmp_path, monkeypatch):
    """Every test gets its own LANGNAV_HOME (caches and exports are written there)."""
    monkeypatch.setenv("LANGNAV_HOME", str(tmp_path / "home"))
    monkeypatch.delenv("LANGNAV_DATA", raising=False)


@pytest.fixture(autouse=True)
def _no_database_outlives_its_test(tmp_path):
    """After each test (and every other fixture's teardown) no file of its ``tmp_path`` is still
    open: every database it opened, itself or by `prepare`, was closed."""
    yield
    assert_none_open_under(tmp_path)


@pytest.fixture
def prepared():
    """`prepare`, whose configs' databases are closed when the test ends, passed or failed."""
    made = []

    def run(args: argparse.Namespace):
        config, launch = prepare(args)
        made.append(config)
        return config, launch

    yield run
    for config in made:
        config.database.close()


def _args(**overrides) -> argparse.Namespace:
    """`prepare`'s arguments as the parser gives them, on a free port (`prepare` refuses a port
    another server holds, and the default 7860 may be taken by a studio running on the machine)."""
    values = dict(data=None, model=None, adapter=None, db=None, host="127.0.0.1", port=free_port(), auth=None,
                  split=None, limit=None, decode="score", images_dir=None, author="local", dtype=None,
                  max_steps=15, threads=None, device=None)
    values.update(overrides)
    return argparse.Namespace(**values)


def test_prepare_evaluates_once_then_reuses_the_run(prepared, studio_world, model_dir, tmp_path, capsys):
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    args = _args(data=str(studio_world.root), model=model_dir, db=url, split="val_seen")
    config, launch = prepared(args)
    assert "evaluated now" in capsys.readouterr().err
    assert launch["server_name"] == "127.0.0.1" and launch["auth"] is None
    again, _ = prepared(args)
    assert "reused" in capsys.readouterr().err
    with open_database(url) as db:
        runs = list_runs(db)
    assert len(runs) == 1 and runs[0].split == "val_seen" and runs[0].decode == "score"
    assert runs[0].metrics["count"] == len(studio_world.dataset().instructions("val_seen"))
    assert config.author == "local" and config.launch_run == runs[0].id  # Browse opens on the run the studio reported
    limited, _ = prepared(_args(data=str(studio_world.root), model=model_dir, db=url, split="val_seen", limit=2, author=" ann "))
    assert limited.author == "ann"  # without logins, edits are logged under --author
    with open_database(url) as db:
        assert len(list_runs(db)) == 2  # another limit is another run


def test_a_studio_on_postgresql_without_auth_or_author_warns_whose_name_its_edits_get(prepared, studio_world, model_dir,
                                                                                    pg_server, tmp_path, capsys):
    """Two studios started without --auth and --author on one shared database both logged every
    edit as 'local', unannounced: on a database others can share (not SQLite) the launch says so
    and how to name yourself; with --author or logins, or on SQLite, it says nothing."""
    url = pg_server.create_database()
    config, _ = prepared(_args(data=str(studio_world.root), model=model_dir, db=url, split="val_seen", author=None))
    warning = ("studio: warning: no --auth and no --author: edits on this shared postgresql database are logged as 'local', "
               "as every other studio started so logs them; name yourself with --author NAME (or give logins with --auth USER:PASS)")
    assert warning in capsys.readouterr().err.splitlines() and config.author == "local"
    sqlite = f"sqlite:///{tmp_path / 'own.db'}"
    for named in ({"author": "ann"}, {"author": None, "auth": ["ann:pw"]}, {"author": None, "db": sqlite}):
        again, _ = prepared(_args(data=str(studio_world.root), model=model_dir, split="val_seen", **{"db": url, **named}))
        assert "no --auth and no --author" not in capsys.readouterr().err


def test_a_limit_past_the_split_says_the_studio_shows_all_of_it(prepared, studio_world, model_dir, tmp_path, capsys):
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    count = len(studio_world.dataset().instructions("val_seen"))
    config, _ = prepared(_args(data=str(studio_world.root), model=model_dir, db=url, split="val_seen", limit=count + 90))
    assert f"studio: note: --limit {count + 90} is past val_seen's {count} instructions: all of them\n" in capsys.readouterr().err


def test_a_launch_with_max_steps_opens_the_capped_run_eval_stored(prepared, studio_world, model_dir, tmp_path, capsys):
    """helper-50's find with a 7B model (minutes per decision): the studio re-evaluated the split
    under the default 15 steps although `eval --max-steps 2 --record` had stored that run, and had
    no way to ask for the capped one."""
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    assert main(["eval", "--data", str(studio_world.root), "--split", "val_seen", "--policy", "lm", "--model",
                 str(model_dir), "--decode", "score", "--limit", "2", "--max-steps", "2", "--record", "--db", url,
                 "--json"]) == 0
    capped = json.loads(capsys.readouterr().out)["run"]
    config, _ = prepared(_args(data=str(studio_world.root), model=model_dir, db=url, split="val_seen", limit=2, max_steps=2))
    assert f"run {capped} (reused" in capsys.readouterr().err and config.launch_run == capped
    plain, _ = prepared(_args(data=str(studio_world.root), model=model_dir, db=url, split="val_seen", limit=2))
    assert "evaluated now" in capsys.readouterr().err and plain.launch_run != capped
    again, _ = prepared(_args(data=str(studio_world.root), model=model_dir, db=url, split="val_seen", limit=2, max_steps=2))
    assert again.launch_run == capped  # the plain run is not taken for the capped one either
    with pytest.raises(ConfigError, match="--max-steps"):
        prepared(_args(data=str(studio_world.root), model=model_dir, db=url, max_steps=0))


def test_the_shipped_model_on_real_data_is_introduced_as_the_sim_to_real_gap(prepared, r2r_dir, studio_world, model_dir,
                                                                              tmp_path, capsys):
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    prepared(_args(data=str(r2r_dir), db=url, split="val_seen", limit=1))
    assert "the shipped model knows only the procedural world; on real data it fails" in capsys.readouterr().err
    prepared(_args(data=str(studio_world.root), model=model_dir, db=url, split="val_seen"))  # a model of one's own
    assert "the shipped model" not in capsys.readouterr().err
    copy = tmp_path / "copied-model"
    shutil.copytree(REPO / "assets" / "default_model", copy)  # the shipped weights under another name: still told
    prepared(_args(data=str(r2r_dir), model=copy, db=url, split="val_seen", limit=1))
    assert "the shipped model knows only the procedural world" in capsys.readouterr().err


def test_bad_arguments_are_one_error_line(studio_world, model_dir, tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'bad.db'}"
    free = ["--port", str(free_port())]  # each refusal is its own, not 7860 being taken on this machine
    cases = [
        (["studio", *free, "--data", str(tmp_path / "nowhere"), "--db", db], "dataset directory not found"),
        (["studio", *free, "--data", str(studio_world.root), "--db", db, "--auth", "alice"], "--auth"),
        (["studio", *free, "--data", str(studio_world.root), "--db", db, "--split", "val_unseen", "--model", str(model_dir)],
         "--split='val_unseen'"),
        (["studio", *free, "--data", str(studio_world.root), "--db", db, "--model", str(tmp_path)], "config.json"),
        (["studio", *free, "--data", str(studio_world.root), "--db", db, "--limit", "0"], "--limit"),
        (["studio", *free, "--data", str(studio_world.root), "--db", db, "--threads", "0"], "--threads=0: at least 1 CPU thread"),
        (["studio", *free, "--data", str(studio_world.root), "--db", db, "--images-dir", str(tmp_path / "no-pics")],
         "image directory not found"),
    ]
    held = socket.create_server(("127.0.0.1", 0))  # a port another server holds
    busy = held.getsockname()[1]
    cases.append((["studio", *free, "--data", str(studio_world.root), "--db", db, "--port", str(busy)], f"--port={busy}: a free port"))
    try:
        for argv, expected in cases:
            assert main(argv) == 2, argv
            err = capsys.readouterr().err.strip().splitlines()
            assert err[-1].startswith("error: ") and expected in err[-1], (argv, err[-1])
    finally:
        held.close()
    empty = tmp_path / "empty_split"
    shutil.copytree(studio_world.root, empty)
    (empty / "annotations" / "R2R_val_seen.json").write_text("[]", encoding="utf-8")
    no_weights = tmp_path / "adapter"
    no_weights.mkdir()
    (no_weights / "adapter_config.json").write_text("{}", encoding="utf-8")
    bigger = tmp_path / "bigger_vocab"
    shutil.copytree(model_dir, bigger)
    config = json.loads((bigger / "config.json").read_text())
    (bigger / "config.json").write_text(json.dumps({**config, "vocab_size": 8}))
    for argv, expected in [
        (["studio", *free, "--data", str(empty), "--db", db, "--split", "val_seen"], "R2R_val_seen.json: no episodes"),
        (["studio", *free, "--data", str(studio_world.root), "--db", db, "--adapter", str(no_weights)], "no adapter weights"),
        (["studio", *free, "--data", str(studio_world.root), "--db", db, "--model", str(bigger)], "does not match the weights"),
    ]:  # the last is found only when the weights load: the database made for it is removed again
        assert main(argv) == 2, argv
        assert expected in capsys.readouterr().err.strip().splitlines()[-1], argv
    assert not (tmp_path / "bad.db").exists()  # every refusal left no database behind
    with pytest.raises(SystemExit) as refused:  # by argparse, naming the choices (as eval's), before the model loads
        main(["studio", "--data", str(studio_world.root), "--db", db, "--decode", "bogus"])
    assert refused.value.code == 2 and "--decode: invalid choice: 'bogus'" in capsys.readouterr().err


def test_studio_help_lists_the_decode_modes(capsys):
    with pytest.raises(SystemExit):
        main(["studio", "--help"])
    assert "--decode {greedy,score}" in capsys.readouterr().out


def test_a_bad_database_is_refused_before_the_embedded_world_is_built(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("LANGNAV_HOME", str(tmp_path / "home"))
    monkeypatch.delenv("LANGNAV_DATA", raising=False)
    notes = tmp_path / "notes.db"
    notes.write_text("not a database\n", encoding="utf-8")
    assert main(["studio", "--port", str(free_port()), "--db", f"sqlite:///{notes}"]) == 2
    assert "cannot open the database" in capsys.readouterr().err
    assert not (tmp_path / "home" / "world").exists()


def test_parse_auth_and_logins():
    assert parse_auth("alice:s3cret:x") == ("alice", "s3cret:x")
    with pytest.raises(ConfigError):
        parse_auth(":pw")
    assert parse_logins(["alice:a", "bob:b"]) == [("alice", "a"), ("bob", "b")] and parse_logins(None) is None
    with pytest.raises(ConfigError, match="--auth='alice': each user once"):
        parse_logins(["alice:a", "alice:b"])


def test_a_name_longer_than_the_edit_log_holds_is_refused_at_launch(tmp_path):
    """A login or --author over the 200 characters of the log's author column: every edit was
    refused later, one by one ("author: expected a non-empty name of at most 200 characters");
    now the launch is, before a database is made."""
    with pytest.raises(ConfigError, match=r"--auth='a{60}'… \(201 characters\): a user name of at most 200 characters"):
        parse_logins(["bob:b", "a" * 201 + ":pw"])
    assert parse_logins(["a" * 200 + ":pw"]) == [("a" * 200, "pw")]
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    with pytest.raises(ConfigError, match=r"--author='an{59}'… \(201 characters\): a name of at most 200 characters"):
        prepare(_args(author="a" + "n" * 200, db=url))
    assert not (tmp_path / "cli.db").exists()


def _wait_for(url: str, process: subprocess.Popen, seconds: float = 240.0) -> int:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise AssertionError(f"studio exited early:\n{process.stderr.read()}")
        try:
            with urllib.request.urlopen(url, timeout=5) as response:
                return response.status
        except urllib.error.HTTPError as exc:
            return exc.code
        except OSError:
            time.sleep(1.0)
    raise AssertionError(f"studio did not answer at {url} within {seconds} s")


@pytest.mark.slow
def test_served_process_with_auth_on_localhost(studio_world, model_dir, tmp_path, monkeypatch):
    from gradio_client import Client

    for name in ("NO_PROXY", "no_proxy"):  # this process's requests to the studio too, whatever proxy is set
        monkeypatch.setenv(name, "localhost,127.0.0.1")
    port = free_port()
    env = {**os.environ, "LANGNAV_HOME": str(tmp_path / "home"), "GRADIO_ANALYTICS_ENABLED": "False",
           "HF_HUB_OFFLINE": "1", "NO_PROXY": "localhost,127.0.0.1"}
    command = [sys.executable, "-m", "app.cli", "studio", "--data", str(studio_world.root), "--model", str(model_dir),
               "--split", "val_seen", "--decode", "score", "--port", str(port), "--auth", "alice:s3cret",
               "--auth", "bob:hunter2"]
    process = subprocess.Popen(command, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    clients = []  # their threads are ended once the server has gone (`stop_client`)
    try:
        _wait_for(f"http://127.0.0.1:{port}/", process)
        assert (tmp_path / "home" / "studio.db").is_file()  # the default database lives under LANGNAV_HOME
        from gradio_client.exceptions import AuthenticationError

        with pytest.raises(AuthenticationError, match="credentials were not provided"):
            Client(f"http://127.0.0.1:{port}/", analytics_enabled=False, verbose=False)  # no login, no API
        with pytest.raises(ValueError, match="Could not login"):  # a wrong password is refused
            Client(f"http://127.0.0.1:{port}/", auth=("alice", "guess"), analytics_enabled=False, verbose=False)
        api = Client(f"http://127.0.0.1:{port}/", auth=("alice", "s3cret"), analytics_enabled=False, verbose=False)
        clients.append(api)
        table, _, _ = api.predict(None, "all", "", "", False, "instr_id", False, api_name="/browse")
        assert table["data"] == []  # no run chosen in the call: nothing listed
        with open_database(f"sqlite:///{tmp_path / 'home' / 'studio.db'}") as db:
            run_id = list_runs(db)[0].id
        table, _, _ = api.predict(run_id, "all", "", "", False, "instr_id", False, api_name="/browse")
        assert len(table["data"]) == len(studio_world.dataset().instructions("val_seen"))
        api.predict(run_id, "1_0", api_name="/open_episode")
        api.predict(0, "logged in edit", "correction", api_name="/apply_edit")
        from storage.edits import list_edits

        bob = Client(f"http://127.0.0.1:{port}/", auth=("bob", "hunter2"), analytics_enabled=False, verbose=False)
        clients.append(bob)
        bob.predict(run_id, "1_0", api_name="/open_episode")
        bob.predict(0, "bob's edit", "probe", api_name="/apply_edit")  # a probe of the same view: its own chain
        with open_database(f"sqlite:///{tmp_path / 'home' / 'studio.db'}") as db:
            edits = list_edits(db)
        assert {e.new_text: e.author for e in edits} == {"logged in edit": "alice", "bob's edit": "bob"}  # each under their login
    finally:
        process.terminate()
        process.wait(timeout=30)
        for client in clients:
            stop_client(client)


@pytest.mark.slow
def test_fresh_home_builds_the_embedded_world_then_reuses_it(prepared, model_dir, tmp_path, capsys):
    args = _args(model=model_dir, limit=3)
    config, _ = prepared(args)
    world = tmp_path / "home" / "world"
    assert config.dataset.root == world and (world / "world.json").is_file()
    assert "val_unseen" in config.dataset.splits()
    runs = list_runs(config.database)
    assert [(r.split, r.metrics["count"]) for r in runs] == [("val_unseen", 3)]
    assert "evaluated now" in capsys.readouterr().err
    stamp = (world / "world.json").stat().st_mtime_ns
    again, _ = prepared(args)
    assert (world / "world.json").stat().st_mtime_ns == stamp  # the world is reused, not rebuilt
    assert "reused" in capsys.readouterr().err and len(list_runs(again.database)) == 1


def test_images_dir_puts_pictures_on_the_cards(prepared, studio_world, model_dir, tmp_path):
    from PIL import Image

    from app.studio.callbacks import Studio
    from app.studio.session import Session
    from core.world.images import DirectoryImages

    pictures = tmp_path / "pics" / studio_world.SCAN
    pictures.mkdir(parents=True)
    for view in range(36):  # every view of the start viewpoint "e" of episode 1 (step 1 shows e's candidates)
        Image.new("RGB", (64, 48), (view * 7, 90, 200)).save(pictures / f"e_{view}.png")
    config, _ = prepared(_args(data=str(studio_world.root), model=model_dir, db=f"sqlite:///{tmp_path / 'cli.db'}",
                               split="val_seen", images_dir=tmp_path / "pics"))
    assert isinstance(config.images, DirectoryImages)
    studio = Studio(config)
    run_id = studio.runs()[0][1]
    session = studio.open(Session(), run_id, "1_0")
    context, _ = studio._context(session)  # noqa: SLF001
    html = studio.screen(session).cards_html
    assert context.observation.viewpoint == "e"
    assert html.count('src="data:image/jpeg;base64,') == len(context.panorama.candidates) > 0


def test_an_images_dir_of_another_layout_is_warned_about(prepared, studio_world, model_dir, tmp_path, capsys):
    """``--images-dir`` pointing at pictures named otherwise (Matterport's skybox files, another
    scan's folder) launched without a word, every view a caption card; now a warning names the
    folder and the layout looked for, and a folder of the right layout gets none."""
    from PIL import Image

    pictures = tmp_path / "pics"
    (pictures / studio_world.SCAN).mkdir(parents=True)
    (pictures / "other").mkdir()
    Image.new("RGB", (8, 8)).save(pictures / studio_world.SCAN / "e_skybox0_sami.jpg")
    Image.new("RGB", (8, 8)).save(pictures / "other" / "e_0.png")
    args = _args(data=str(studio_world.root), model=model_dir, db=f"sqlite:///{tmp_path / 'cli.db'}", split="val_seen",
                 images_dir=pictures)
    prepared(args)
    err = capsys.readouterr().err
    assert (f"studio: warning: --images-dir {pictures} holds no picture of the 1 scan(s) shown (looked for "
            f"{pictures / studio_world.SCAN}/VIEWPOINT_VIEW with .jpg, .jpeg, .png, .webp, .tif or .tiff (in any case), VIEW 0..35)") in err, err
    Image.new("RGB", (8, 8)).save(pictures / studio_world.SCAN / "e_35.jpg")
    prepared(args)
    assert "--images-dir" not in capsys.readouterr().err


def test_runs_stored_before_the_datas_files_changed_are_named_at_launch(prepared, studio_world, model_dir, tmp_path, capsys):
    """A researcher fixes a caption of their dataset (after a load error, say) and launches the
    studio again: the run stored before is not listed (the studio shows runs of the files as they
    are now), which it did without a word. The launch now names it in a note; a launch on files
    unchanged says nothing of the kind."""
    root = tmp_path / "data"
    shutil.copytree(studio_world.root, root)
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    args = _args(data=str(root), model=model_dir, db=url, split="val_seen")
    prepared(args)
    assert "while its files were different" not in capsys.readouterr().err
    with open_database(url) as db:
        (before,) = [run.id for run in list_runs(db)]
    captions = json.loads((root / "captions" / "synth01.json").read_text(encoding="utf-8"))
    captions["a"]["0"]["global_cap"] = "a fixed caption"
    (root / "captions" / "synth01.json").write_text(json.dumps(captions), encoding="utf-8")
    prepared(args)
    err = capsys.readouterr().err
    assert "evaluated now" in err
    assert f"studio: note: 1 run(s) stored on {root.resolve()} while its files were different (run {before}) are not listed" in err
