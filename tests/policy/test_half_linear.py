"""Frozen half-precision linear layers multiplied in float32 (`core.policy.half_linear`): the same
products as float32 ones rounded back, one shared buffer that backward never reads, the engine
still equal to plain passes, and ``load_model`` applying it where this CPU lacks native half matmuls."""

from __future__ import annotations

import copy

import pytest

torch = pytest.importorskip("torch")
import torch.nn.functional as F  # noqa: E402

from core.policy.engine import DecisionEngine  # noqa: E402
from core.policy.half_linear import (HalfLinearForward, float32_input_gradients, frozen_half_linears,  # noqa: E402
                                     native_products, slow_half_products, use_float32_products)
from tests import lm_fixtures  # noqa: E402
from tests.policy.test_engine import episode_prompts  # noqa: E402
from tests.policy.test_precision import engine_differences, half_copy  # noqa: E402


def _frozen(rows_in: int, rows_out: int, seed: int, dtype=torch.bfloat16) -> torch.nn.Linear:
    torch.manual_seed(seed)
    return torch.nn.Linear(rows_in, rows_out, bias=True).to(dtype).requires_grad_(False)


def _installed(model, min_rows=4):
    assert use_float32_products(model, only_where_slow=False, min_rows=min_rows) > 0
    return model


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
def test_a_large_product_is_the_float32_one_rounded_and_a_small_one_stays_native(dtype):
    layer = _frozen(512, 384, seed=1, dtype=dtype)
    many, few = torch.randn(2, 10, 512).to(dtype), torch.randn(1, 3, 512).to(dtype)
    native_many, native_few = layer(many), layer(few)
    as_float32 = F.linear(many.float(), layer.weight.float(), layer.bias.float()).to(dtype)
    _installed(layer, min_rows=4)
    forward = vars(layer)["forward"]
    assert isinstance(forward, HalfLinearForward)
    assert torch.equal(layer(few), native_few) and forward.buffer.elements == 0  # 3 rows: the layer's own kernel
    assert torch.equal(layer(many), as_float32) and forward.buffer.elements == 512 * 384  # 20 rows: float32
    assert layer(many).dtype == dtype
    assert native_products(layer) == 1 and torch.equal(layer(many), native_many)


def test_fewer_rows_than_min_rows_and_float32_layers_are_left_to_their_own_kernels():
    from core.policy.half_linear import MIN_ROWS

    layer = _frozen(64, 32, seed=2)
    native = layer(torch.ones(1, MIN_ROWS - 1, 64, dtype=torch.bfloat16))
    assert use_float32_products(layer, only_where_slow=False) == 1
    assert torch.equal(layer(torch.ones(1, MIN_ROWS - 1, 64, dtype=torch.bfloat16)), native)
    assert vars(layer)["forward"].buffer.elements == 0
    layer(torch.ones(1, MIN_ROWS, 64, dtype=torch.bfloat16))
    assert vars(layer)["forward"].buffer.elements == 64 * 32
    assert use_float32_products(torch.nn.Linear(8, 8).requires_grad_(False), only_where_slow=False) == 0
    trained = torch.nn.Linear(64, 64).to(torch.bfloat16)
    assert use_float32_products(trained, only_where_slow=False, min_rows=1) == 1
    x = torch.randn(20, 64, dtype=torch.bfloat16)
    with torch.no_grad():
        trained(x)
    assert vars(trained)["forward"].buffer.elements == 64 * 64  # no gradient wanted: float32
    trained(x).float().sum().backward()
    assert trained.weight.grad is not None  # its own gradient wanted: autograd's product


def test_backward_reads_each_layer_s_own_weight_not_the_shared_buffer():
    """Two frozen layers of one shape share the float32 buffer: the second's copy overwrites the
    first's. The input gradient must still come from each layer's own weight."""
    first, second = _frozen(48, 48, seed=3), _frozen(48, 48, seed=4)
    model = _installed(torch.nn.Sequential(first, second), min_rows=1)
    x = torch.randn(6, 48, dtype=torch.bfloat16, requires_grad=True)
    with float32_input_gradients(model) as layers:
        model(x).float().sum().backward()
    assert layers == 2
    middle = (torch.ones(6, 48) @ second.weight.float()).to(torch.bfloat16)
    expected = (middle.float() @ first.weight.float()).to(torch.bfloat16)
    assert torch.equal(x.grad, expected)
    assert all(isinstance(vars(layer)["forward"], HalfLinearForward) for layer in (first, second))  # kept on leaving


def test_an_installed_model_copies_with_a_buffer_of_its_own_and_finds_its_layers_again():
    model = _installed(torch.nn.Sequential(_frozen(16, 16, seed=5), _frozen(16, 16, seed=6)))
    clone = copy.deepcopy(model)
    assert vars(clone[0])["forward"].layer is clone[0]
    assert vars(clone[0])["forward"].buffer is not vars(model[0])["forward"].buffer
    assert frozen_half_linears(model) == list(model)  # its own forward counts as the layer's
    hooked = _frozen(4, 4, seed=7)
    hooked.forward = lambda x: x  # another hook's forward (accelerate's): left alone
    assert frozen_half_linears(hooked) == []


def test_an_installed_model_pickles_as_a_plain_one_does_with_a_buffer_of_its_own():
    """``torch.save(model)`` / ``pickle`` of a model loaded in bfloat16 (its buffer holds a lock,
    which pickle cannot write): the copy multiplies as the original, sharing one new buffer."""
    import io
    import pickle

    model = _installed(torch.nn.Sequential(_frozen(16, 16, seed=5), _frozen(16, 16, seed=6)))
    x = torch.randn(8, 16, dtype=torch.bfloat16)
    with torch.no_grad():
        expected = model(x)
    for clone in (pickle.loads(pickle.dumps(model)), _torch_save_load(model, io.BytesIO())):
        first, second = vars(clone[0])["forward"], vars(clone[1])["forward"]
        assert first.layer is clone[0] and first.buffer is second.buffer
        assert first.buffer is not vars(model[0])["forward"].buffer and first.buffer.min_rows == 4
        with torch.no_grad():
            assert torch.equal(clone(x), expected)


def _torch_save_load(model, file):
    torch.save(model, file)
    file.seek(0)
    return torch.load(file, weights_only=False)


def test_the_engine_with_float32_products_scores_as_plain_passes_of_the_same_model():
    half = half_copy(lm_fixtures.trained(), torch.bfloat16)
    native_engine = DecisionEngine(copy.deepcopy(half), lm_fixtures.tokenizer())
    worst, moved = engine_differences(_installed(half, min_rows=4), native_engine, episode_prompts()[0])
    assert worst < 2e-2
    assert 0 < moved < 5e-2  # other roundings than the native kernels', of bfloat16's size


def test_load_model_multiplies_in_float32_where_this_cpu_lacks_native_half_matmuls(tmp_path):
    from core.policy.checkpoint import load_model

    model = lm_fixtures.untrained(seed=3)
    model.save_pretrained(tmp_path, safe_serialization=True)
    lm_fixtures.tokenizer().save_pretrained(tmp_path)
    half, _ = load_model(tmp_path, dtype="bfloat16")
    linears = [m for m in half.modules() if type(m) is torch.nn.Linear]
    installed = [m for m in linears if isinstance(vars(m).get("forward"), HalfLinearForward)]
    assert linears and len(installed) == (len(linears) if slow_half_products(torch.bfloat16) else 0)
    full, _ = load_model(tmp_path)  # float32: nothing to speed up
    assert not any("forward" in vars(m) for m in full.modules())
