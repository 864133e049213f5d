"""FNO_FFNN (seed 2 Fig. 2): an FNO branch and a feed-forward branch on the same input,
fused before the projection Q."""

import torch
from torch import nn

from payloadid.neural.models import register_model
from payloadid.neural.models.fno import FNOTrunk, Head


@register_model("fno_ffnn")
class FNOFFNN(nn.Module):
    def __init__(self, channels: int, length: int, width: int = 32, modes: int = 16, layers: int = 4,
                 pooled: int = 32, hidden: int = 128):
        super().__init__()
        self.trunk = FNOTrunk(channels, width, modes, layers)
        self.pool = nn.AdaptiveAvgPool1d(pooled)  # the FFNN sees the run at `pooled` time steps
        self.ffnn = nn.Sequential(nn.Flatten(), nn.Linear(channels * pooled, hidden), nn.GELU(),
                                  nn.Linear(hidden, width), nn.GELU())
        self.head = Head(2 * width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, 2)
        a = self.trunk(x)  # (batch, width)
        b = self.ffnn(self.pool(x))  # (batch, width)
        return self.head(torch.cat([a, b], dim=1))
