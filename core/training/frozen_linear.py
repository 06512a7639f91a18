"""The input gradient of a frozen half-precision linear layer on the CPU, computed in float32.

A LoRA over a base loaded in bfloat16 (``train --dtype bfloat16``) backpropagates through every
frozen ``nn.Linear`` of the base: autograd's input gradient is ``grad @ W`` with ``W`` in its
stored (out, in) layout, a bfloat16 matmul that PyTorch on a CPU without oneDNN's bfloat16
(``torch.ops.mkldnn._is_mkldnn_bf16_supported()`` False: the project's AVX2-only machine) runs
through its reference kernel (``cpublas_gemm_impl``, one thread whatever ``--threads``): 0.3 GFLOP/s
against 10 GFLOP/s for the forward's ``x @ W.T`` and 36 GFLOP/s for the same product in float32
(one 4096 x 11008 weight, 118 tokens, one thread, 2026-12-17). For the LLaMA-2-7B shape, one
LoRA step over a 117-token demonstration spent its forward in about three minutes, then was
killed after more than nine in its backward (1.5 TFLOP of these matmuls: about 85 minutes at
0.3 GFLOP/s); with this module the whole optimiser step took 192 s (`train` 273 s with loading
and saving; the machine shared with another job both times).

`float32_input_gradients` makes those layers compute that gradient from float32 copies of the
gradient and the weight (one weight at a time, freed at once), rounded back to the layer's
precision: the same sum the bfloat16 kernel forms (it accumulates in float32), in another order.
The forward pass is untouched, so training computes the logits the engine reads. It applies on
every CPU (float32 is exact enough everywhere; on one with native bfloat16 matmuls it may be slower
than they would be: not measured).
"""

from __future__ import annotations

import contextlib
from typing import Any, Iterator

import torch
import torch.nn.functional as F

HALF = (torch.bfloat16, torch.float16)


class _FrozenLinear(torch.autograd.Function):
    """``F.linear(x, weight, bias)``, its weight and bias frozen; the input gradient in float32."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        ctx.save_for_backward(weight)
        ctx.input_dtype = x.dtype
        return F.linear(x, weight, bias)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, None, None]:
        if not ctx.needs_input_grad[0]:
            return None, None, None
        (weight,) = ctx.saved_tensors
        return torch.matmul(grad.float(), weight.float()).to(ctx.input_dtype), None, None


def _frozen_forward(module: torch.nn.Linear, x: torch.Tensor) -> torch.Tensor:
    return _FrozenLinear.apply(x, module.weight, module.bias)


def slow_frozen_linears(model: Any) -> list[torch.nn.Linear]:
    """``model``'s plain ``nn.Linear`` layers whose weights (and bias) are frozen half-precision
    tensors on the CPU, their forward the class's (not one a hook set on the layer): those whose
    input gradient `float32_input_gradients` computes in float32."""
    found = []
    for module in model.modules():
        if type(module) is not torch.nn.Linear:  # PEFT's LoRA layers wrap one (their base_layer); subclasses may differ
            continue
        if "forward" in vars(module):  # a forward of its own (accelerate's hooks): left as it is
            continue
        weight, bias = module.weight, module.bias
        if (weight.dtype in HALF and weight.device.type == "cpu" and not weight.requires_grad
                and (bias is None or not bias.requires_grad)):
            found.append(module)
    return found


@contextlib.contextmanager
def float32_input_gradients(model: Any) -> Iterator[int]:
    """While inside, `slow_frozen_linears` of ``model`` backpropagate in float32 (see the module
    docstring); yields how many layers that is. Their own ``forward`` is restored on leaving."""
    import functools

    layers = slow_frozen_linears(model)
    for layer in layers:
        layer.forward = functools.partial(_frozen_forward, layer)
    try:
        yield len(layers)
    finally:
        for layer in layers:
            del layer.forward  # the instance attribute: the class's forward again


__all__ = ["float32_input_gradients", "slow_frozen_linears"]
