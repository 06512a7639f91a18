"""Sharded checkpoints (``model-0000k-of-0000n.safetensors`` + ``model.safetensors.index.json``, as
the public LangNav LLaMA-2-7B ships): they load and decide as the single-file save does, and a bad
index or a missing shard is an error naming the index before any weights are read."""

from __future__ import annotations

import json
import shutil

import pytest

torch = pytest.importorskip("torch")

from core.policy.checkpoint import CheckpointError, check_model_dir  # noqa: E402
from core.policy.lm import load_lm_policy  # noqa: E402
from core.prompting import STOP_ANSWER  # noqa: E402
from tests import lm_fixtures  # noqa: E402

INDEX = "model.safetensors.index.json"


@pytest.fixture(scope="module")
def sharded(tmp_path_factory):
    """The trained tiny model saved in shards of at most 100 KB, with its tokenizer."""
    root = tmp_path_factory.mktemp("sharded")
    lm_fixtures.trained().save_pretrained(root, max_shard_size="100KB")
    lm_fixtures.tokenizer().save_pretrained(root)
    assert (root / INDEX).is_file() and len(list(root.glob("model-*-of-*.safetensors"))) > 1
    return root


@pytest.fixture()
def copy(sharded, tmp_path):
    """A fresh copy of `sharded` to break."""
    return shutil.copytree(sharded, tmp_path / "model")


def test_a_sharded_checkpoint_decides_as_the_model_in_memory(sharded):
    from core.policy.lm import LMPolicy

    loaded, memory = load_lm_policy(sharded, decode="score"), LMPolicy(lm_fixtures.trained(), lm_fixtures.tokenizer())
    for record in lm_fixtures.records()[:4]:
        a = loaded.engine.evaluate(record.prompt, [record.answer, STOP_ANSWER]).logps
        b = memory.engine.evaluate(record.prompt, [record.answer, STOP_ANSWER]).logps
        assert [n for _, n in a] == [n for _, n in b]
        assert all(abs(x - y) < 1e-5 for (x, _), (y, _) in zip(a, b))


def test_a_missing_shard_is_named_with_the_index(copy):
    shard = sorted(copy.glob("model-*-of-*.safetensors"))[1]
    shard.unlink()
    with pytest.raises(CheckpointError) as caught:
        check_model_dir(copy)
    assert INDEX in str(caught.value) and shard.name in str(caught.value) and "weight_map" in str(caught.value)


@pytest.mark.parametrize("text, said", [("{not json", "invalid JSON"), ("[1, 2]", "expected a JSON object"),
                                        ('{"metadata": {}}', "key 'weight_map'"),
                                        ('{"weight_map": {"lm_head.weight": "../elsewhere.safetensors"}}', "not a file name")])
def test_a_bad_index_is_an_error_naming_it(copy, text, said):
    (copy / INDEX).write_text(text, encoding="utf-8")
    with pytest.raises(CheckpointError) as caught:
        load_lm_policy(copy)
    assert str(copy / INDEX) in str(caught.value) and said in str(caught.value)


def test_the_index_is_not_checked_beside_a_single_file(copy):
    """A folder holding model.safetensors loads that file; a stale index beside it is left alone."""
    lm_fixtures.trained().save_pretrained(copy / "single")
    shutil.move(copy / "single" / "model.safetensors", copy / "model.safetensors")
    (copy / INDEX).write_text(json.dumps({"weight_map": {"lm_head.weight": "gone.safetensors"}}), encoding="utf-8")
    assert check_model_dir(copy) == copy


def test_a_stale_shard_beside_the_index_is_not_counted_as_weights(sharded, copy):
    """helper-50's find: the memory estimate summed every *.safetensors file, so a shard left from
    an earlier save (another shard count) beside the index counted as weights that never load."""
    from core.policy.precision import weight_files, weights_bytes

    named = weight_files(sharded)
    assert sorted(p.name for p in named) == sorted(set(json.loads((sharded / INDEX).read_text())["weight_map"].values()))
    shutil.copy(named[0], copy / "model-00001-of-00099.safetensors")  # stale, named by no index
    assert weights_bytes(copy, "float32") == weights_bytes(sharded, "float32")
    assert "model-00001-of-00099.safetensors" not in {p.name for p in weight_files(copy)}
    assert load_lm_policy(copy).dtype == "float32"


def _digest_before_stale_shards(root):
    """`weights_digest` as it was computed before it read only the shards the index names: config.json,
    the behaviour files present, then every *.safetensors file, each as ``\\0name\\0`` and its bytes."""
    import hashlib

    from core.policy.weights_identity import BEHAVIOUR_FILES, WEIGHTS_DIGEST_PREFIX

    root = root.resolve()
    files = [root / "config.json", *(root / n for n in BEHAVIOUR_FILES if (root / n).is_file()),
             *sorted(root.glob("*.safetensors"))]
    digest = hashlib.sha256()
    for file in files:
        digest.update(f"\0{file.name}\0".encode() + file.read_bytes())
    return WEIGHTS_DIGEST_PREFIX + digest.hexdigest()


def test_a_stale_shard_beside_the_index_does_not_change_the_weights_digest(sharded, copy):
    """The digest stored runs are matched by covered every *.safetensors file, so a shard left from an
    earlier save beside the index (never loaded) made the same weights another model; a checkpoint
    without stale shards keeps the digest it had (its stored runs still match)."""
    from core.policy.weights_identity import weights_digest

    single = copy.parent / "single"
    lm_fixtures.trained().save_pretrained(single)
    assert weights_digest(single) == _digest_before_stale_shards(single)  # not sharded: as before
    assert weights_digest(sharded) == weights_digest(copy) == _digest_before_stale_shards(sharded)
    shutil.copy(sorted(copy.glob("model-*-of-*.safetensors"))[0], copy / "model-00001-of-00099.safetensors")
    assert weights_digest(copy) == weights_digest(sharded)
    shard = copy / sorted(json.loads((copy / INDEX).read_text())["weight_map"].values())[-1]
    shard.write_bytes(shard.read_bytes()[:-1] + b" ")  # a named shard's content still counts
    assert weights_digest(copy) != weights_digest(sharded)


def _fingerprint_before_stale_shards(root):
    """`base_fingerprint` as it was computed before it read only the shards the index names:
    config.json, then per *.safetensors file its name, size and first and last MiB."""
    import hashlib

    digest = hashlib.sha256((root / "config.json").read_bytes())
    for weights in sorted(root.glob("*.safetensors")):
        data = weights.read_bytes()
        digest.update(f"{weights.name}:{len(data)}".encode() + data[:1 << 20] + data[max(0, len(data) - (1 << 20)):])
    return digest.hexdigest()


def test_a_stale_shard_beside_the_index_does_not_change_the_base_fingerprint(sharded, copy, tmp_path):
    """`base_fingerprint` (what an adapter's manifest names its base by, and runs stored before
    digests were matched by) sampled every *.safetensors file: a shard left from an earlier save
    beside the index made the same base another model, and its own adapters were refused as
    "trained for another base model". A checkpoint without stale shards keeps its fingerprint."""
    from peft import LoraConfig, get_peft_model
    from transformers import AutoModelForCausalLM

    from core.policy.weights_identity import base_fingerprint

    assert base_fingerprint(sharded) == base_fingerprint(copy) == _fingerprint_before_stale_shards(sharded)
    shutil.copy(sorted(copy.glob("model-*-of-*.safetensors"))[0], copy / "model-00001-of-00099.safetensors")
    assert base_fingerprint(copy) == base_fingerprint(sharded)
    adapter = tmp_path / "adapter"
    get_peft_model(AutoModelForCausalLM.from_pretrained(sharded), LoraConfig(r=2, target_modules=["q_proj"])).save_pretrained(adapter)
    (adapter / "manifest.json").write_text(json.dumps({"base_fingerprint": base_fingerprint(sharded)}), encoding="utf-8")
    assert load_lm_policy(copy, adapter, threads=1).adapter_dir == str(adapter)  # its base, a stale shard beside it
    shard = copy / sorted(json.loads((copy / INDEX).read_text())["weight_map"].values())[-1]
    shard.write_bytes(shard.read_bytes()[:-1] + b" ")  # a named shard's content still counts
    assert base_fingerprint(copy) != base_fingerprint(sharded)
