import torch

from parkour_torchrl.modules.cnn_layers import ImageConv2d, MaxPool2x2


def test_the_student_cnn_pool_gives_max_pool2d_values_without_gradients_and_its_gradients_with_them():
    reference, pool = torch.nn.MaxPool2d(2, 2), MaxPool2x2()
    # ties (rounded values) and an odd height and width, as the 54 x 83 conv output has
    x = (torch.randn(3, 4, 11, 9) * 3).round()
    x[0, 0, 2, 2] = float("nan")
    with torch.no_grad():
        fast = pool(x)
    assert torch.equal(fast.nan_to_num(7.5), reference(x).nan_to_num(7.5)) and fast.shape == (3, 4, 5, 4)
    # with a gradient it is max_pool2d itself: the same gradient, ties to one input
    a, b = x.nan_to_num(0.0).requires_grad_(), x.nan_to_num(0.0).requires_grad_()
    grad_out = torch.randn(3, 4, 5, 4)
    pool(a).backward(grad_out)
    reference(b).backward(grad_out)
    assert torch.equal(a.grad, b.grad)


def test_the_student_cnn_first_conv_gives_conv2d_values_and_weight_gradients():
    torch.manual_seed(0)
    conv, reference = ImageConv2d(1, 8, 5), torch.nn.Conv2d(1, 8, 5)
    reference.load_state_dict(conv.state_dict())
    assert list(conv.state_dict()) == ["weight", "bias"]  # checkpoints of nn.Conv2d load as they are
    x = torch.rand(6, 1, 20, 17)
    out, expected = conv(x), reference(x)
    assert torch.equal(out, expected)  # the same conv2d forward
    grad_out = torch.randn_like(out)
    out.backward(grad_out)
    expected.backward(grad_out)
    torch.testing.assert_close(conv.weight.grad, reference.weight.grad, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(conv.bias.grad, reference.bias.grad, rtol=1e-4, atol=1e-5)
    # an image that needs its own gradient takes nn.Conv2d's path: that gradient too
    a, b = x.clone().requires_grad_(), x.clone().requires_grad_()
    conv(a).sum().backward()
    reference(b).sum().backward()
    torch.testing.assert_close(a.grad, b.grad)
    # the export traces it (deploy/export.py): the trace is nn.Conv2d's conv2d, no Python Function
    traced = torch.jit.trace(conv, x, check_trace=False)
    assert "ImageConvWeightGrad" not in str(traced.graph)
    torch.testing.assert_close(traced(x), expected.detach())
