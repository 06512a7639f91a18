"""The trainer and recipe: from scratch and LoRA, manifest, checkpoints that load (the CLI: test_train_cli.py)."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from core.errors import ConfigError  # noqa: E402
from core.policy.lm import load_lm_policy  # noqa: E402
from core.training.recipe import records_fingerprint, train_from_records  # noqa: E402
from core.training.sequences import build_sequences  # noqa: E402
from core.training.trainer import TrainConfig, batches, evaluate, fit, learning_rate, split_validation  # noqa: E402
from tests import lm_fixtures  # noqa: E402


def test_config_is_validated():
    for kwargs, field in [({"epochs": 0}, "epochs"), ({"lr": 2.0}, "lr"), ({"val_fraction": 0.7}, "val_fraction"),
                          ({"lora_rank": 4}, "lora"), ({"base": "x", "lora_rank": 0}, "lora"), ({"batch_tokens": 8}, "batch_tokens"),
                          ({"adapter": "a"}, "adapter"), ({"base": "x", "adapter": "a", "lora_rank": 4}, "lora")]:
        with pytest.raises(ConfigError, match=field):
            TrainConfig(**kwargs)


def test_validation_holds_out_whole_paths_and_schedule_warms_then_decays():
    records = lm_fixtures.records()
    train, val = split_validation(records, 0.34, seed=0)
    assert len(train) + len(val) == len(records) and val
    assert not {r.instr_id.split("_")[0] for r in train} & {r.instr_id.split("_")[0] for r in val}
    config = TrainConfig(lr=1e-2, warmup=0.1)
    rates = [learning_rate(step, 100, config) for step in range(100)]
    assert rates[0] < rates[9] == pytest.approx(1e-2) and rates[-1] < 2e-3 and min(rates[10:]) >= 1e-3 - 1e-12


def test_val_seed_fixes_the_held_out_paths_across_training_seeds():
    records = lm_fixtures.records()
    held = {seed: split_validation(records, 0.34, TrainConfig(seed=seed, val_seed=7).validation_seed)[1] for seed in (0, 1, 2)}
    assert held[0] == held[1] == held[2] and held[0]
    own = [split_validation(records, 0.34, TrainConfig(seed=seed).validation_seed)[1] for seed in range(6)]
    assert len({tuple(r.instr_id for r in val) for val in own}) > 1  # by default each seed draws its own


def test_batches_respect_the_token_budget():
    sequences, _ = build_sequences(lm_fixtures.records(), lm_fixtures.tokenizer(), pack=False)
    groups = batches(sequences, 1024)
    assert sorted(i for g in groups for i in g) == list(range(len(sequences)))
    for group in groups:
        assert len(group) == 1 or len(group) * max(len(sequences[i].ids) for i in group) <= 1024


def test_fit_lowers_the_answer_loss():
    tokenizer = lm_fixtures.tokenizer()
    sequences, _ = build_sequences(lm_fixtures.records(), tokenizer)
    model = lm_fixtures.untrained(seed=6)
    before = evaluate(model, sequences, tokenizer.pad_token_id, 8192)
    figures = fit(model, sequences, sequences, tokenizer.pad_token_id,
                  TrainConfig(preset="tiny", epochs=10, lr=2e-2, val_fraction=0.0))
    assert figures["steps"] == figures["planned_steps"] == 10 and figures["tokens_per_s"] > 0
    assert figures["metrics"]["val_loss"] < before["val_loss"] - 1.0


def test_scratch_checkpoint_has_hf_files_and_manifest_and_loads(tmp_path):
    records = list(lm_fixtures.records())
    manifest = train_from_records(records, tmp_path / "m", TrainConfig(preset="tiny", vocab_size=300, epochs=3, val_fraction=0.34),
                                  data={"root": "synthetic"})
    for name in ("config.json", "model.safetensors", "tokenizer.json", "tokenizer_config.json", "manifest.json"):
        assert (tmp_path / "m" / name).is_file(), name
    on_disk = json.loads((tmp_path / "m" / "manifest.json").read_text())
    assert on_disk["seed"] == 0 and on_disk["kind"] == "scratch" and on_disk["data"]["root"] == "synthetic"
    assert len(on_disk["data"]["fingerprint"]) == 64 and on_disk["data"]["records"] == len(records)
    held_out = split_validation(records, 0.34, 0)[1]
    assert on_disk["data"]["val_fingerprint"] == records_fingerprint(held_out) and on_disk["config"]["val_seed"] is None
    assert {"train_loss", "val_loss", "val_answer_accuracy"} <= set(on_disk["metrics"])
    assert on_disk["training"]["tokens_per_s"] > 0 and manifest["model"]["vocab_size"] == 300
    policy = load_lm_policy(tmp_path / "m")
    assert policy.engine.context == 4096
    # same data and seed: the same weights
    again = train_from_records(records, tmp_path / "m2", TrainConfig(preset="tiny", vocab_size=300, epochs=3, val_fraction=0.34))
    assert again["metrics"] == on_disk["metrics"]
    assert (tmp_path / "m" / "model.safetensors").read_bytes() == (tmp_path / "m2" / "model.safetensors").read_bytes()


def test_lora_on_a_base_writes_an_adapter_that_loads(tmp_path):
    base = tmp_path / "base"
    lm_fixtures.trained().save_pretrained(base)
    lm_fixtures.tokenizer().save_pretrained(base)
    manifest = train_from_records(list(lm_fixtures.records()), tmp_path / "adapter",
                                  TrainConfig(base=str(base), lora_rank=4, epochs=2, lr=1e-2, val_fraction=0.0))
    assert manifest["kind"] == "lora" and manifest["base_fingerprint"]
    assert manifest["model"]["trainable"] < manifest["model"]["parameters"] / 2
    assert (tmp_path / "adapter" / "adapter_config.json").is_file()
    assert (tmp_path / "adapter" / "adapter_model.safetensors").is_file()
    assert load_lm_policy(base, tmp_path / "adapter").name == "lm"



@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_every_checkpoint_file_gets_the_mode_the_umask_gives_new_files(tmp_path, umask):
    """transformers writes the weights through a temporary file (mode 0600): a model trained for
    a team on a shared disk could be read by its trainer alone."""
    import os

    base = tmp_path / "base"
    lm_fixtures.trained().save_pretrained(base)
    lm_fixtures.tokenizer().save_pretrained(base)
    previous = os.umask(umask)
    try:
        train_from_records(list(lm_fixtures.records())[:20], tmp_path / "adapter",
                           TrainConfig(base=str(base), lora_rank=2, epochs=1, val_fraction=0.0))
        train_from_records(list(lm_fixtures.records())[:20], tmp_path / "full",
                           TrainConfig(base=str(base), epochs=1, val_fraction=0.0))
    finally:
        os.umask(previous)
    for folder in ("adapter", "full"):
        modes = {p.name: p.stat().st_mode & 0o777 for p in (tmp_path / folder).iterdir()}
        assert "model.safetensors" in modes or "adapter_model.safetensors" in modes
        assert modes == dict.fromkeys(modes, 0o666 & ~umask), (folder, {k: oct(v) for k, v in modes.items()})

def test_an_adapter_is_trained_further_from_its_own_weights_and_names_them(tmp_path):
    """``adapter=`` continues that LoRA (its rank kept) instead of starting a new one from zero;
    the manifest's ``continued_from`` is the adapter as it was, even when --out is its folder."""
    from safetensors.torch import load_file

    from core.policy.weights_identity import weights_digest

    base = tmp_path / "base"
    lm_fixtures.trained().save_pretrained(base)
    lm_fixtures.tokenizer().save_pretrained(base)
    records = list(lm_fixtures.records())
    first = tmp_path / "first"
    train_from_records(records, first, TrainConfig(base=str(base), lora_rank=4, epochs=1, lr=1e-2, val_fraction=0.0))
    before, digest = load_file(first / "adapter_model.safetensors"), weights_digest(first, "adapter_config.json")
    manifest = train_from_records(records, tmp_path / "further",
                                  TrainConfig(base=str(base), adapter=str(first), epochs=1, lr=1e-5, val_fraction=0.0))
    assert manifest["kind"] == "lora" and manifest["continued_from"] == {"adapter": str(first.resolve()), "digest": digest}
    assert json.loads((tmp_path / "further" / "adapter_config.json").read_text())["r"] == 4
    assert (manifest["config"]["lora_rank"], manifest["config"]["lora_alpha"]) == (4, 16.0)  # the adapter's own
    manifest = train_from_records(records, tmp_path / "alpha", TrainConfig(base=str(base), lora_rank=2, lora_alpha=4.0,
                                                                           epochs=1, val_fraction=0.0))
    manifest = train_from_records(records, tmp_path / "alpha", TrainConfig(base=str(base), adapter=str(tmp_path / "alpha"),
                                                                           epochs=1, val_fraction=0.0))
    assert (manifest["config"]["lora_rank"], manifest["config"]["lora_alpha"]) == (2, 4.0)  # not TrainConfig's 16
    after = load_file(tmp_path / "further" / "adapter_model.safetensors")
    assert after.keys() == before.keys()
    moved = [float((after[k] - before[k]).abs().max()) for k in before]
    ups = [k for k in before if "lora_B" in k]
    assert ups and all(float(before[k].abs().max()) > 1e-3 for k in ups)  # the first training moved them from zero
    assert 0 < max(moved) < 1e-3  # trained on from there (a new adapter would start its lora_B at zero)
    assert load_lm_policy(base, tmp_path / "further").name == "lm"
    again = train_from_records(records, first, TrainConfig(base=str(base), adapter=str(first), epochs=1, lr=1e-2, val_fraction=0.0))
    assert again["continued_from"]["digest"] == digest != weights_digest(first, "adapter_config.json")  # in place


@pytest.mark.parametrize("kind", ["IA3", "LOHA"])
def test_an_adapter_made_by_peft_of_another_kind_than_lora_is_trained_further(tmp_path, kind):
    """An IA3 or LoHa adapter (peft's own save) trained further: the manifest read the adapter's
    ``r`` and ``lora_alpha``, which those kinds do not have, and failed with AttributeError
    after the whole training, saving nothing; it now names the kind and what it keeps."""
    from peft import IA3Config, LoHaConfig, get_peft_model
    from transformers import AutoModelForCausalLM

    base, first = tmp_path / "base", tmp_path / "first"
    lm_fixtures.trained().save_pretrained(base)
    lm_fixtures.tokenizer().save_pretrained(base)
    config = (IA3Config(task_type="CAUSAL_LM", target_modules=["k_proj", "v_proj", "down_proj"], feedforward_modules=["down_proj"])
              if kind == "IA3" else LoHaConfig(task_type="CAUSAL_LM", r=4, alpha=8, target_modules=["q_proj", "v_proj"]))
    get_peft_model(AutoModelForCausalLM.from_pretrained(base), config).save_pretrained(first)
    manifest = train_from_records(list(lm_fixtures.records()), tmp_path / "further",
                                  TrainConfig(base=str(base), adapter=str(first), epochs=1, lr=1e-3, val_fraction=0.0))
    kept = (manifest["config"]["adapter_type"], manifest["config"]["lora_rank"], manifest["config"]["lora_alpha"])
    assert kept == (("IA3", None, None) if kind == "IA3" else ("LOHA", 4, 8))
    assert load_lm_policy(base, tmp_path / "further").name == "lm"


def test_an_adapter_is_trained_further_into_its_own_folder_given_as_the_working_directory(tmp_path, monkeypatch):
    """``cd ADAPTER && langnav train --base B --adapter . --out . --overwrite``: saving replaces the
    folder, the working directory included, and the manifest was then rewritten through the
    relative path '.' of the removed directory: FileNotFoundError after the adapter was saved."""
    base, adapter = tmp_path / "base", tmp_path / "adapter"
    lm_fixtures.trained().save_pretrained(base)
    lm_fixtures.tokenizer().save_pretrained(base)
    records = list(lm_fixtures.records())
    train_from_records(records, adapter, TrainConfig(base=str(base), lora_rank=4, epochs=1, val_fraction=0.0))
    monkeypatch.chdir(adapter)
    manifest = train_from_records(records, ".", TrainConfig(base=str(base), adapter=".", epochs=1, val_fraction=0.0))
    assert manifest["continued_from"]["adapter"] == str(adapter.resolve())
    assert "total_wall_s" in json.loads((adapter / "manifest.json").read_text())


def test_the_manifest_records_the_base_and_adapter_as_absolute_paths(tmp_path, monkeypatch):
    """``train --base base --adapter first`` recorded ``config.adapter`` (and ``config.base``) as
    typed, relative to where it ran, beside the absolute ``base`` and ``continued_from``."""
    monkeypatch.chdir(tmp_path)
    lm_fixtures.untrained().save_pretrained("base")
    lm_fixtures.tokenizer().save_pretrained("base")
    records = list(lm_fixtures.records())
    first = train_from_records(records, "first", TrainConfig(base="base", lora_rank=2, epochs=1, val_fraction=0.0))
    assert first["config"]["base"] == first["base"] == str(tmp_path.resolve() / "base") and first["config"]["adapter"] is None
    manifest = train_from_records(records, "further", TrainConfig(base="./base", adapter="first", epochs=1, val_fraction=0.0))
    adapter = str(tmp_path.resolve() / "first")
    assert manifest["config"]["adapter"] == manifest["continued_from"]["adapter"] == adapter
    assert manifest["config"]["base"] == manifest["base"] == first["base"]
    assert json.loads((tmp_path / "further" / "manifest.json").read_text())["config"]["adapter"] == adapter


def test_an_adapter_config_does_not_depend_on_the_string_hash(tmp_path):
    """PEFT expands ``all-linear`` to a set and writes it as ``list(set)``: in PYTHONHASHSEED's
    order, so one training gave another adapter_config.json (and weights digest) each process.
    Saved sorted, the file is the same for any hash seed."""
    base = tmp_path / "base"
    lm_fixtures.untrained().save_pretrained(base)
    lm_fixtures.tokenizer().save_pretrained(base)
    train_from_records(list(lm_fixtures.records()), tmp_path / "adapter",
                       TrainConfig(base=str(base), lora_rank=4, epochs=1, val_fraction=0.0))
    targets = json.loads((tmp_path / "adapter" / "adapter_config.json").read_text())["target_modules"]
    assert len(targets) > 2 and targets == sorted(targets)


def test_retraining_into_a_folder_replaces_what_it_held(tmp_path):
    """Training into a folder that holds an earlier model (``--overwrite``) gives the same folder,
    and weights digest, as training into a new one: no file of the earlier model is left to be
    loaded or digested with it. A folder that holds the base is refused before any work."""
    import shutil

    from core.policy.weights_identity import weights_digest

    base = tmp_path / "base"
    lm_fixtures.untrained().save_pretrained(base)
    lm_fixtures.tokenizer().save_pretrained(base)
    config = TrainConfig(base=str(base), lora_rank=4, epochs=1, val_fraction=0.0)
    shutil.copytree(base, tmp_path / "reused")
    for out in ("reused", "fresh"):
        train_from_records(list(lm_fixtures.records()), tmp_path / out, config)
    names = {out: sorted(p.name for p in (tmp_path / out).iterdir()) for out in ("reused", "fresh")}
    assert names["reused"] == names["fresh"] and "config.json" not in names["reused"]
    assert weights_digest(tmp_path / "reused", "adapter_config.json") == weights_digest(tmp_path / "fresh", "adapter_config.json")
    for out in (base, tmp_path):
        with pytest.raises(ConfigError, match="does not hold --base"):
            train_from_records(list(lm_fixtures.records()), out, config)
    assert (base / "model.safetensors").is_file()
    (tmp_path / "outer" / "inner").mkdir(parents=True)
    with pytest.raises(ConfigError, match="does not hold --adapter"):  # its own folder is fine: read before saving
        train_from_records(list(lm_fixtures.records()), tmp_path / "outer",
                           TrainConfig(base=str(base), adapter=str(tmp_path / "outer" / "inner"), epochs=1))
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "todo.txt").write_text("mine")
    with pytest.raises(ConfigError, match=r"it holds todo.txt but no config.json or adapter_config.json or manifest.json"):
        train_from_records(list(lm_fixtures.records()), tmp_path / "notes", config)  # not a model folder: not replaced
    assert (tmp_path / "notes" / "todo.txt").read_text() == "mine"
    (tmp_path / "repo" / "src").mkdir(parents=True)  # a repository whose own config.json looks like a marker
    (tmp_path / "repo" / "config.json").write_text('{"name": "my app"}')
    with pytest.raises(ConfigError, match=r"it holds folders \(src\), which no model or adapter checkpoint has"):
        train_from_records(list(lm_fixtures.records()), tmp_path / "repo", config)
    assert (tmp_path / "repo" / "src").is_dir() and (tmp_path / "repo" / "config.json").is_file()


def test_a_full_finetune_of_a_base_changes_every_layer_and_keeps_its_tokenizer(tmp_path):
    import torch
    from safetensors.torch import load_file

    base = tmp_path / "base"
    lm_fixtures.trained().save_pretrained(base)
    lm_fixtures.tokenizer().save_pretrained(base)
    manifest = train_from_records(list(lm_fixtures.records()), tmp_path / "tuned",
                                  TrainConfig(base=str(base), epochs=2, lr=1e-2, val_fraction=0.0))
    assert manifest["kind"] == "finetune" and manifest["base_fingerprint"] and manifest["model"]["preset"] is None
    assert manifest["model"]["trainable"] == manifest["model"]["parameters"]
    assert (tmp_path / "tuned" / "tokenizer.json").read_bytes() == (base / "tokenizer.json").read_bytes()
    before, after = load_file(base / "model.safetensors"), load_file(tmp_path / "tuned" / "model.safetensors")
    assert before.keys() == after.keys()
    changed = {name.split(".layers.")[1].split(".")[0] for name in before if ".layers." in name
               and not torch.equal(before[name], after[name])}
    assert changed == {name.split(".layers.")[1].split(".")[0] for name in before if ".layers." in name}  # every layer moved
    assert load_lm_policy(tmp_path / "tuned").name == "lm"
