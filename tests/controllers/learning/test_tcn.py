"""The causal TCN of the PPO adapter: shapes, causality, receptive field, last-frame pruning."""

from __future__ import annotations

import pytest
import torch

from controllers.learning.tcn import PAPER_DILATIONS, TCN, receptive_field
from exo_pin.exceptions import ParameterError, ShapeError

FEATURES = 7


@pytest.fixture(scope="module")
def net() -> TCN:
    torch.manual_seed(0)
    return TCN(FEATURES).double()


def test_receptive_field_value() -> None:
    # two convolutions per block, each adding (k - 1) d frames: 1 + 2 * 2 * (1 + 2 + 4 + 8)
    assert receptive_field(3, PAPER_DILATIONS) == 61
    assert TCN(FEATURES).receptive_field == 61
    assert receptive_field(3, (1, 1, 1, 1)) == 17


@pytest.mark.parametrize("lead", [(), (5,), (2, 3)])
def test_output_shape(net: TCN, lead: tuple[int, ...]) -> None:
    x = torch.randn(*lead, 50, FEATURES, dtype=torch.float64)
    assert net(x).shape == (*lead, 128)
    assert net.sequence(torch.randn(4, 50, FEATURES, dtype=torch.float64)).shape == (4, 50, 128)


@pytest.mark.parametrize("frames", [1, 2, 13, 50, 61, 80])
def test_last_frame_equals_full_sequence(net: TCN, frames: int) -> None:
    x = torch.randn(3, frames, FEATURES, dtype=torch.float64)
    torch.testing.assert_close(net(x), net.sequence(x)[:, -1], rtol=1e-12, atol=1e-12)


def test_causal_perturbation(net: TCN) -> None:
    x = torch.randn(2, 50, FEATURES, dtype=torch.float64)
    base = net.sequence(x)
    for t in (0, 10, 30, 48):
        y = x.clone()
        y[:, t + 1 :] += torch.randn_like(y[:, t + 1 :])
        out = net.sequence(y)
        assert torch.equal(out[:, : t + 1], base[:, : t + 1]), f"frame {t} saw a later frame"
        assert not torch.allclose(out[:, t + 1], base[:, t + 1])


def test_causal_gradients(net: TCN) -> None:
    x = torch.randn(1, 50, FEATURES, dtype=torch.float64, requires_grad=True)
    t = 25
    net.sequence(x)[0, t].sum().backward()
    grad = x.grad[0].abs().sum(-1)
    assert torch.all(grad[t + 1 :] == 0.0), "gradient flows from a future frame"
    assert torch.all(grad[: t + 1] > 0.0), "an earlier frame inside the field has no influence"


def test_newest_output_depends_on_all_50_frames(net: TCN) -> None:
    x = torch.randn(1, 50, FEATURES, dtype=torch.float64, requires_grad=True)
    net(x).sum().backward()
    assert torch.all(x.grad[0].abs().sum(-1) > 0.0)


@pytest.mark.parametrize("use_forward", [True, False])
def test_receptive_field_edge(net: TCN, use_forward: bool) -> None:
    frames = 90
    first_seen = frames - net.receptive_field  # index 29: the oldest frame in the field

    def newest(z: torch.Tensor) -> torch.Tensor:
        return net(z) if use_forward else net.sequence(z)[:, -1]

    x = torch.randn(1, frames, FEATURES, dtype=torch.float64)
    base = newest(x)
    y = x.clone()
    y[:, :first_seen] += 10.0 * torch.randn_like(y[:, :first_seen])
    assert torch.equal(newest(y), base), "a frame older than the receptive field mattered"
    y = x.clone()
    y[:, first_seen] += 1.0
    assert not torch.allclose(newest(y), base), "the oldest frame of the field has no effect"
    g = x.clone().requires_grad_(True)
    newest(g).sum().backward()
    grad = g.grad[0].abs().sum(-1)
    assert torch.all(grad[:first_seen] == 0.0)
    assert grad[first_seen] > 0.0


def test_bad_arguments() -> None:
    with pytest.raises(ParameterError, match="equal length"):
        TCN(FEATURES, channels=(16, 32), dilations=(1,))
    with pytest.raises(ParameterError, match="kernel_size"):
        TCN(FEATURES, kernel_size=1)
    with pytest.raises(ParameterError, match="in_features"):
        TCN(0)
    with pytest.raises(ShapeError, match=r"expected \(\.\.\., frames, 7\)"):
        TCN(FEATURES)(torch.zeros(3, 50, 6))
    with pytest.raises(ShapeError, match="expected"):
        TCN(FEATURES).sequence(torch.zeros(50, FEATURES))


def test_first_call_in_inference_mode_then_training() -> None:
    net = TCN(FEATURES)
    x = torch.randn(2, 50, FEATURES)
    with torch.inference_mode():
        expected = net(x)
    out = net(x)
    out.sum().backward()  # the cached frame plan must not be an inference tensor
    torch.testing.assert_close(out.detach(), expected)
