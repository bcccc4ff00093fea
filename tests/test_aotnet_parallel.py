"""`parallel.both` and the perception stages that use it: the same results side by side as one after
the other, the caller's grad mode in the second thread, and errors reaching the caller."""

import threading

import pytest
import torch

from agents.aotnet import parallel
from agents.aotnet.encoder import EncoderConfig
from agents.aotnet.model import KinematicNet
from agents.aotnet.segment import segment_moving


def test_both_returns_in_order_and_runs_the_second_in_another_thread_only_when_parallel(monkeypatch):
    name = lambda: threading.current_thread().name  # noqa: E731
    monkeypatch.setattr(parallel, "PARALLEL", True)
    first, second = parallel.both(name, name)
    assert first == threading.current_thread().name and second != first
    monkeypatch.setattr(parallel, "PARALLEL", False)
    assert parallel.both(name, name) == (first, first)
    assert parallel.both(lambda: 1, lambda: 2) == (1, 2)


@pytest.mark.parametrize("grad", [True, False])
def test_the_second_thread_computes_under_the_callers_grad_mode(grad, monkeypatch):
    monkeypatch.setattr(parallel, "PARALLEL", True)
    x = torch.tensor([1.0, 2.0], requires_grad=True)
    with torch.set_grad_enabled(grad):
        a, b = parallel.both(lambda: 2 * x, lambda: 3 * x)
    assert a.requires_grad is grad and b.requires_grad is grad
    if grad:  # and the graph built in the other thread backpropagates
        (a + b).sum().backward()
        assert torch.equal(x.grad, torch.tensor([5.0, 5.0]))


def test_an_error_in_the_second_thread_reaches_the_caller(monkeypatch):
    monkeypatch.setattr(parallel, "PARALLEL", True)

    def fail():
        raise ValueError("second failed")
    with pytest.raises(ValueError, match="second failed"):
        parallel.both(lambda: 1, fail)


def _moved_box_clouds():
    """A plane with a box on it, the box slid 10 cm: (initial (N, 3), final (N, 3), eye (3,))."""
    g = torch.Generator().manual_seed(0)
    plane = torch.rand(1500, 3, generator=g) * torch.tensor([1.0, 1.0, 0.0])
    box = torch.rand(500, 3, generator=g) * 0.2 + torch.tensor([0.3, 0.3, 0.0])
    return torch.cat([plane, box]), torch.cat([plane, box + torch.tensor([0.1, 0.0, 0.0])]), torch.tensor([0.5, 0.5, 2.0])


@pytest.mark.parametrize("with_eye", [True, False])
def test_segmentation_side_by_side_is_segmentation_one_side_after_the_other(with_eye, monkeypatch):
    initial, final, eye = _moved_box_clouds()
    eye = eye if with_eye else None
    monkeypatch.setattr(parallel, "PARALLEL", True)
    a = segment_moving(initial, final, eye)
    monkeypatch.setattr(parallel, "PARALLEL", False)
    b = segment_moving(initial, final, eye)
    assert a.initial_mask.any() and a.final_mask.any()
    for field in ("initial_mask", "final_mask", "changed_initial", "changed_final", "spacing_initial"):
        assert torch.equal(getattr(a, field), getattr(b, field)), field
    assert a.radius == b.radius


def test_the_kinematic_net_encodes_its_two_clouds_side_by_side_to_the_same_outputs(monkeypatch):
    torch.manual_seed(0)
    net = KinematicNet(EncoderConfig.preset("tiny")).eval()
    initial, final = torch.randn(2, 300, 3), torch.randn(2, 400, 3)
    monkeypatch.setattr(parallel, "PARALLEL", True)
    with torch.no_grad():
        a, b = net(initial, final, side_by_side=True), net(initial, final)
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
