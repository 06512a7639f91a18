"""``langnav studio``: serve the studio web app (http://127.0.0.1:7860 by default).

With no arguments, on a fresh machine: builds the embedded world under ``$LANGNAV_HOME/world``
(progress shown), loads the shipped default model, evaluates it on the world's ``val_unseen``
once (stored in ``$LANGNAV_HOME/studio.db``; later launches reuse the run), then serves.
``--data`` points at any dataset in the R2R layout instead (without images, views show as
caption cards; ``--images-dir`` plugs in pictures, e.g. Matterport skybox crops).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from app.data import DATA, first_instructions, require_instructions, warn_unmatchable
from app.model_settings import add_device_argument, add_dtype_argument, add_threads_argument, checked_threads
from app.output import DecisionReporter, progress
from app.prompt_settings import add_objects_argument, prompt_options
from app.settings import embedded_world_dir, home_dir
from core.errors import ConfigError, LangNavError
from core.eval.rollout import MAX_STEPS
from core.policy.decision import DECODE_MODES
from core.policy.device import check_device
from core.world.dataset import Dataset

DEFAULT_AUTHOR = "local"  # without --auth and --author: the name edits are logged under

DEFAULT_SPLIT = "val_unseen"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("studio", help="serve the studio: browse failures, replay, edit captions, re-run, curate")
    parser.add_argument("--data", default=None, help=DATA.help + f" [env {DATA.env}]")
    parser.add_argument("--model", type=Path, default=None, help="a Hugging Face causal LM directory (default: the shipped model, assets/default_model of the installed package)")
    parser.add_argument("--adapter", type=Path, default=None, help="a PEFT adapter directory for --model")
    parser.add_argument("--db", default=None, help="database URL (default sqlite:///$LANGNAV_HOME/studio.db)")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=7860, help="port (default 7860)")
    parser.add_argument("--auth", action="append", default=None,
                        help="require a login, given as USER:PASS; repeat for each member of a team (edits are logged "
                             "under the user who made them)")
    parser.add_argument("--author", default=None,
                        help=f"without --auth: the name edits are logged under (default {DEFAULT_AUTHOR!r})")
    parser.add_argument("--split", default=None, help=f"split to evaluate on launch (default {DEFAULT_SPLIT}, else the dataset's last split)")
    parser.add_argument("--limit", type=int, default=None, help="evaluate only the first N instructions of the split")
    parser.add_argument("--max-steps", type=int, default=MAX_STEPS,
                        help=f"decisions per episode of the launch's run (default {MAX_STEPS}; a run of `eval --max-steps N "
                             "--record` with the same split and --limit is opened instead of evaluated again)")
    parser.add_argument("--images-dir", type=Path, default=None,
                        help="view pictures as DIR/{scan}/{viewpoint}_{view}.jpg|jpeg|png|webp|tif|tiff, suffix in any case (e.g. Matterport skybox crops for real R2R; "
                             "default: rendered views in a generated world, else caption cards)")
    add_objects_argument(parser)
    parser.add_argument("--decode", choices=DECODE_MODES, default="greedy",
                        help="greedy (default; LangNav: generate and parse the caption) or score (most probable option)")
    add_dtype_argument(parser)
    add_threads_argument(parser)
    add_device_argument(parser)
    parser.set_defaults(func=run)


def edit_author(args: argparse.Namespace) -> str:
    """The name edits are logged under without logins: ``--author`` stripped, else `DEFAULT_AUTHOR`."""
    return DEFAULT_AUTHOR if args.author is None else args.author.strip()


def check_author(args: argparse.Namespace) -> None:
    """``--author`` (`edit_author`) must be a name the edit log holds: not blank, at most
    ``MAX_NAME_CHARS`` characters; else a `ConfigError` naming ``--author``."""
    from storage.edits import MAX_NAME_CHARS

    author = edit_author(args)
    if not author:
        raise ConfigError("--author", args.author, "a name to log edits under")
    if len(author) > MAX_NAME_CHARS:
        raise ConfigError("--author", args.author, f"a name of at most {MAX_NAME_CHARS} characters (the edit log's)")


def warn_default_author(database: Any, args: argparse.Namespace, auth: Any) -> None:
    """A warning on stderr when a database others can share (any but SQLite) gets its edits logged
    under the default name: without ``--auth`` and ``--author``, every teammate's studio logs as
    `DEFAULT_AUTHOR`, and the log could not tell their edits apart."""
    if auth or args.author is not None or database.dialect == "sqlite":
        return
    print(f"studio: warning: no --auth and no --author: edits on this shared {database.dialect} database are logged as "
          f"{DEFAULT_AUTHOR!r}, as every other studio started so logs them; name yourself with --author NAME "
          "(or give logins with --auth USER:PASS)", file=sys.stderr)


def parse_auth(text: str | None) -> tuple[str, str] | None:
    """``USER:PASS`` → (user, password); `ConfigError` when either part is missing."""
    if text is None:
        return None
    user, sep, password = text.partition(":")
    if not sep or not user or not password:
        raise ConfigError("--auth", "***", "USER:PASS with both parts non-empty")
    return user, password


def parse_logins(texts: list[str] | None) -> list[tuple[str, str]] | None:
    """Every ``--auth USER:PASS`` (None: no login); a user named twice is a `ConfigError`."""
    if not texts:
        return None
    from storage.edits import MAX_NAME_CHARS

    logins = [parse_auth(text) for text in texts]
    users = [user for user, _ in logins]  # type: ignore[misc]
    long = next((user for user in users if len(user) > MAX_NAME_CHARS), None)
    if long is not None:
        raise ConfigError("--auth", long, f"a user name of at most {MAX_NAME_CHARS} characters (edits are logged under it)")
    repeated = sorted({user for user in users if users.count(user) > 1})
    if repeated:
        raise ConfigError("--auth", ", ".join(repeated), "each user once")
    return logins  # type: ignore[return-value]


def resolve_dataset(data: str | None) -> Dataset:
    """``--data``/``$LANGNAV_DATA``, else the embedded world (built on first use, with progress)."""
    root = data or DATA.value()
    if root:
        return Dataset(root)
    from core.procgen.world import ensure_default_world

    target = embedded_world_dir()
    with progress(1, "building the embedded world", delay=1.0) as bar:
        def report(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        path = ensure_default_world(target, progress=report)
    return Dataset(path)


def _dataset_choices(dataset: Dataset, args: argparse.Namespace) -> tuple[Dataset, Any, str]:
    """(dataset, its pictures source, the split to open), each checked (a split without
    instructions is refused)."""
    images, split = image_source(dataset, getattr(args, "images_dir", None)), choose_split(dataset, args.split)
    require_instructions(split, dataset.instructions(split), dataset)
    return dataset, images, split


def choose_split(dataset: Dataset, split: str | None) -> str:
    """``split`` when the dataset has it with goals, else the default split, else the last split
    with goals (a test split without goals cannot be judged, so the studio does not open it)."""
    splits = dataset.splits()
    if split is not None:
        if split not in splits:
            raise ConfigError("--split", split, f"one of the dataset's splits: {', '.join(splits) or 'none'}")
        if not dataset.has_goals(split):
            raise ConfigError("--split", split, "a split with goals (the studio marks failures against them; this one has "
                              "none, LANGNAV_FORMAT §1: `langnav eval` rolls it out for a submission)")
        return split
    if DEFAULT_SPLIT in splits and dataset.has_goals(DEFAULT_SPLIT):
        return DEFAULT_SPLIT
    chosen = next((s for s in reversed(splits) if dataset.has_goals(s)), None)
    if chosen is None:
        raise LangNavError(f"{dataset.root}: no annotation files with goals (annotations/R2R_<split>.json)")
    return chosen


def image_source(dataset: Dataset, images_dir: Path | None = None) -> Any:
    """The pictures of ``images_dir`` when given, else rendered views for a generated world
    (cached under ``$LANGNAV_HOME/cache/images``), else a source without pictures (the studio
    shows caption cards). A missing ``images_dir`` is a `DataError`."""
    from core.world.images import open_image_source

    return open_image_source(dataset.root, home_dir() / "cache" / "images", images_dir)


def warn_without_pictures(images: Any, scans: set[str]) -> None:
    """A warning on stderr when ``--images-dir`` holds no picture of any of the ``scans`` shown (a
    folder of another layout or naming): every view would show as a caption card, unexplained."""
    from core.world.images import SUFFIXES_SHOWN

    holds = getattr(images, "holds_scan", None)
    if holds is None or not scans or any(holds(scan) for scan in scans):
        return
    example = images.root / sorted(scans)[0]
    print(f"studio: warning: --images-dir {images.root} holds no picture of the {len(scans)} scan(s) shown (looked for "
          f"{example}/VIEWPOINT_VIEW with {SUFFIXES_SHOWN}, VIEW 0..35): every view shows as a caption card", file=sys.stderr)


def prepare(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    """Everything before serving: dataset, database, model, the evaluated run. Returns the
    `StudioConfig` and the keyword arguments of ``launch``."""
    if args.limit is not None and args.limit < 1:
        raise ConfigError("--limit", args.limit, "a positive number of instructions")
    if args.max_steps < 1:
        raise ConfigError("--max-steps", args.max_steps, "at least 1")
    if not 0 < args.port < 65536:
        raise ConfigError("--port", args.port, "a port number from 1 to 65535")
    checked_threads(args.threads)
    check_device(args.device)
    check_port_free(args.host, args.port)  # before minutes of world building and evaluation
    auth = parse_logins(args.auth)
    check_author(args)
    from core.policy.adapters import check_adapter_dir
    from core.policy.checkpoint import check_model_dir
    from app.databases import open_db
    from storage.database import new_sqlite_file_removed_on_error

    if args.model is not None:
        check_model_dir(args.model)  # its files, before a database is made (the weights load later)
    if args.adapter is not None:
        check_adapter_dir(args.adapter)
    given = args.data or DATA.value()
    # a bad --data, --split or --images-dir fails before a database is made; a bad --db before the embedded world is built
    choices = _dataset_choices(Dataset(given), args) if given else None
    with new_sqlite_file_removed_on_error(args.db):  # a launch that fails leaves no new, empty database behind
        database = open_db(args.db)
        try:
            config = _config_over(database, choices or _dataset_choices(resolve_dataset(None), args), args, auth)
        except BaseException:
            database.close()
            raise
    launch = {"server_name": args.host, "server_port": args.port, "auth": auth, "show_error": True}
    return config, launch


def _config_over(database: Any, choices: tuple[Dataset, Any, str], args: argparse.Namespace, auth: Any) -> Any:
    """The studio's config on an open database: the model loaded, its run on the split stored (once)."""
    from app.identity import policy_identity, sim_to_real_note
    from app.studio import StudioConfig
    from core.policy.lm import load_lm_policy
    from storage.database import StorageError
    from storage.evaluated import ensure_run

    dataset, images, split = choices
    try:
        database.check_writable()
    except StorageError as exc:  # browsing a read-only copy is fine; say so before the first edit is refused
        print(f"studio: warning: {exc}: browsing works, edits, re-runs and sets will be refused", file=sys.stderr)
    warn_default_author(database, args, auth)
    print(f"studio: loading the model{' ' + str(args.model) if args.model else ' (default)'}"
          f"{' + adapter ' + str(args.adapter) if args.adapter else ''}", file=sys.stderr)
    policy = load_lm_policy(args.model, args.adapter, args.decode, threads=args.threads, dtype=args.dtype,
                            device=args.device)
    note = sim_to_real_note(policy, args.adapter, dataset)
    if note:
        print(f"studio: {note}", file=sys.stderr)
    options, options_from = prompt_options(getattr(args, "objects", None), args.model, args.adapter, prefix="studio: ")
    shown = first_instructions(dataset.instructions(split), args.limit, split, prefix="studio: ")
    warn_without_pictures(images, {e.scan for e, _ in shown})
    with progress(len(shown), f"evaluating on {split} (once)", delay=1.0) as bar:
        run_id, created = ensure_run(database, dataset, policy, policy_identity(policy, args.adapter), split, args.decode,
                                     args.limit, on_done=lambda _: bar.update(), config={"source": "studio"}, options=options,
                                     max_steps=args.max_steps, on_step=DecisionReporter(bar))
    if created:  # the evaluation has just read these captions (a reused run's launch would read them all again)
        warn_unmatchable(dataset, {e.scan for e, _ in shown}, prefix="studio: ", tokenizer=policy.tokenizer)
    print(f"studio: run {run_id} ({'evaluated now' if created else 'reused'}; object details "
          f"{'on' if options.object_details else 'off'}, {options_from}) · database {database.url}", file=sys.stderr)
    note_runs_of_changed_files(database, dataset)
    return StudioConfig(dataset=dataset, database=database, policy_factory=lambda: policy, images=images,
                        author=auth[0][0] if auth else edit_author(args), launch_run=run_id, export_dir=home_dir() / "exports")


def note_runs_of_changed_files(database: Any, dataset: Dataset) -> None:
    """A note on stderr naming the runs stored on this dataset's folder while its files were
    different (a caption or annotation fixed since, e.g. after a load error): the studio lists
    only the runs of the dataset's files as they are now (by fingerprint), so those leave its run
    list, kept in the database, without a word otherwise."""
    from storage.provenance import fingerprints
    from storage.runs import list_runs

    own, root = fingerprints(dataset)[0], str(dataset.root.resolve())
    older = [run.id for run in list_runs(database) if run.dataset_path == root and run.dataset_fingerprint != own]
    if older:
        shown = ", ".join(map(str, older[:5])) + (f" and {len(older) - 5} more" if len(older) > 5 else "")
        print(f"studio: note: {len(older)} run(s) stored on {root} while its files were different (run {shown}) are "
              "not listed: the studio shows the runs of its files as they are now (they are kept in the database; "
              "put the files back as they were to browse them)", file=sys.stderr)


def check_port_free(host: str, port: int) -> None:
    """`ConfigError` naming ``--port`` when ``host:port`` cannot be bound (another studio or
    server holds it, or the host is not an address of this machine)."""
    import socket

    try:
        with socket.create_server((host, port)):
            pass
    except OSError as exc:
        raise ConfigError("--port", port, f"a free port on {host} ({exc.strerror or exc}; another studio may be "
                          "running there: pick another --port)") from None


def run(args: argparse.Namespace) -> int:
    from app.studio import build_app
    from app.studio.launch import bypass_proxy_for, keep_loaded_out_of_collections, launch_kwargs

    config, launch = prepare(args)
    demo = build_app(config)
    keep_loaded_out_of_collections()  # the dataset, model and app live as long as the process
    bypass_proxy_for(args.host)  # Gradio checks its own URL: never through an HTTP proxy
    print(f"studio: serving at http://{args.host}:{args.port}", file=sys.stderr)
    demo.queue(default_concurrency_limit=4).launch(**launch_kwargs(launch, config.export_dir))
    return 0
