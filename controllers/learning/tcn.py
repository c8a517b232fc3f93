"""A causal Temporal Convolutional Network (Bai, Kolter and Koltun, 2018) for stacked frames.

The paper's PPO adapter (section 4) reads the last 50 frames of the state through "a TCN with four
residual blocks with 16, 32, 64, 128 channels and kernel size 3", receptive field 61. This module
builds exactly that: each residual block holds two dilated causal convolutions (kernel ``k``,
dilation ``d``, left padding ``(k - 1) d`` so no output sees a later frame) with ReLU, plus a
1x1 convolution on the skip path when the channel count changes. The output is the last frame's
feature vector (the newest frame).

Receptive field: each convolution adds ``(k - 1) d`` frames, so with two per block

    R = 1 + 2 (k - 1) sum(d) = 1 + 2 * 2 * (1 + 2 + 4 + 8) = 61

for the default dilations ``(1, 2, 4, 8)``: the last output depends on the last 61 frames, which
covers the 50 stacked frames (``tests/test_tcn.py`` checks the value by perturbing frames and by
gradients).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import torch
from torch import nn

from exo_pin.exceptions import ParameterError, ShapeError

#: The paper's channel counts of the four residual blocks.
PAPER_CHANNELS = (16, 32, 64, 128)
#: Dilations whose receptive field (61 frames) is the paper's.
PAPER_DILATIONS = (1, 2, 4, 8)
#: Kernel size of every convolution.
PAPER_KERNEL_SIZE = 3


def receptive_field(kernel_size: int, dilations: Sequence[int], convs_per_block: int = 2) -> int:
    """Frames that one output of the TCN depends on: ``1 + convs (k - 1) sum(d)``."""
    return 1 + convs_per_block * (kernel_size - 1) * sum(int(d) for d in dilations)


class CausalConv1d(nn.Conv1d):
    """A 1-D convolution padded on the left only, so output ``t`` sees inputs ``<= t``.

    Input and output have shape ``(batch, channels, frames)`` and the same number of frames.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, dilation: int):
        super().__init__(in_channels, out_channels, kernel_size, dilation=dilation)
        self.left_padding = (kernel_size - 1) * dilation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(nn.functional.pad(x, (self.left_padding, 0)))


class ResidualBlock(nn.Module):
    """Two dilated causal convolutions with ReLU, added to the (1x1-projected) input."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, dilation: int):
        super().__init__()
        self.conv1 = CausalConv1d(in_channels, out_channels, kernel_size, dilation)
        self.conv2 = CausalConv1d(out_channels, out_channels, kernel_size, dilation)
        self.skip: nn.Module = (
            nn.Conv1d(in_channels, out_channels, 1)
            if in_channels != out_channels
            else nn.Identity()
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.conv1(x))
        y = self.conv2(y)
        return torch.relu(y + self.skip(x))


class TCN(nn.Module):
    """Causal TCN over stacked frames; returns the newest frame's features.

    Args:
        in_features: Features per frame.
        channels: Output channels of each residual block (the paper: 16, 32, 64, 128).
        kernel_size: Kernel size of every convolution (the paper: 3).
        dilations: Dilation of each block (default 1, 2, 4, 8: receptive field 61 frames).

    Shapes:
        Input ``(..., frames, in_features)`` (frames oldest first, the newest last), any number of
        leading batch dimensions (none included). Output ``(..., channels[-1])``.
    """

    def __init__(
        self,
        in_features: int,
        channels: Sequence[int] = PAPER_CHANNELS,
        kernel_size: int = PAPER_KERNEL_SIZE,
        dilations: Sequence[int] = PAPER_DILATIONS,
    ) -> None:
        super().__init__()
        if not isinstance(in_features, int) or in_features < 1:
            raise ParameterError(f"in_features={in_features!r} must be an integer >= 1")
        channels, dilations = tuple(channels), tuple(dilations)
        if len(channels) == 0 or len(channels) != len(dilations):
            raise ParameterError(
                f"channels={channels} and dilations={dilations} must be non-empty and of equal "
                "length (one per residual block)"
            )
        if any(int(c) < 1 for c in channels) or any(int(d) < 1 for d in dilations):
            raise ParameterError(f"{channels=} and {dilations=} must be positive integers")
        if not isinstance(kernel_size, int) or kernel_size < 2:
            raise ParameterError(f"kernel_size={kernel_size!r} must be an integer >= 2")
        self.in_features = in_features
        self.out_features = int(channels[-1])
        self.receptive_field = receptive_field(kernel_size, dilations)
        blocks = []
        previous = in_features
        for width, dilation in zip(channels, dilations, strict=True):
            blocks.append(ResidualBlock(previous, int(width), kernel_size, int(dilation)))
            previous = int(width)
        self.blocks = nn.Sequential(*blocks)
        self._plans: dict[int, tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]] = {}

    def sequence(self, frames: torch.Tensor) -> torch.Tensor:
        """Features at every frame, shape ``(batch, frames, channels[-1])`` (causal)."""
        if frames.dim() != 3 or frames.shape[-1] != self.in_features:
            raise ShapeError(
                f"frames has shape {tuple(frames.shape)}; expected (batch, frames, "
                f"{self.in_features})"
            )
        return self.blocks(frames.transpose(1, 2)).transpose(1, 2)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        if frames.dim() < 2 or frames.shape[-1] != self.in_features or frames.shape[-2] < 1:
            raise ShapeError(
                f"frames has shape {tuple(frames.shape)}; expected (..., frames, "
                f"{self.in_features}) with at least one frame"
            )
        lead = frames.shape[:-2]
        flat = frames.reshape(-1, *frames.shape[-2:])
        out = self._last_frame(flat)
        return out.reshape(*lead, self.out_features)

    # --- the newest frame only ---------------------------------------------------------------
    def _convs(self) -> list[CausalConv1d]:
        blocks = [cast(ResidualBlock, block) for block in self.blocks]
        return [conv for block in blocks for conv in (block.conv1, block.conv2)]

    def _plan(self, n_frames: int) -> tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]:
        """Which frames each convolution must compute so that the newest output is exact.

        Offsets count back from the newest frame (offset 0). Walking the layers from the output
        down, a convolution of dilation ``d`` that must produce offsets ``P`` reads offsets
        ``P + j d`` (``j < k``); an offset ``>= n_frames`` is its zero left padding. Returns the
        frame indices of the first layer's input rows and, per convolution, the gather index of
        its taps into its input rows (row ``len(rows)`` is the zero padding) and, for the second
        convolution of a block, the rows of its outputs in the block's input (the skip path).
        """
        if n_frames not in self._plans:
            # normal tensors even when first called under torch.inference_mode (they are reused
            # in autograd later)
            with torch.inference_mode(False):
                self._plans[n_frames] = self._build_plan(n_frames)
        return self._plans[n_frames]

    def _build_plan(
        self, n_frames: int
    ) -> tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]:
        convs = self._convs()
        needed = [[0]]  # from the last conv's output down to the first conv's input
        for conv in reversed(convs):
            step, k = conv.dilation[0], conv.kernel_size[0]
            needed.append(
                sorted(
                    {p + j * step for p in needed[-1] for j in range(k) if p + j * step < n_frames}
                )
            )
        needed.reverse()  # needed[i]: input offsets of conv i; needed[i + 1]: its outputs
        layers = []
        for i, conv in enumerate(convs):
            step, k = conv.dilation[0], conv.kernel_size[0]
            ins, outs = needed[i], needed[i + 1]
            row = {p: r for r, p in enumerate(ins)}
            # torch's tap j (0 = oldest) reads the input at offset p + (k - 1 - j) d
            taps = [row.get(p + (k - 1 - j) * step, len(ins)) for p in outs for j in range(k)]
            skip: list[int] = []
            if i % 2 == 1:
                block_rows = {p: r for r, p in enumerate(needed[i - 1])}
                skip = [block_rows[p] for p in outs]
            layers.append((torch.tensor(taps), torch.tensor(skip, dtype=torch.long)))
        frame_index = torch.tensor([n_frames - 1 - p for p in needed[0]])
        return frame_index, layers

    def _last_frame(self, flat: torch.Tensor) -> torch.Tensor:
        """The newest frame's output of :meth:`sequence`, computing only what it depends on.

        About ten times fewer multiply-adds than the full sequence for 50 frames and the paper's
        dilations; equal to ``sequence(flat)[:, -1]`` (tested).
        """
        batch, n_frames, _ = flat.shape
        frame_index, layers = self._plan(n_frames)
        h = flat[:, frame_index, :]
        block_input = h
        for i, (conv, (taps, skip_rows)) in enumerate(zip(self._convs(), layers, strict=True)):
            k = conv.kernel_size[0]
            padded = torch.cat([h, h.new_zeros(batch, 1, h.shape[-1])], dim=1)
            gathered = padded[:, taps, :].reshape(batch, taps.numel() // k, k * conv.in_channels)
            weight = conv.weight.permute(2, 1, 0).reshape(k * conv.in_channels, conv.out_channels)
            y = gathered @ weight
            if conv.bias is not None:
                y = y + conv.bias
            if i % 2 == 0:
                h = torch.relu(y)
            else:
                block = cast(ResidualBlock, self.blocks[i // 2])
                skip = block.skip(block_input[:, skip_rows, :].transpose(1, 2))
                h = torch.relu(y + skip.transpose(1, 2))
                block_input = h
        return h[:, 0, :]
