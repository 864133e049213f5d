"""FFNN baseline (seeds 1 and 2): a feed-forward net on the window, average-pooled in time."""

import torch
from torch import nn

from payloadid.neural.models import register_model


@register_model("ffnn")
class FFNN(nn.Module):
    def __init__(self, channels: int, length: int, pooled: int = 32, hidden: int = 128, depth: int = 3):
        super().__init__()
        self.pool = nn.AdaptiveAvgPool1d(pooled)
        layers, size = [nn.Flatten()], channels * pooled
        for _ in range(depth):
            layers += [nn.Linear(size, hidden), nn.GELU()]
            size = hidden
        layers.append(nn.Linear(size, 2))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, 2)
        return self.net(self.pool(x))
