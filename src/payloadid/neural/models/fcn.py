"""FCN baseline (seed 1): a fully convolutional net, global average pooling as the readout."""

import torch
from torch import nn

from payloadid.neural.models import register_model


@register_model("fcn")
class FCN(nn.Module):
    def __init__(self, channels: int, length: int, width: int = 64, kernels=(7, 5, 3)):
        super().__init__()
        layers, c = [], channels
        for k in kernels:
            layers += [nn.Conv1d(c, width, k, padding=k // 2), nn.BatchNorm1d(width), nn.ReLU()]
            c = width
        self.conv = nn.Sequential(*layers)
        self.out = nn.Linear(width, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, 2)
        return self.out(self.conv(x).mean(-1))
