"""``train --dtype``: a LoRA adapter trained over a base loaded in half precision (the only way the
public LangNav LLaMA-2-7B, 27 GB in float32, trains on a 24 GiB machine), the adapter itself in
float32; half precision refused where it would be trained; training that cannot fit in memory
refused before the demonstrations are made. Tiny `LlamaForCausalLM`s saved to real folders."""

from __future__ import annotations

import copy
import json

import pytest

torch = pytest.importorskip("torch")

from safetensors import safe_open  # noqa: E402

from app.cli import main  # noqa: E402
from core.errors import ConfigError  # noqa: E402
from core.policy.checkpoint import load_model  # noqa: E402
from core.policy.lm import load_lm_policy  # noqa: E402
from core.policy.precision import finetune_memory_problem, weights_bytes  # noqa: E402
from core.training.recipe import train_from_records  # noqa: E402
from core.training.trainer import TrainConfig  # noqa: E402
from tests import lm_fixtures  # noqa: E402

GIB = 1024 ** 3


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return lm_fixtures.save_trained(tmp_path_factory.mktemp("base"))


def _saved_dtypes(path) -> set:
    with safe_open(str(path), "pt") as weights:
        return {weights.get_tensor(key).dtype for key in weights.keys()}


def test_half_precision_is_refused_where_weights_would_train_in_it(base):
    with pytest.raises(ConfigError, match=r"dtype='bfloat16': half precision only for a frozen base, with --lora"):
        TrainConfig(base=str(base), dtype="bfloat16")  # a full finetune
    with pytest.raises(ConfigError, match=r"dtype='float32': only with --base: a model trained from scratch"):
        TrainConfig(dtype="float32")
    with pytest.raises(ConfigError, match=r"--dtype='half': one of auto, float32"):
        TrainConfig(base=str(base), lora_rank=4, dtype="half")
    assert TrainConfig(base=str(base), dtype="float32").dtype == "float32"  # a full finetune in float32: fine
    assert TrainConfig(base=str(base), lora_rank=4, dtype="float16").trains_adapter


def test_a_lora_over_a_bfloat16_base_trains_a_float32_adapter_that_loads(base, tmp_path):
    records = list(lm_fixtures.records())
    config = TrainConfig(base=str(base), lora_rank=4, epochs=2, lr=1e-2, val_fraction=0.2, dtype="bfloat16")
    manifest = train_from_records(records, tmp_path / "adapter", config)
    assert manifest["config"]["dtype"] == "bfloat16" and manifest["kind"] == "lora"
    assert 0 < manifest["metrics"]["val_loss"] < 5 and manifest["training"]["steps"] >= 2
    assert _saved_dtypes(tmp_path / "adapter" / "adapter_model.safetensors") == {torch.float32}
    policy = load_lm_policy(base, tmp_path / "adapter", dtype="bfloat16")
    assert policy.dtype == "bfloat16"
    further = train_from_records(records, tmp_path / "further", TrainConfig(
        base=str(base), adapter=str(tmp_path / "adapter"), epochs=1, lr=1e-2, val_fraction=0.0, dtype="bfloat16"))
    assert further["config"]["dtype"] == "bfloat16" and further["continued_from"]
    assert _saved_dtypes(tmp_path / "further" / "adapter_model.safetensors") == {torch.float32}


def test_the_bfloat16_base_is_what_trains_under_the_adapter(base, tmp_path, monkeypatch):
    """The base's frozen weights reach the optimiser's forward pass in bfloat16 (not float32
    silently): the training forward sees bfloat16 base layers and float32 LoRA layers."""
    import core.training.trainer as trainer

    seen = {}
    real_fit = trainer.fit

    def watching_fit(model, *args, **kwargs):
        seen["frozen"] = {p.dtype for p in model.parameters() if not p.requires_grad}
        seen["trained"] = {p.dtype for p in model.parameters() if p.requires_grad}
        return real_fit(model, *args, **kwargs)

    import core.training.recipe as recipe

    monkeypatch.setattr(recipe, "fit", watching_fit)
    train_from_records(list(lm_fixtures.records())[:20], tmp_path / "adapter",
                       TrainConfig(base=str(base), lora_rank=4, epochs=1, val_fraction=0.0, dtype="bfloat16"))
    assert seen == {"frozen": {torch.bfloat16}, "trained": {torch.float32}}


def test_an_adapter_over_a_half_precision_base_loads_unmerged_computing_what_training_ended_with(base, tmp_path,
                                                                                                   monkeypatch):
    """Merging a float32 adapter into bfloat16 weights would round what it learnt; over a
    half-precision base the loader keeps it apart (as it trained), so eval's logits are the trained
    model's, bit for bit. Over float32 weights it is merged, as before."""
    from peft import PeftModel

    import core.training.recipe as recipe

    ids = torch.tensor([[1, 5, 9, 14, 20, 30, 40, 50] * 3])
    seen = {}
    real_fit = recipe.fit

    def watching_fit(model, *args, **kwargs):
        figures = real_fit(model, *args, **kwargs)
        with torch.no_grad():
            seen["logits"] = model.eval()(input_ids=ids).logits.float()
        return figures

    monkeypatch.setattr(recipe, "fit", watching_fit)
    train_from_records(list(lm_fixtures.records())[:20], tmp_path / "adapter",
                       TrainConfig(base=str(base), lora_rank=4, epochs=1, lr=1e-2, val_fraction=0.0, dtype="bfloat16"))
    model, _ = load_model(base, tmp_path / "adapter", dtype="bfloat16")
    assert isinstance(model, PeftModel)
    assert {p.dtype for n, p in model.named_parameters() if "lora_" in n} == {torch.float32}
    with torch.no_grad():
        assert torch.equal(model(input_ids=ids).logits.float(), seen["logits"])
    merged, _ = load_model(base, tmp_path / "adapter", dtype="bfloat16", merge=True)
    with torch.no_grad():
        assert not torch.equal(merged(input_ids=ids).logits.float(), seen["logits"])  # rounded into bfloat16
    assert not isinstance(load_model(base, tmp_path / "adapter")[0], PeftModel)  # float32: merged
    from core.policy.engine import DecisionEngine
    from tests.policy.test_engine import episode_prompts, plain_logp

    engine = DecisionEngine(model, lm_fixtures.tokenizer())
    for record in episode_prompts()[0]:  # the engine's cached passes through the unmerged adapter
        answers = [record.answer, "Stop"]
        result, ids = engine.evaluate(record.prompt, answers), engine.encode_prompt(record.prompt)
        assert all(abs(logp - plain_logp(model, engine, ids, answer)[0]) < 2e-2
                   for answer, (logp, _) in zip(answers, result.logps))


def test_train_takes_dtype_and_refuses_a_half_precision_full_finetune(base, tmp_path, capsys):
    demos = tmp_path / "demos.jsonl"
    demos.write_text("".join(json.dumps(r.as_dict()) + "\n" for r in list(lm_fixtures.records())[:20]), encoding="utf-8")
    argv = ["train", "--demos", str(demos), "--base", str(base), "--epochs", "1", "--val-fraction", "0"]
    assert main([*argv, "--out", str(tmp_path / "full"), "--dtype", "bfloat16"]) == 2
    assert "error: --dtype='bfloat16': half precision only for a frozen base" in capsys.readouterr().err
    assert not (tmp_path / "full").exists()
    assert main([*argv, "--out", str(tmp_path / "lora"), "--lora", "4", "--dtype", "bfloat16", "--json"]) == 0
    manifest = json.loads(capsys.readouterr().out)
    assert manifest["config"]["dtype"] == "bfloat16"
    assert json.loads((tmp_path / "lora" / "manifest.json").read_text(encoding="utf-8"))["config"]["dtype"] == "bfloat16"


def test_a_full_finetune_counts_gradients_and_adam_moments(base):
    weights = weights_bytes(base, "float32")
    assert finetune_memory_problem(base, "auto", 4 * weights) is None
    assert finetune_memory_problem(base, "auto", None) is None  # unknown: not refused
    problem = finetune_memory_problem(base, "auto", 4 * weights - 1)
    assert problem.startswith(f"a full finetune holds its weights, their gradients and AdamW's two moments (4 x "
                              f"{weights / GIB:.1f} GiB = {4 * weights / GIB:.1f} GiB, activations aside)")
    assert problem.endswith(f"train a LoRA adapter instead (--lora 8 --dtype bfloat16: the base frozen, "
                            f"{weights / 2 / GIB:.1f} GiB)")
    assert finetune_memory_problem(base, "auto", weights // 4).endswith("use a machine with more memory")


def test_training_that_cannot_fit_is_refused_before_the_demonstrations(base, tmp_path, synthetic_world, capsys,
                                                                        monkeypatch):
    import app.commands.train as train_command
    import core.policy.precision as precision

    monkeypatch.setattr(train_command, "_data_info", lambda args: pytest.fail("demonstrations made before memory was checked"))
    weights = weights_bytes(base, "float32")
    monkeypatch.setattr(precision, "available_memory", lambda: 3 * weights)  # the base fits, a full finetune does not
    argv = ["train", "--data", str(synthetic_world.root), "--base", str(base), "--out", str(tmp_path / "out")]
    assert main(argv) == 2
    assert f"error: {base}: a full finetune holds its weights" in capsys.readouterr().err
    monkeypatch.setattr(precision, "available_memory", lambda: weights - 1)  # float32 no longer fits, bfloat16 does
    assert main([*argv, "--lora", "4"]) == 2
    err = capsys.readouterr().err
    assert f"error: {base}: its weights need" in err and "with --dtype bfloat16" in err
    assert not (tmp_path / "out").exists()


def test_a_full_finetune_of_a_half_precision_base_trains_in_float32(tmp_path):
    saved_half = tmp_path / "bf16-base"
    copy.deepcopy(lm_fixtures.trained()).to(torch.bfloat16).save_pretrained(saved_half, safe_serialization=True)
    lm_fixtures.tokenizer().save_pretrained(saved_half)
    config = TrainConfig(base=str(saved_half), epochs=1, val_fraction=0.0)
    assert config.base_dtype == "float32" and TrainConfig(base=str(saved_half), lora_rank=4).base_dtype == "auto"
    manifest = train_from_records(list(lm_fixtures.records())[:20], tmp_path / "tuned", config)
    assert manifest["model"]["dtype"] == "float32"  # AdamW's updates not rounded to bfloat16
    assert _saved_dtypes(tmp_path / "tuned" / "model.safetensors") == {torch.float32}
    lora = train_from_records(list(lm_fixtures.records())[:20], tmp_path / "lora",
                              TrainConfig(base=str(saved_half), lora_rank=4, epochs=1, val_fraction=0.0))
    assert lora["model"]["dtype"] == "bfloat16"  # a frozen base stays as saved


def _frozen_half_weights(model) -> dict:
    return {p.data_ptr(): name for name, p in model.named_parameters()
            if not p.requires_grad and p.dtype in (torch.bfloat16, torch.float16) and p.dim() == 2}


def test_the_backward_over_a_bfloat16_base_runs_no_bfloat16_matmul_against_a_frozen_weight(base, tmp_path, monkeypatch):
    """Autograd's input gradient of a frozen linear layer is ``grad @ W``, W in its stored layout: in
    bfloat16 on a CPU without native bfloat16 (AVX2) PyTorch's reference kernel runs it at 0.3
    GFLOP/s (36 in float32), so one LoRA step over the LLaMA-2-7B shape spent well over ten minutes
    in its backward. Training must run no such matmul: every matmul reading a frozen half-precision
    weight in its stored (out, in) layout is recorded while `fit` runs."""
    from torch.utils._python_dispatch import TorchDispatchMode

    import core.training.recipe as recipe

    class Matmuls(TorchDispatchMode):
        def __init__(self, frozen):
            super().__init__()
            self.frozen, self.slow, self.count = frozen, [], 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            operand = {torch.ops.aten.mm.default: 1, torch.ops.aten.addmm.default: 2}.get(func)
            if operand is not None:
                self.count += 1
                second = args[operand]
                if second.dtype in (torch.bfloat16, torch.float16) and second.is_contiguous() \
                        and second.data_ptr() in self.frozen:
                    self.slow.append(self.frozen[second.data_ptr()])
            return func(*args, **(kwargs or {}))

    seen = {}
    real_fit = recipe.fit

    def watching_fit(model, *args, **kwargs):
        with Matmuls(_frozen_half_weights(model)) as matmuls:
            figures = real_fit(model, *args, **kwargs)
        seen.update(slow=matmuls.slow, count=matmuls.count, frozen=len(matmuls.frozen))
        return figures

    monkeypatch.setattr(recipe, "fit", watching_fit)
    manifest = train_from_records(list(lm_fixtures.records())[:4], tmp_path / "adapter",
                                  TrainConfig(base=str(base), lora_rank=4, epochs=1, val_fraction=0.0, dtype="bfloat16"))
    assert manifest["training"]["steps"] >= 1 and seen["count"] > 0 and seen["frozen"] > 0
    assert seen["slow"] == []


def test_a_frozen_half_precision_linear_gets_its_input_gradient_in_float32():
    from core.policy.half_linear import float32_input_gradients, frozen_half_linears

    torch.manual_seed(0)
    frozen = torch.nn.Linear(48, 40, bias=True).to(torch.bfloat16).requires_grad_(False)
    trained = torch.nn.Linear(40, 8)  # float32 and trained: left alone
    model = torch.nn.Sequential(frozen, trained)
    assert frozen_half_linears(model) == [frozen]
    x = torch.randn(3, 48, dtype=torch.bfloat16, requires_grad=True)
    before = frozen(x)
    with float32_input_gradients(model) as layers:
        out = frozen(x)
        out.float().sum().backward()
    assert layers == 1 and torch.equal(out, before)  # the forward unchanged
    expected = (torch.ones(3, 40) @ frozen.weight.float()).to(torch.bfloat16)
    assert x.grad.dtype == torch.bfloat16 and torch.equal(x.grad, expected)
    assert "forward" not in vars(frozen)  # its own forward again
    assert frozen_half_linears(torch.nn.Linear(4, 4).to(torch.bfloat16)) == []  # trainable: not frozen
    hooked = torch.nn.Linear(4, 4).to(torch.bfloat16).requires_grad_(False)
    hooked.forward = lambda x: x  # a hook's forward on the layer itself (accelerate's): left alone
    with float32_input_gradients(hooked) as layers:
        assert layers == 0
    assert "forward" in vars(hooked)


def test_a_float16_base_that_overflows_stops_training_saying_why_and_saves_nothing(tmp_path):
    """A float16 base whose values pass 65504 (its range) gives an infinite loss: training stops
    at that step with an error naming float16 and bfloat16, instead of training NaN weights and
    saving them; in bfloat16 (float32's range) the same base trains."""
    from core.errors import LangNavError

    loud = tmp_path / "loud"
    model = copy.deepcopy(lm_fixtures.trained())  # the shared fixture stays as it is: .to and mul_ work in place
    with torch.no_grad():
        model.model.norm.weight.mul_(1e5)  # hidden states, and so logits, far beyond float16's range
    model.save_pretrained(loud, safe_serialization=True)
    lm_fixtures.tokenizer().save_pretrained(loud)
    records = list(lm_fixtures.records())[:8]
    from core.policy.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match=r"its logits on a 4-token input are not finite: in float16 the model's "
                                              r"values passed its range \(65504\) and overflowed: load it in bfloat16"):
        train_from_records(records, tmp_path / "half", TrainConfig(base=str(loud), lora_rank=4, epochs=1, val_fraction=0.0,
                                                                   dtype="float16"))  # refused as it loads: not "an encoder"
    assert not (tmp_path / "half").exists()
    from core.training.sequences import build_sequences
    from core.training.trainer import _step, collate

    half = copy.deepcopy(lm_fixtures.trained())  # the same overflow met mid-training (a prompt longer than the load check's)
    with torch.no_grad():
        half.model.norm.weight.mul_(1e5)
    half = half.to(torch.float16)
    sequences, _ = build_sequences(records, lm_fixtures.tokenizer())
    ids, labels = collate(sequences[:1], lm_fixtures.tokenizer().pad_token_id)
    lora = [p for p in half.parameters()][:1]
    with pytest.raises(LangNavError, match=r"training step 3 of 9: the loss is (nan|inf): nothing was saved; in float16 "
                                           r"the model's values passed its range"):
        _step(half, torch.optim.AdamW(lora, lr=1e-3), lora, ids, labels, True, "step 3 of 9")
    manifest = train_from_records(records, tmp_path / "bf16", TrainConfig(base=str(loud), lora_rank=4, epochs=1,
                                                                          val_fraction=0.0, dtype="bfloat16"))
    assert manifest["training"]["steps"] >= 1


def test_a_diverged_float32_step_names_the_learning_rate():
    from core.training.trainer import _divergence_advice

    model = lm_fixtures.untrained()
    optimiser = torch.optim.AdamW(model.parameters(), lr=0.5)
    assert _divergence_advice(model, optimiser) == "nothing was saved; lower --lr (the step's learning rate was 0.5)"
