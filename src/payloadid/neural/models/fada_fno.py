"""FADA-FNO and FADA-FNO + CNN (seed 1 Fig. 4-5, Eq. 14-16): an FNO whose features pass a
convolutional attention block (channel attention, then spatial attention, in series) and are
extended from the kept low modes to the band above them; + CNN: a convolutional error
compensation added to the output.

Seed 1 trains the compensation on the deviation between the benchmark load and the
prediction; here the two are one network trained end to end, the compensation starting at
zero, so it learns only what the FADA-FNO leaves (the same residual, without a second stage).
"""

import torch
from torch import nn

from payloadid.neural.models import register_model
from payloadid.neural.models.fno import FNOTrunk, Head
from payloadid.neural.spectral import SpectralConv1d


class FADA(nn.Module):
    def __init__(self, width: int, modes: int, reduction: int = 4):
        super().__init__()
        hidden = max(width // reduction, 4)
        # Eq. 14: two linear maps of the pooled features (max: W_m, mean: W_c) weight each channel
        self.w_m = nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, width))
        self.w_c = nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, width))
        # Eq. 15: a 7-tap convolution of the channel mean and max weights each time step
        self.spatial = nn.Conv1d(2, 1, 7, padding=3)
        # the attended low band, and its extension to the next `modes` modes, output jointly
        self.low = SpectralConv1d(width, width, modes)
        self.high = SpectralConv1d(width, width, modes, first=modes)
        self.local = nn.Conv1d(width, width, 1)

    def forward(self, h: torch.Tensor) -> torch.Tensor:  # (batch, width, time) -> (batch, width, time)
        a = h * torch.sigmoid(self.w_m(h.amax(-1)))[:, :, None] * torch.sigmoid(self.w_c(h.mean(-1)))[:, :, None]
        pooled = torch.cat([a.mean(1, keepdim=True), a.amax(1, keepdim=True)], dim=1)  # (batch, 2, time)
        a = a * torch.sigmoid(self.spatial(pooled))  # (batch, width, time)
        return h + nn.functional.gelu(self.low(a) + self.high(a) + self.local(a))


@register_model("fada_fno")
class FADAFNO(nn.Module):
    def __init__(self, channels: int, length: int, width: int = 32, modes: int = 16, layers: int = 4):
        super().__init__()
        self.trunk = FNOTrunk(channels, width, modes, layers)
        self.fada = FADA(width, modes)
        self.head = Head(width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, 2)
        return self.head(self.fada(self.trunk.features(x)).mean(-1))


class Compensation(nn.Module):
    """Eq. 16: strided convolutions over the input, pooled to one correction of the mass."""

    def __init__(self, channels: int, hidden: int = 32):
        super().__init__()
        self.net = nn.Sequential(nn.Conv1d(channels, hidden, 5, stride=2, padding=2), nn.GELU(),
                                 nn.Conv1d(hidden, hidden, 5, stride=2, padding=2), nn.GELU(),
                                 nn.Conv1d(hidden, hidden, 5, stride=2, padding=2), nn.GELU())
        self.out = nn.Linear(hidden, 1)
        with torch.no_grad():  # starts as no correction
            self.out.weight.zero_()
            self.out.bias.zero_()

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch,)
        return self.out(self.net(x).mean(-1))[:, 0]


@register_model("fada_fno_cnn")
class FADAFNOCNN(nn.Module):
    def __init__(self, channels: int, length: int, width: int = 32, modes: int = 16, layers: int = 4):
        super().__init__()
        self.base = FADAFNO(channels, length, width, modes, layers)
        self.compensation = Compensation(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, 2)
        out = self.base(x)
        return torch.stack([out[:, 0] + self.compensation(x), out[:, 1]], dim=1)
