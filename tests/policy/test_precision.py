"""``--dtype``: loading a model in another precision, the engine there, and refusing weights that
cannot fit in memory before any is read. Tiny `LlamaForCausalLM`s saved to real folders."""

from __future__ import annotations

import copy

import pytest

torch = pytest.importorskip("torch")

from core.errors import ConfigError  # noqa: E402
from core.policy.checkpoint import CheckpointError, load_model  # noqa: E402
from core.policy.engine import DecisionEngine  # noqa: E402
from core.policy.lm import load_lm_policy  # noqa: E402
from core.policy.precision import available_memory, check_dtype, memory_problem, weights_bytes  # noqa: E402
from tests import lm_fixtures  # noqa: E402
from tests.policy.test_engine import episode_prompts, plain_logp  # noqa: E402

GIB = 1024 ** 3


def _saved(model, root):
    model.save_pretrained(root, safe_serialization=True)
    lm_fixtures.tokenizer().save_pretrained(root)
    return root


@pytest.fixture(scope="module")
def float32_dir(tmp_path_factory):
    return _saved(lm_fixtures.untrained(seed=3), tmp_path_factory.mktemp("float32"))


def _parameters(root) -> int:
    model, _ = load_model(root)
    return sum(p.numel() for p in model.parameters())


def test_a_precision_that_is_not_one_is_refused_naming_the_flag():
    assert check_dtype(None) == "auto" and check_dtype("bfloat16") == "bfloat16"
    with pytest.raises(ConfigError, match=r"--dtype='fp8': one of auto, float32, bfloat16, float16"):
        check_dtype("fp8")
    with pytest.raises(ConfigError, match="--dtype"):
        load_lm_policy(None, dtype="half")


def test_the_weights_load_in_the_precision_asked_and_as_saved_by_default(float32_dir, tmp_path):
    half = load_lm_policy(float32_dir, dtype="bfloat16")
    assert half.dtype == "bfloat16" and half.describe()["dtype"] == "bfloat16"
    assert {p.dtype for p in half.model.parameters()} == {torch.bfloat16}
    assert load_lm_policy(float32_dir).dtype == "float32"
    saved_half = _saved(lm_fixtures.untrained(seed=3).to(torch.bfloat16), tmp_path / "saved-bf16")
    assert load_lm_policy(saved_half).dtype == "bfloat16"  # auto: as saved
    assert load_lm_policy(saved_half, dtype="float32").dtype == "float32"


def test_weights_bytes_count_each_precision_from_the_files_headers(float32_dir, tmp_path):
    count = _parameters(float32_dir)
    assert weights_bytes(float32_dir, "float32") == weights_bytes(float32_dir, None) == 4 * count
    assert weights_bytes(float32_dir, "bfloat16") == weights_bytes(float32_dir, "float16") == 2 * count
    saved_half = _saved(lm_fixtures.untrained(seed=3).to(torch.float16), tmp_path / "saved-f16")
    assert weights_bytes(saved_half, "auto") == 2 * count and weights_bytes(saved_half, "float32") == 4 * count


def test_weights_that_cannot_fit_are_refused_with_the_precision_that_would(float32_dir):
    need = weights_bytes(float32_dir, "float32")
    assert memory_problem(float32_dir, "float32", need) is None and memory_problem(float32_dir, None, None) is None
    problem = memory_problem(float32_dir, "auto", need - 1)
    assert "in float32 (--dtype auto)" in problem and "load it in half precision with --dtype bfloat16" in problem
    assert "MemAvailable" in problem
    assert "use a machine with more memory" in memory_problem(float32_dir, "bfloat16", need // 2 - 1)


def test_half_precision_weights_count_the_float32_buffer_of_their_products_where_this_cpu_needs_it(float32_dir):
    from core.policy.half_linear import slow_half_products
    from core.policy.precision import product_buffer_bytes

    largest = max(p.numel() for p in load_model(float32_dir)[0].parameters())
    assert product_buffer_bytes(float32_dir, "float32") == product_buffer_bytes(float32_dir, "auto") == 0
    assert product_buffer_bytes(float32_dir, "bfloat16") == (4 * largest if slow_half_products(torch.bfloat16) else 0)
    need = weights_bytes(float32_dir, "bfloat16") + product_buffer_bytes(float32_dir, "bfloat16")
    assert memory_problem(float32_dir, "bfloat16", need) is None
    problem = memory_problem(float32_dir, "bfloat16", need - 1)
    assert problem and (("of it a float32 buffer for its products" in problem) == slow_half_products(torch.bfloat16))
    # weights moved to a GPU (--device) compute there: no buffer on this CPU
    assert memory_problem(float32_dir, "bfloat16", weights_bytes(float32_dir, "bfloat16"), computes_on_cpu=False) is None


def test_this_machine_s_available_memory_is_read_from_proc_meminfo():
    available = available_memory()
    total = sum(int(line.split()[1]) * 1024 for line in open("/proc/meminfo")
                if line.startswith(("MemTotal:", "SwapTotal:")))
    assert available is not None and 0 < available <= total


def test_loading_refuses_weights_larger_than_the_memory_left_before_reading_them(float32_dir, monkeypatch):
    import core.policy.precision as precision

    half = (weights_bytes(float32_dir, "bfloat16") + precision.product_buffer_bytes(float32_dir, "bfloat16")
            + precision.cpu_kv_cache(float32_dir, "bfloat16").need)
    monkeypatch.setattr(precision, "available_memory", lambda: half + 1)
    with pytest.raises(CheckpointError, match=rf"{float32_dir}: its weights need .* GiB in float32 .*--dtype bfloat16"):
        load_lm_policy(float32_dir)
    assert load_lm_policy(float32_dir, dtype="bfloat16").dtype == "bfloat16"


def test_loading_counts_the_kv_cache_of_a_long_prompt_beside_the_weights(float32_dir, monkeypatch):
    """The check counted the weights alone, while the engine also keeps the keys and values of
    the prompt it read (a LLaMA-2-7B's of 4096 tokens: 2 GiB in bfloat16): a model that fitted
    only just was killed while it decided. Now layers x 2 x KV heads x head dim x tokens x bytes
    of a `KV_TOKENS`-token prompt (at most the context) is counted, and named, beside them."""
    import core.policy.precision as precision
    from core.policy.precision import KV_TOKENS, DecisionMemory, kv_cache

    config = lm_fixtures.untrained(seed=3).config
    cache = kv_cache(float32_dir, "auto")
    head_dim = config.hidden_size // config.num_attention_heads
    assert cache == DecisionMemory(config.num_hidden_layers, config.num_key_value_heads, head_dim,
                            min(KV_TOKENS, config.max_position_embeddings), 4, config.hidden_size,
                            config.intermediate_size, 4)
    assert cache.bytes == config.num_hidden_layers * 2 * config.num_key_value_heads * head_dim * cache.tokens * 4
    assert kv_cache(float32_dir, "bfloat16").bytes == cache.bytes // 2
    llama_7b = DecisionMemory(32, 32, 128, 4096, 2)  # LLaMA-2-7B in bfloat16
    assert llama_7b.bytes == 2 * GIB and llama_7b.describe() == (
        "the KV cache of a 4096-token prompt 2.0 GiB (32 layers x 2 x 32 KV heads x 128 x 4096 tokens x 2 bytes)")
    weights = weights_bytes(float32_dir, "float32")
    assert memory_problem(float32_dir, "float32", weights) is None  # not deciding (a training's check): the weights
    problem = memory_problem(float32_dir, "float32", weights + cache.bytes - 1, decides=True)
    assert problem.startswith(f"its weights need 0.0 GiB in float32 (--dtype float32) and the KV cache of a {cache.tokens}"
                              f"-token prompt (the model's context) 0.0 GiB ({config.num_hidden_layers} layers x 2 x ")
    monkeypatch.setattr(precision, "available_memory", lambda: weights + cache.bytes - 1)
    with pytest.raises(CheckpointError, match=rf"{float32_dir}: its weights need .* and the KV cache of a {cache.tokens}-token"):
        load_lm_policy(float32_dir, threads=1)
    monkeypatch.setattr(precision, "available_memory", lambda: weights + cache.need)
    assert load_lm_policy(float32_dir, threads=1).dtype == "float32"
    from core.policy.device import device_memory_problem

    assert device_memory_problem(weights, "cuda:0", weights + cache.need, cache) is None
    assert f"and the KV cache of a {cache.tokens}-token prompt" in device_memory_problem(weights, "cuda:0", weights, cache)


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
def test_the_engine_in_half_precision_scores_as_plain_passes_in_it(dtype):
    """Through the cache, step by step, the half-precision engine matches uncached passes of the
    same half-precision model (its masks in the model's dtype); both differ from float32."""
    model = lm_fixtures.trained()
    half = half_copy(model, dtype)
    worst, moved = engine_differences(half, DecisionEngine(model, lm_fixtures.tokenizer()), [
        record for group in episode_prompts()[:2] for record in group])
    assert worst < 2e-2
    assert moved > 0  # the model really computed in half precision


def half_copy(model, dtype):
    """A copy of ``model`` (never converted in place: it may be the shared cached one) in ``dtype``."""
    half = type(model)(model.config).eval()
    half.load_state_dict(model.state_dict())
    return half.to(dtype)


def engine_differences(model, other, records) -> tuple[float, float]:
    """(largest |Δ log p| between the engine on ``model`` and uncached passes of ``model``, largest
    between it and the engine ``other``), over three answers of each of ``records``' prompts."""
    engine = DecisionEngine(model, lm_fixtures.tokenizer())
    worst, moved = 0.0, 0.0
    for record in records:
        answers = [record.answer, "Stop", "a hallway with a door"]
        result = engine.evaluate(record.prompt, answers)
        ids = engine.encode_prompt(record.prompt)
        for answer, (logp, _) in zip(answers, result.logps):
            worst = max(worst, abs(logp - plain_logp(model, engine, ids, answer)[0]))
        theirs = other.evaluate(record.prompt, answers)
        moved = max(moved, max(abs(a[0] - b[0]) for a, b in zip(result.logps, theirs.logps)))
    return worst, moved


def test_a_run_s_precision_is_its_stored_one_else_the_one_its_weights_were_saved_in(tmp_path):
    from core.policy.precision import run_precision

    (tmp_path / "config.json").write_text('{"model_type": "llama", "torch_dtype": "bfloat16"}')
    assert run_precision("float16", tmp_path) == "float16"
    assert run_precision(None, tmp_path) == "bfloat16"  # stored before runs kept one: loaded as saved
    assert run_precision(None, tmp_path / "gone") == "float32" and run_precision(None, "") == "float32"


def test_a_decision_whose_scores_overflowed_is_an_error_naming_the_step_not_a_nan_choice():
    """A float16 model whose values pass 65504 gives infinite or NaN log-probabilities: the
    decision is refused naming the instruction, the step and what to do, where before the agent
    moved by an argmax over NaNs and the run stored NaN probabilities."""
    from core.eval import run_rollouts
    from core.policy.lm import LMPolicy, ScoreError

    model = copy.deepcopy(lm_fixtures.trained())  # the shared fixture stays as it is: .to and mul_ work in place
    with torch.no_grad():
        model.model.norm.weight.mul_(1e5)
    policy = LMPolicy(model.to(torch.float16), lm_fixtures.tokenizer(), decode="score", model_dir="loud-model")
    dataset = lm_fixtures.world().dataset()
    episode, index = dataset.instructions("val_seen")[0]
    with pytest.raises(ScoreError, match=rf"^loud-model: {episode.instr_id(index)} step 1: the log-probabilities of \d+ "
                                         r"of \d+ options are not finite \(the first: '.+'\): in float16 the model's "
                                         r"values passed its range \(65504\)"):
        run_rollouts(dataset, [(episode, index)], policy)


def test_the_memory_check_counts_the_activations_of_the_first_pass_over_a_long_prompt(float32_dir, monkeypatch):
    """The check counted the weights and the KV cache of a 4096-token prompt, not the activations
    of the pass that reads it: measured, one decision of such a prompt held 0.17 GiB more for the
    shipped model, 0.77 GiB for a Llama-3.2-1B shape (a sixth of its float32 weights and cache),
    0.79 GiB for a LLaMA-2-7B one, so a model the check passed with less to spare could be
    killed deciding. Now tokens x (4 x intermediate + 4 x hidden) x bytes (float32 for half products
    run so on this CPU) and 3 x tokens² x bytes of masks are counted, and named."""
    import core.policy.precision as precision
    from core.policy.precision import DecisionMemory, kv_cache

    config = lm_fixtures.untrained(seed=3).config
    cache = kv_cache(float32_dir, "auto")
    assert (cache.hidden, cache.intermediate, cache.activation_item) == (config.hidden_size, config.intermediate_size, 4)
    assert cache.activations == cache.tokens * (4 * config.intermediate_size + 4 * config.hidden_size) * 4 + 3 * cache.tokens ** 2 * 4
    llama_1b = DecisionMemory(16, 8, 64, 4096, 4, 2048, 8192, 4)  # Llama-3.2-1B in float32: measured 0.77 GiB
    assert 0.77 * GIB < llama_1b.activations < 0.85 * GIB
    assert llama_1b.describe().endswith("4096 tokens x 4 bytes) and the activations of its first pass 0.8 GiB")
    weights = weights_bytes(float32_dir, "float32")
    problem = memory_problem(float32_dir, "float32", weights + cache.bytes, decides=True)
    assert problem is not None and " and the activations of its first pass " in problem
    assert memory_problem(float32_dir, "float32", weights + cache.need, decides=True) is None
    monkeypatch.setattr(precision, "available_memory", lambda: weights + cache.bytes)
    with pytest.raises(CheckpointError, match=r"and the activations of its first pass"):
        load_lm_policy(float32_dir, threads=1)
