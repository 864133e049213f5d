"""1-D spectral convolution keeping K Fourier modes (seed 1 Eq. 9-10, seed 2 Fig. 1).

The truncated DFT is a matrix product with cos / sin tables and the mode weights are real
pairs, so the layer has no complex tensors or FFT calls: small and fast for few modes, and
it exports to ONNX.
"""

from __future__ import annotations

import functools

import numpy as np
import torch
from torch import nn


@functools.lru_cache(maxsize=64)
def _transforms(length: int, modes: int, first: int, device: str, dtype: torch.dtype):
    """The forward transform (length, 2 k) to [Re | Im] of the kept modes and its inverse (2 k,
    length) for a real signal whose other modes are zero. Made once per length, in float64 and
    outside torch: an exported graph holds them as constants instead of computing cos and sin
    (and a float32 angle 2 pi k t / length is off by up to 1e-5 rad)."""
    ang = 2 * np.pi * np.arange(length)[:, None] * np.arange(first, first + modes)[None, :] / length
    cos, sin = np.cos(ang), np.sin(ang)
    c = np.full((modes, 1), 2.0)  # the conjugate half counts twice
    if first == 0:
        c[0] = 1.0  # the mean does not
    fwd = np.hstack([cos, -sin])
    inv = np.vstack([c * cos.T, -c * sin.T]) / length
    return tuple(torch.from_numpy(a).to(device=device, dtype=dtype) for a in (fwd, inv))


class SpectralConv1d(nn.Module):
    """Modes first .. first + modes - 1 (first > 0: a band above the kept low modes, FADA's
    extension to higher frequencies)."""

    def __init__(self, channels_in: int, channels_out: int, modes: int, first: int = 0):
        super().__init__()
        self.modes, self.first = modes, first
        self.channels_in, self.channels_out = channels_in, channels_out  # plain ints: no shape ops in a graph
        scale = 1.0 / (channels_in * channels_out)
        self.w_re = nn.Parameter(scale * torch.randn(channels_in, channels_out, modes))
        self.w_im = nn.Parameter(scale * torch.randn(channels_in, channels_out, modes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # x: (batch, channels_in, time)
        n = int(x.shape[-1])
        k = max(0, min(self.modes, n // 2 + 1 - self.first))
        ci, co = self.channels_in, self.channels_out
        if k == 0:  # the band lies above the window's Nyquist mode
            return x[:, :1] * torch.zeros(co, 1, device=x.device, dtype=x.dtype)
        fwd, inv = _transforms(n, k, self.first, str(x.device), x.dtype)
        # few graph operations (at a window's size their count, not the arithmetic, is what an
        # ONNX run costs; ONNX Runtime's Einsum is slow): the complex product y = x w of each
        # mode as one real batched product on stacked (Re, Im) channels, [[w_re, w_im], [-w_im, w_re]]
        spec = (x @ fwd).reshape(-1, ci, 2, k).permute(3, 0, 2, 1).reshape(k, -1, 2 * ci)  # (k, batch, (Re | Im, in))
        w_re, w_im = self.w_re[:, :, :k].permute(2, 0, 1), self.w_im[:, :, :k].permute(2, 0, 1)  # (k, in, out)
        w = torch.cat([torch.cat([w_re, w_im], dim=2), torch.cat([-w_im, w_re], dim=2)], dim=1)  # (k, 2 in, 2 out)
        y = (spec @ w).reshape(k, -1, 2, co).permute(1, 3, 2, 0).reshape(-1, co, 2 * k)  # (batch, out, Re | Im)
        return y @ inv  # (batch, channels_out, time)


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
