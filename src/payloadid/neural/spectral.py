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


@functools.lru_cache(maxsize=64)
def _time_major_transforms(length: int, modes: int, first: int, device: str, dtype: torch.dtype):
    """_transforms for time-major input, each mode's (Re, Im) side by side: the forward (2 k,
    length) to rows Re_0, Im_0, Re_1, ... and the inverse (length, 2 k) from them."""
    fwd, inv = _transforms(length, modes, first, device, dtype)
    order = torch.stack([torch.arange(modes), torch.arange(modes) + modes], dim=1).reshape(-1)
    return fwd[:, order].T.contiguous(), inv[order].T.contiguous()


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
        k = self._kept(n)
        ci, co = self.channels_in, self.channels_out
        if k == 0:  # the band lies above the window's Nyquist mode
            return x[:, :1] * torch.zeros(co, 1, device=x.device, dtype=x.dtype)
        fwd, inv = _transforms(n, k, self.first, str(x.device), x.dtype)
        # few graph operations (ONNX Runtime's Einsum is slow): the complex product y = x w of
        # each mode as one real batched product on stacked (Re, Im) channels
        spec = (x @ fwd).reshape(-1, ci, 2, k).permute(3, 0, 2, 1).reshape(k, -1, 2 * ci)  # (k, batch, (Re | Im, in))
        y = (spec @ self._mode_weights(k)).reshape(k, -1, 2, co).permute(1, 3, 2, 0).reshape(-1, co, 2 * k)
        return y @ inv  # (batch, channels_out, time)

    def forward_time_major(self, h: torch.Tensor) -> torch.Tensor:  # (batch, time, channels_in)
        """forward on time-major input, (batch, time, channels_out) out: the transforms without
        transposes, which ONNX Runtime runs faster than forward's layout (docs/BENCHMARKS.md,
        physics_fno's exported form), and each mode's product on the forward transform's rows
        as they come, without the two transposes that made it one product over the batch a
        mode: one window 1.07-1.14x faster, batches of 256 6-16 % slower (docs/BENCHMARKS.md,
        "Fewer operations in the deployed graph")."""
        n = int(h.shape[1])
        k = self._kept(n)
        ci, co = self.channels_in, self.channels_out
        if k == 0:
            return h[:, :, :1] * torch.zeros(co, device=h.device, dtype=h.dtype)
        fwd, inv = _time_major_transforms(n, k, self.first, str(h.device), h.dtype)
        spec = (fwd @ h).reshape(-1, k, 1, 2 * ci)  # (batch, k, 1, (Re | Im, in)): fwd's rows are each mode's Re, Im
        y = (spec @ self._mode_weights(k)).reshape(-1, 2 * k, co)  # (batch, (k, Re | Im), out)
        return inv @ y  # (batch, time, channels_out)

    def _kept(self, n: int) -> int:
        """Modes of a window of n samples this layer keeps (0: its band lies above Nyquist)."""
        return max(0, min(self.modes, n // 2 + 1 - self.first))

    def _mode_weights(self, k: int) -> torch.Tensor:
        """(k, 2 in, 2 out): each mode's complex weight as the real block [[w_re, w_im], [-w_im, w_re]]."""
        w_re, w_im = self.w_re[:, :, :k].permute(2, 0, 1), self.w_im[:, :, :k].permute(2, 0, 1)  # (k, in, out)
        return torch.cat([torch.cat([w_re, w_im], dim=2), torch.cat([-w_im, w_re], dim=2)], dim=1)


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

    def forward_time_major(self, h: torch.Tensor) -> torch.Tensor:  # (batch, time, width)
        y = self.spectral.forward_time_major(h) + nn.functional.linear(h, self.local.weight[:, :, 0], self.local.bias)
        return y if self.last else nn.functional.gelu(y)
