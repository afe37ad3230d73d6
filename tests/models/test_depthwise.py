import pytest
import torch
import torch.nn.functional as F

from algt.models.depthwise import depthwise_conv2d


@pytest.mark.parametrize("kernel,stride,dilation", [(5, 1, 1), (5, 2, 1), (3, 1, 2), (5, 2, 2), (3, 2, 1)])
def test_depthwise_conv2d_gives_the_values_and_gradients_of_conv2d(kernel, stride, dilation):
    torch.manual_seed(0)
    x = torch.randn(3, 4, 13, 12, dtype=torch.float64, requires_grad=True)
    weight = torch.randn(4, 1, kernel, kernel, dtype=torch.float64, requires_grad=True)
    got = depthwise_conv2d(x, weight, (stride, stride), (dilation, dilation))
    want = F.conv2d(x, weight, None, stride, 0, dilation, 4)
    torch.testing.assert_close(got, want)
    grad = torch.randn_like(want)
    torch.testing.assert_close(torch.autograd.grad(got, (x, weight), grad),
                               torch.autograd.grad(want, (x, weight), grad))
    assert torch.autograd.gradcheck(lambda a, b: depthwise_conv2d(a, b, (stride, stride), (dilation, dilation)),
                                    (x[:1, :2, :9, :9].detach().requires_grad_(), weight[:2].detach().requires_grad_()))


def test_depthwise_conv2d_channels_last_float32_weight_gradient_is_within_rounding():
    torch.manual_seed(0)
    x = torch.randn(8, 48, 12, 12).to(memory_format=torch.channels_last).requires_grad_()
    weight = torch.randn(48, 1, 5, 5).to(memory_format=torch.channels_last).requires_grad_()
    grad = torch.randn(8, 48, 8, 8)
    got = torch.autograd.grad(depthwise_conv2d(x, weight), (weight,), grad)[0]
    want = torch.autograd.grad(F.conv2d(x, weight, groups=48), (weight,), grad)[0]
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-4)
