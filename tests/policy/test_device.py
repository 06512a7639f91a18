"""``--device``: where the LM decides and trains (`core.policy.device`).

This machine has no GPU, so these tests check what can be checked without one: every input the
decision engine and the trainer create follows the model's device (with torch's default device
set to ``meta``, an input created without naming the model's device lands there and the forward
fails on mixed devices), and a device this torch cannot use is refused, naming ``--device``,
before any weights are read.
"""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from app.cli import main  # noqa: E402
from core.errors import ConfigError  # noqa: E402
from core.policy.checkpoint import load_model  # noqa: E402
from core.policy.device import check_device, device_memory_problem  # noqa: E402
from core.policy.engine import DecisionEngine  # noqa: E402
from core.prompting import STOP_ANSWER  # noqa: E402
from core.training.sequences import build_sequences  # noqa: E402
from core.training.trainer import TrainConfig, fit  # noqa: E402
from tests import lm_fixtures  # noqa: E402
from tests.policy.test_engine import episode_prompts  # noqa: E402

NO_CUDA = pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA GPU")


def _decisions(engine: DecisionEngine) -> list:
    """Every step of four demonstration episodes, then the last prompt with an edited caption
    (a re-decision from the edit): scores and greedy text."""
    results = []
    for run in episode_prompts()[:4]:
        for record in run:
            results.append(engine.evaluate(record.prompt, [record.answer, "a view", STOP_ANSWER]))
    cut = record.prompt.index("### Trajectory:") + 30
    results.append(engine.evaluate(record.prompt[:cut] + "an edited caption" + record.prompt[cut:], [record.answer, STOP_ANSWER]))
    return [(r.logps, r.greedy_text, r.computed_tokens) for r in results]


@pytest.mark.parametrize("which", ["untrained", "trained"])  # untrained: greedy leaves the options (draft passes)
def test_the_engine_creates_every_input_on_the_models_device(which):
    model = lm_fixtures.untrained(seed=1) if which == "untrained" else lm_fixtures.trained()
    expected = _decisions(DecisionEngine(model, lm_fixtures.tokenizer()))
    with lm_fixtures.tensors_default_to("meta"):
        engine = DecisionEngine(model, lm_fixtures.tokenizer())
        assert engine.device == torch.device("cpu")
        assert _decisions(engine) == expected


def test_a_model_moved_after_its_engine_was_built_is_followed():
    """``policy.model.to(device)`` in a notebook: the next decision runs where the weights now are
    (here ``meta``, where the passes run and only reading the logits back to the CPU cannot),
    and the cache, on the old device, is dropped (old engine: inputs still made on the CPU)."""
    model = lm_fixtures.untrained(seed=2)
    engine = DecisionEngine(model, lm_fixtures.tokenizer())
    record = episode_prompts()[0][0]
    engine.evaluate(record.prompt, [record.answer, STOP_ANSWER])
    model.to("meta")
    with pytest.raises(NotImplementedError, match="meta tensor"):
        engine.evaluate(record.prompt, [record.answer, STOP_ANSWER])
    assert engine.device == torch.device("meta") and engine._cache is None


def test_training_batches_are_made_on_the_models_device():
    sequences, _ = build_sequences(lm_fixtures.records(), lm_fixtures.tokenizer())
    config = TrainConfig(preset="tiny", epochs=1.0, lr=1e-2, val_fraction=0.0, batch_tokens=2048)
    pad = lm_fixtures.tokenizer().pad_token_id
    expected = fit(lm_fixtures.untrained(seed=4).train(), sequences[:6], sequences[6:9], pad, config)
    model = lm_fixtures.untrained(seed=4).train()
    with lm_fixtures.tensors_default_to("meta"):
        figures = fit(model, sequences[:6], sequences[6:9], pad, config)
    assert figures["metrics"] == expected["metrics"] and figures["steps"] == expected["steps"] > 0


@pytest.mark.parametrize("given, expected", [(None, "cpu"), ("cpu", "cpu"), ("cpu:0", "cpu")])
def test_the_cpu_is_the_default_and_named_as_torch_names_it(given, expected):
    assert check_device(given) == expected


@pytest.mark.parametrize("given", ["gpu", "", "meta", "cuda:x"])
def test_a_device_torch_does_not_compute_on_is_refused_naming_the_forms(given):
    with pytest.raises(ConfigError, match=r"--device=.*cpu, cuda, cuda:N \(the N-th CUDA GPU\) or mps"):
        check_device(given)


@NO_CUDA
@pytest.mark.parametrize("given", ["cuda", "cuda:1"])
def test_cuda_without_a_gpu_is_refused_saying_so(given):
    with pytest.raises(ConfigError, match=r"--device=.*sees no CUDA GPU \(torch.cuda.is_available\(\) is False\): use cpu"):
        check_device(given)


@pytest.mark.skipif(torch.backends.mps.is_available(), reason="this machine has MPS")
def test_mps_without_apple_silicon_is_refused_saying_so():
    with pytest.raises(ConfigError, match=r"no MPS device .*: use cpu"):
        check_device("mps")


@NO_CUDA
def test_loading_on_an_unusable_device_is_refused_before_the_folder_is_read(tmp_path):
    with pytest.raises(ConfigError, match="--device='cuda'"):
        load_model(tmp_path / "no such model", device="cuda")  # the device is named, not the missing folder


def test_a_model_loaded_on_the_cpu_says_where_it_decides(tmp_path):
    from core.policy.lm import load_lm_policy

    policy = load_lm_policy(lm_fixtures.save_trained(tmp_path / "model"), device="cpu")
    assert policy.describe()["device"] == "cpu" and policy.engine.device == torch.device("cpu")


def test_weights_larger_than_a_gpus_free_memory_are_refused_naming_both_sizes():
    gib = 1024 ** 3
    assert device_memory_problem(3 * gib, "cuda:0", 3 * gib) is None
    assert device_memory_problem(3 * gib, "cuda:0", None) is None  # unknown: not refused
    assert device_memory_problem(3 * gib, "cuda:0", 2 * gib) == (
        "its weights need 3.0 GiB but cuda:0 has 2.0 GiB free (torch.cuda.mem_get_info): load it in half precision "
        "with --dtype bfloat16, or use --device cpu")


@NO_CUDA
@pytest.mark.parametrize("command", [["eval", "--policy", "lm"], ["train", "--preset", "tiny"], ["studio", "--port", "7999"]])
def test_commands_refuse_an_unusable_device_before_any_work(command, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("LANGNAV_HOME", str(tmp_path / "home"))
    data = lm_fixtures.world().root
    extra = ["--out", str(tmp_path / "out")] if command[0] == "train" else []
    assert main([*command, "--data", str(data), *extra, "--device", "cuda"]) == 2
    assert "--device='cuda'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not (tmp_path / "home").exists()  # nothing trained, built or stored


def test_a_baseline_refuses_a_device(capsys):
    assert main(["eval", "--policy", "random", "--data", str(lm_fixtures.world().root), "--device", "cpu"]) == 2
    assert "--threads and --device apply to --policy lm only" in capsys.readouterr().err


def test_the_training_manifest_records_the_device(tmp_path):
    demos = tmp_path / "demos.jsonl"
    demos.write_text("".join(json.dumps(r.as_dict()) + "\n" for r in lm_fixtures.records()[:12]), encoding="utf-8")
    assert main(["train", "--demos", str(demos), "--out", str(tmp_path / "m"), "--preset", "tiny", "--epochs", "1",
                 "--vocab-size", "300", "--device", "cpu", "--json"]) == 0
    manifest = json.loads((tmp_path / "m" / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["machine"]["device"] == "cpu" and manifest["config"]["device"] == "cpu"
