"""A depthwise convolution whose weight gradient is computed as a depthwise convolution.

On a CPU, oneDNN's weight gradient of a 5 x 5 depthwise convolution is ~13x slower than the
convolution itself (8 x 1152 x 8 x 8 maps: 14 ms against 1 ms; docs/performance.md), and it is a
tenth of EfficientNet-Lite0's training step. The same gradient is a depthwise convolution of the
input by the output gradient, one group per (sample, channel), summed over the samples:

    dW[c, i, j] = sum_b sum_(h, w) g[b, c, h, w] * x[b, c, s*h + d*i, s*w + d*j]

(stride s, dilation d), which oneDNN runs ~2.5x faster. The input gradient is PyTorch's own.
Only the gradient's arithmetic order differs (float rounding).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["depthwise_conv2d"]


class _DepthwiseConv2d(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, stride, dilation):
        ctx.save_for_backward(x, weight)
        ctx.stride, ctx.dilation = stride, dilation
        return F.conv2d(x, weight, None, stride, 0, dilation, x.shape[1])

    @staticmethod
    def backward(ctx, grad):
        x, weight = ctx.saved_tensors
        grad_x = grad_weight = None
        batch, channels, height, width = x.shape
        if ctx.needs_input_grad[0]:
            grad_x = torch.ops.aten.convolution_backward(
                grad, x, weight, None, ctx.stride, (0, 0), ctx.dilation, False, (0, 0), channels,
                (True, False, False))[0]
        if ctx.needs_input_grad[1]:
            kh, kw = weight.shape[-2:]
            images = x.transpose(0, 1).reshape(1, channels * batch, height, width)
            kernels = grad.transpose(0, 1).reshape(channels * batch, 1, *grad.shape[-2:])
            per_sample = F.conv2d(images, kernels, None, ctx.dilation, 0, ctx.stride, channels * batch)
            grad_weight = per_sample[..., :kh, :kw].reshape(channels, batch, kh, kw).sum(1, keepdim=True)
        return grad_x, grad_weight, None, None


def depthwise_conv2d(x: torch.Tensor, weight: torch.Tensor, stride=(1, 1), dilation=(1, 1)) -> torch.Tensor:
    """``F.conv2d(x, weight, stride=stride, dilation=dilation, groups=C)`` without padding or bias,
    x (B, C, H, W), weight (C, 1, kh, kw): the same values, the weight gradient computed as above."""
    return _DepthwiseConv2d.apply(x, weight, tuple(stride), tuple(dilation))
