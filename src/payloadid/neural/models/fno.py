"""FNO (seed 2 Fig. 1): lift P, Fourier layers (spectral + local path, GELU), projection Q,
mean over time as the readout."""

import torch
from torch import nn

from payloadid.neural.models import register_model
from payloadid.neural.spectral import FourierLayer


class Head(nn.Module):
    """Q: width -> hidden -> (mass, log variance)."""

    def __init__(self, width: int, hidden: int = 64):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, 2))

    def forward(self, h: torch.Tensor) -> torch.Tensor:  # (batch, width) -> (batch, 2)
        return self.net(h)


class FNOTrunk(nn.Module):
    def __init__(self, channels: int, width: int, modes: int, layers: int):
        super().__init__()
        self.lift = nn.Conv1d(channels, width, 1)  # P
        self.layers = nn.ModuleList(FourierLayer(width, modes, last=(k == layers - 1)) for k in range(layers))

    def features(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, width, time)
        h = self.lift(x)
        for layer in self.layers:
            h = layer(h)
        return h

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, width)
        return self.features(x).mean(-1)

    def forward_time_major(self, h: torch.Tensor) -> torch.Tensor:  # (batch, time, channels) -> (batch, width)
        """forward on time-major input: the layout an exported graph runs fastest (FourierLayer).
        The last layer has no GELU and the readout is its mean over time, which its spectral
        path adds to only through mode 0 (the window's mean times the mode's real weight): so
        it is one small product on the mean, not a layer over the window."""
        h = nn.functional.linear(h, self.lift.weight[:, :, 0], self.lift.bias)  # (batch, time, width)
        *body, last = self.layers
        for layer in body:
            h = layer.forward_time_major(h)
        if not last.last or last.spectral.first != 0:
            return last.forward_time_major(h).mean(1)
        m = h.mean(1)  # (batch, width)
        return nn.functional.linear(m, last.local.weight[:, :, 0], last.local.bias) + m @ last.spectral.w_re[:, :, 0]


@register_model("fno")
class FNO(nn.Module):
    def __init__(self, channels: int, length: int, width: int = 32, modes: int = 16, layers: int = 4):
        super().__init__()
        self.trunk = FNOTrunk(channels, width, modes, layers)
        self.head = Head(width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, 2)
        return self.head(self.trunk(x))
