"""Half-precision linear layers on the CPU, multiplied in float32 where that is faster.

A model loaded with ``--dtype bfloat16`` (or ``float16``) holds its weights in half precision. On
a CPU without oneDNN's half-precision matmuls (``torch.ops.mkldnn._is_mkldnn_bf16_supported()``
False: AVX2 only, like the project's AMD EPYC) PyTorch multiplies them through slow kernels. Per
4096 x 11008 weight, 2 threads, 2026-12-18:

* the forward ``x @ W.T`` over 128 rows took 3.5× as long in bfloat16 as converting ``W`` into a
  reused float32 buffer (10 ms) and multiplying there; that is break-even near 16 rows, and
  slower below;
* the backward's input gradient ``grad @ W`` took 42 s for 118 rows in bfloat16 (0.3 GFLOP/s, a
  reference kernel on one thread) against 0.3 s in float32.

So a 7B decision's scoring pass over 80–200 new tokens is 4–5.4× faster with float32 products
(`bench/bench_half_products.py`), while a one-token greedy pass would not be (it is memory-bound;
the conversion would double it). The shipped model's bfloat16 decisions: 26.3 → 11.5 ms.

`use_float32_products` gives every half-precision ``nn.Linear`` of a model (weights on the CPU,
the layer's own forward: `half_linears`) a forward that, where no gradient of its own weights is
wanted (inference; a frozen base while training), works so:

* a product over at least `MIN_ROWS` rows is computed from a float32 copy of the weight, held in
  one buffer per model (the largest weight's size: 525 MB for a 7B's 32001 × 4096 head);
* every other product stays in the layer's precision;
* the result is rounded back to the layer's precision, so the model's activations stay in it.

`core.policy.checkpoint.load_model` applies it where the CPU lacks native half-precision matmuls
(`slow_half_products`). Both kernels sum in float32 and round the result to the layer's precision,
in different orders, so log-probabilities differ by about bfloat16's own rounding, and neither is
the nearer to a float32 model's (a 1.1B-parameter LLaMA's summed log p: at most 0.19 apart, and
0.04–0.12 against 0.07–0.11 from float32's; `bench/bench_half_products.py --float32-reference`).

While training, `float32_input_gradients` gives the frozen ones a float32 input gradient from the
stored half-precision weight: `_FrozenLinear` saves the weight, never the shared buffer (which the
next layer overwrites), and copies it into the buffer again when the gradient is computed. It does
so on every CPU, whether or not their forward was sped up.
"""

from __future__ import annotations

import contextlib
import threading
from typing import Any, Iterator

import torch
import torch.nn.functional as F

HALF = (torch.bfloat16, torch.float16)
#: fewest rows (tokens × batch) of a product computed in float32: below, converting the weight costs
#: more than it saves (both scale with the weight's size, so this holds from the shipped model's
#: 128 × 384 weights to a 7B's 4096 × 11008)
MIN_ROWS = 16


def slow_half_products(dtype: torch.dtype) -> bool:
    """Whether this CPU's PyTorch lacks oneDNN's native matmuls for ``dtype`` (bfloat16 or
    float16), so that its products run through slower kernels than float32's."""
    if dtype == torch.bfloat16:
        return not torch.ops.mkldnn._is_mkldnn_bf16_supported()
    if dtype == torch.float16:
        return not torch.ops.mkldnn._is_mkldnn_fp16_supported()
    return False


class Float32Buffer:
    """One model's float32 copy of a weight at a time, shared by its layers; a lock keeps two
    threads (two studio requests) from writing it at once. Copied (``copy.deepcopy``) and pickled
    (``torch.save`` of a model, which cannot write a lock) as a new, empty one."""

    def __init__(self, min_rows: int = MIN_ROWS) -> None:
        self.min_rows = min_rows
        self._lock = threading.Lock()
        self._data: torch.Tensor | None = None

    def __deepcopy__(self, memo: dict) -> "Float32Buffer":
        return Float32Buffer(self.min_rows)

    def __reduce__(self) -> tuple:
        return Float32Buffer, (self.min_rows,)

    @property
    def elements(self) -> int:
        """How many float32 values the buffer holds (0 before its first product)."""
        return 0 if self._data is None else self._data.numel()

    def worth_it(self, rows: int) -> bool:
        """Whether a product over ``rows`` rows is faster in float32."""
        return rows >= self.min_rows

    @contextlib.contextmanager
    def holding(self, weight: torch.Tensor) -> Iterator[torch.Tensor]:
        """``weight`` in float32, in the buffer, for the duration (under the lock)."""
        with self._lock:
            if self._data is None or self._data.numel() < weight.numel():
                self._data = None  # free the smaller one first
                with torch.inference_mode(False):  # a normal tensor: usable inside inference mode and out
                    self._data = torch.empty(weight.numel(), dtype=torch.float32, device="cpu")
            with torch.no_grad():
                yield self._data[:weight.numel()].view(weight.shape).copy_(weight)


def _product(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None,
             buffer: Float32Buffer | None) -> torch.Tensor:
    """``F.linear(x, weight, bias)`` in ``x``'s precision, multiplied in float32 when ``buffer``
    says that is faster. Never records autograd history on the buffer."""
    rows = x.numel() // max(1, x.shape[-1])
    if buffer is None or weight.dtype not in HALF or not buffer.worth_it(rows):
        return F.linear(x, weight, bias)
    with buffer.holding(weight) as weight32:
        out = F.linear(x.float(), weight32, None if bias is None else bias.float())
    return out.to(x.dtype)


class _FrozenLinear(torch.autograd.Function):
    """`_product`, its weight and bias frozen; the input gradient in float32 from the saved weight."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None,
                buffer: Float32Buffer | None) -> torch.Tensor:
        ctx.save_for_backward(weight)
        ctx.input_dtype, ctx.buffer = x.dtype, buffer
        return _product(x, weight, bias, buffer)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, None, None, None]:
        if not ctx.needs_input_grad[0]:
            return None, None, None, None
        (weight,) = ctx.saved_tensors
        if ctx.buffer is None:
            return torch.matmul(grad.float(), weight.float()).to(ctx.input_dtype), None, None, None
        with ctx.buffer.holding(weight) as weight32:  # copied from the saved weight now, not left from the forward
            return torch.matmul(grad.float(), weight32).to(ctx.input_dtype), None, None, None


class HalfLinearForward:
    """The forward `use_float32_products` and `float32_input_gradients` set on a half-precision
    layer: `_product` with ``buffer`` (None: in the layer's precision); through `_FrozenLinear`
    when only the input's gradient is wanted; autograd's own product when the layer's weights train."""

    def __init__(self, layer: torch.nn.Linear, buffer: Float32Buffer | None) -> None:
        self.layer, self.buffer = layer, buffer

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        weight, bias = self.layer.weight, self.layer.bias
        if torch.is_grad_enabled():
            if _trained(self.layer):  # its own gradient wanted: autograd's products, unchanged
                return F.linear(x, weight, bias)
            if x.requires_grad:
                return _FrozenLinear.apply(x, weight, bias, self.buffer)
        return _product(x, weight, bias, self.buffer)


def _trained(layer: torch.nn.Linear) -> bool:
    return layer.weight.requires_grad or (layer.bias is not None and layer.bias.requires_grad)


def half_linears(model: Any) -> list[torch.nn.Linear]:
    """``model``'s plain ``nn.Linear`` layers whose weight is a half-precision tensor on the CPU,
    with the class's forward or a `HalfLinearForward` (not one another hook, such as
    accelerate's, set on the layer)."""
    found = []
    for module in model.modules():
        if type(module) is not torch.nn.Linear:  # PEFT's LoRA layers wrap one (their base_layer); subclasses may differ
            continue
        own = vars(module).get("forward")
        if own is not None and not isinstance(own, HalfLinearForward):  # another hook's forward: left as it is
            continue
        if module.weight.dtype in HALF and module.weight.device.type == "cpu":
            found.append(module)
    return found


def frozen_half_linears(model: Any) -> list[torch.nn.Linear]:
    """`half_linears` of ``model`` whose weight and bias are frozen (``requires_grad`` False)."""
    return [layer for layer in half_linears(model) if not _trained(layer)]


def use_float32_products(model: Any, only_where_slow: bool = True, min_rows: int = MIN_ROWS) -> int:
    """Give `half_linears` of ``model`` a forward that multiplies large products in float32
    wherever no gradient of the layer's own weights is wanted (inference, and a frozen base
    while training: the module docstring), sharing one `Float32Buffer`; with
    ``only_where_slow``, only on a CPU without native matmuls for their precision
    (`slow_half_products`). Returns how many layers now have it; `native_products` takes it off."""
    layers = [layer for layer in half_linears(model)
              if not only_where_slow or slow_half_products(layer.weight.dtype)]
    buffer = Float32Buffer(min_rows)
    for layer in layers:
        layer.forward = HalfLinearForward(layer, buffer)
    return len(layers)


def native_products(model: Any) -> int:
    """Take `use_float32_products` off ``model`` (its layers' own forward again); returns how many layers had it."""
    count = 0
    for module in model.modules():
        if isinstance(vars(module).get("forward"), HalfLinearForward):
            del module.forward
            count += 1
    return count


@contextlib.contextmanager
def float32_input_gradients(model: Any) -> Iterator[int]:
    """While inside, `frozen_half_linears` of ``model`` backpropagate in float32 (the module
    docstring); yields how many layers that is. Layers that had no `HalfLinearForward` get one
    for the duration (multiplying large products in float32 where `slow_half_products`), then
    their own forward back; those with `use_float32_products`' keep it."""
    layers = frozen_half_linears(model)
    added = [layer for layer in layers if "forward" not in vars(layer)]
    buffer = Float32Buffer() if any(slow_half_products(layer.weight.dtype) for layer in added) else None
    for layer in added:
        layer.forward = HalfLinearForward(layer, buffer if slow_half_products(layer.weight.dtype) else None)
    try:
        yield len(layers)
    finally:
        for layer in added:
            del layer.forward  # the instance attribute: the class's forward again


__all__ = ["Float32Buffer", "HalfLinearForward", "MIN_ROWS", "float32_input_gradients",
           "frozen_half_linears", "half_linears", "native_products", "slow_half_products", "use_float32_products"]
