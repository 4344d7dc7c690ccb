"""The connection classifier: a temporal convolutional network over one pair's IMU inputs.

The paper (Sec. V-B, "Connection classification") trains a TCN (Lea et al., CVPR 2017, citing
the temporal convolutional networks of action segmentation) with 6 layers of channels
``[8, 8, 16, 16, 32, 32]``, kernel size 25 and dropout 0.2. The network here is the generic
residual TCN of Bai, Kolter and Koltun ("An empirical evaluation of generic convolutional and
recurrent networks for sequence modeling", 2018), whose parameters are exactly those three:
layer ``l`` (0-based) is a residual block of two dilated 1-D convolutions with dilation
``2^l``, each followed by ReLU and dropout, with a 1x1 convolution on the skip path where the
channel count changes; a final 1x1 convolution gives two logits (apart, connected) per sample.

Shapes: input (B, C_in, G) (batch, input channels, samples), output (B, 2, G). Convolutions
are zero-padded so that the output keeps every sample. A batch of sequences of unequal lengths
passes ``inside`` (B, G), true on each sequence's own samples: every layer's output is zeroed
outside them, so that each layer's next convolution sees zeros past a sequence's end, as it does
when the sequence is alone; a padded sequence's outputs then equal its outputs alone (the
receptive field is longer than a video, so without it every training sample would read the
padding's activations, which inference never sees). ``causal=False`` (the default, an
offline recogniser) centres each kernel; ``causal=True`` pads on the left only, so sample ``g``
sees samples ``<= g`` only. The receptive field is ``1 + 2 (k - 1) (2^L - 1)`` samples
(:func:`receptive_field`): 3,025 for the paper's network, 605 s at the default 5 Hz.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

from factorasm.errors import FactorConfigError


@dataclass(frozen=True)
class TcnConfig:
    """The network's shape: ``channels`` per layer, ``kernel_size`` (odd, so a centred kernel
    has a middle), ``dropout`` in [0, 1), ``causal``, and ``inputs`` (C_in, set by the
    features)."""

    channels: tuple[int, ...] = (8, 8, 16, 16, 32, 32)
    kernel_size: int = 25
    dropout: float = 0.2
    causal: bool = False
    inputs: int = 2

    def __post_init__(self) -> None:
        channels = tuple(self.channels)
        if not channels or any(isinstance(c, bool) or not isinstance(c, int) or c < 1 for c in channels):
            raise FactorConfigError(f"tcn channels must be a non-empty list of integers >= 1, got {list(self.channels)}",
                                    "channels")
        object.__setattr__(self, "channels", channels)
        if isinstance(self.kernel_size, bool) or not isinstance(self.kernel_size, int) or self.kernel_size < 1 \
                or self.kernel_size % 2 == 0:
            raise FactorConfigError(f"tcn kernel_size must be an odd integer >= 1, got {self.kernel_size!r}", "kernel_size")
        if isinstance(self.dropout, bool) or not isinstance(self.dropout, (int, float)) or not 0 <= self.dropout < 1:
            raise FactorConfigError(f"tcn dropout must be a number in [0, 1), got {self.dropout!r}", "dropout")
        if not isinstance(self.causal, bool):
            raise FactorConfigError(f"tcn causal must be true or false, got {self.causal!r}", "causal")
        if isinstance(self.inputs, bool) or not isinstance(self.inputs, int) or self.inputs < 1:
            raise FactorConfigError(f"tcn inputs must be an integer >= 1, got {self.inputs!r}", "inputs")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields (``channels`` as a list)."""
        values = asdict(self)
        values["channels"] = list(self.channels)
        return values

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> TcnConfig:
        """From a model file's ``[factors.imu_connection.tcn]`` table or a checkpoint's config;
        an unknown key is a :class:`FactorConfigError` naming it and the valid ones."""
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(values) - known)
        if unknown:
            raise FactorConfigError(f"tcn has no setting {unknown[0]!r}; settings: {', '.join(sorted(known))}", unknown[0])
        given = dict(values)
        if "channels" in given:
            if not isinstance(given["channels"], (list, tuple)):
                raise FactorConfigError(f"tcn channels must be a list of integers >= 1, got {given['channels']!r}",
                                        "channels")
            given["channels"] = tuple(given["channels"])
        return cls(**given)


def receptive_field(config: TcnConfig) -> int:
    """Samples an output sample depends on: ``1 + 2 (k - 1) (2^L - 1)``."""
    return 1 + 2 * (config.kernel_size - 1) * (2 ** len(config.channels) - 1)


class _Block(nn.Module):
    """Two dilated convolutions with ReLU and dropout, plus the (1x1 where needed) skip path."""

    def __init__(self, inputs: int, outputs: int, kernel_size: int, dilation: int, dropout: float, causal: bool):
        super().__init__()
        reach = (kernel_size - 1) * dilation
        self.padding = (reach, 0) if causal else (reach // 2, reach // 2)
        self.first = nn.Conv1d(inputs, outputs, kernel_size, dilation=dilation)
        self.second = nn.Conv1d(outputs, outputs, kernel_size, dilation=dilation)
        self.dropout = nn.Dropout(dropout)
        self.skip = nn.Conv1d(inputs, outputs, 1) if inputs != outputs else nn.Identity()

    def forward(self, x: torch.Tensor, inside: torch.Tensor | None) -> torch.Tensor:
        """(B, C_in, G) -> (B, C_out, G); ``inside`` (B, 1, G) zeroes each output past its end."""
        y = _within(self.dropout(torch.relu(self.first(nn.functional.pad(x, self.padding)))), inside)
        y = _within(self.dropout(torch.relu(self.second(nn.functional.pad(y, self.padding)))), inside)
        return _within(torch.relu(y + self.skip(x)), inside)


def _within(x: torch.Tensor, inside: torch.Tensor | None) -> torch.Tensor:
    """``x`` zeroed where ``inside`` (broadcast over channels) is 0; ``x`` itself where None."""
    return x if inside is None else x * inside


class ConnectionTcn(nn.Module):
    """(B, C_in, G) pair inputs -> (B, 2, G) logits of (apart, connected) (module docstring)."""

    def __init__(self, config: TcnConfig):
        super().__init__()
        self.config = config
        blocks, width = [], config.inputs
        for level, channels in enumerate(config.channels):
            blocks.append(_Block(width, channels, config.kernel_size, 2 ** level, config.dropout, config.causal))
            width = channels
        self.blocks = nn.ModuleList(blocks)
        self.head = nn.Conv1d(width, 2, 1)

    def forward(self, x: torch.Tensor, inside: torch.Tensor | None = None) -> torch.Tensor:
        """Logits (B, 2, G) of inputs ``x`` (B, C_in, G); ``inside`` (B, G) bool or None (module
        docstring). The outputs past a sequence's end are undefined."""
        if x.ndim != 3 or x.shape[1] != self.config.inputs:
            raise FactorConfigError(f"the TCN takes (batch, {self.config.inputs}, samples) inputs, got {tuple(x.shape)}")
        if inside is not None:
            if inside.shape != (x.shape[0], x.shape[2]):
                raise FactorConfigError(f"inside must be (batch, samples) = {(x.shape[0], x.shape[2])}, "
                                        f"got {tuple(inside.shape)}")
            inside = inside.to(x.dtype).unsqueeze(1)
            x = x * inside
        for block in self.blocks:
            x = block(x, inside)
        return self.head(x)
