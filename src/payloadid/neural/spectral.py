"""1-D spectral convolution keeping K Fourier modes (seed 1 Eq. 9-10, seed 2 Fig. 1).

The truncated DFT is a matrix product with cos / sin tables and the mode weights are real
pairs, so the layer has no complex tensors or FFT calls: small and fast for few modes, and
it exports to ONNX.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def dft_tables(length: int, modes: int, device=None, dtype=torch.float32, first: int = 0):
    """cos and sin of 2 pi k t / length for k = first .. first + modes - 1, each (length, modes)."""
    t = torch.arange(length, device=device, dtype=dtype)[:, None]
    k = torch.arange(first, first + modes, device=device, dtype=dtype)[None, :]
    ang = 2 * math.pi * t * k / length
    return torch.cos(ang), torch.sin(ang)


class SpectralConv1d(nn.Module):
    """Modes first .. first + modes - 1 (first > 0: a band above the kept low modes, FADA's
    extension to higher frequencies)."""

    def __init__(self, channels_in: int, channels_out: int, modes: int, first: int = 0):
        super().__init__()
        self.modes, self.first = modes, first
        scale = 1.0 / (channels_in * channels_out)
        self.w_re = nn.Parameter(scale * torch.randn(channels_in, channels_out, modes))
        self.w_im = nn.Parameter(scale * torch.randn(channels_in, channels_out, modes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # x: (batch, channels_in, time)
        n = x.shape[-1]
        k = max(0, min(self.modes, n // 2 + 1 - self.first))
        if k == 0:  # the band lies above the window's Nyquist mode
            return torch.zeros(x.shape[0], self.w_re.shape[1], n, device=x.device, dtype=x.dtype)
        cos, sin = dft_tables(n, k, x.device, x.dtype, self.first)  # (time, k)
        x_re, x_im = x @ cos, -(x @ sin)  # (batch, channels_in, k): the first k DFT coefficients
        w_re, w_im = self.w_re[:, :, :k], self.w_im[:, :, :k]
        y_re = torch.einsum("bik,iok->bok", x_re, w_re) - torch.einsum("bik,iok->bok", x_im, w_im)
        y_im = torch.einsum("bik,iok->bok", x_re, w_im) + torch.einsum("bik,iok->bok", x_im, w_re)
        # inverse DFT of a real signal from its first k coefficients (the others are zero)
        c = torch.full((k,), 2.0, device=x.device, dtype=x.dtype)
        if self.first == 0:
            c[0] = 1.0
        return ((y_re * c) @ cos.T - (y_im * c) @ sin.T) / n  # (batch, channels_out, time)


class FourierLayer(nn.Module):
    """Spectral path plus the local linear path W, then GELU (seed 2 Fig. 1)."""

    def __init__(self, width: int, modes: int, last: bool = False):
        super().__init__()
        self.spectral = SpectralConv1d(width, width, modes)
        self.local = nn.Conv1d(width, width, 1)
        self.last = last

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (batch, width, time)
        y = self.spectral(x) + self.local(x)
        return y if self.last else nn.functional.gelu(y)
