"""PINN (the seeds' physics-informed baseline): a feed-forward net on the physics channels of
physics_fno (payload regressor rows Y, torque difference, sign(qd)) that outputs the mass and
the first moments, trained on the known masses and on the rigid-body law itself: the torque
difference must be Y @ theta up to each joint's Coulomb and offset terms (the residual after
projecting those out). The law enters the loss, not the prediction."""

import torch
from torch import nn

from payloadid.errors import PayloadIDError
from payloadid.neural.models import register_model


@register_model("pinn")
class PINN(nn.Module):
    def __init__(self, channels: int, length: int, width: int = 32, pooled: int = 32, hidden: int = 128,
                 y_mean: float = 0.0, y_std: float = 1.0):
        super().__init__()
        self.dof = channels // 12
        if channels != 12 * self.dof:
            raise PayloadIDError(f"pinn needs 12 channels a joint (physics channels), got {channels}.")
        self.pool = nn.AdaptiveAvgPool1d(pooled)
        self.net = nn.Sequential(nn.Flatten(), nn.Linear(channels * pooled, hidden), nn.GELU(),
                                 nn.Linear(hidden, width), nn.GELU(), nn.Linear(width, 5))
        self.register_buffer("y", torch.tensor([y_mean, y_std], dtype=torch.float32))
        # each channel's RMS over the training windows (the estimator sets it): one scale for every
        # window, so the torque difference keeps its size, which is what tells the mass (a
        # window's own spread, as physics_fno's correction takes it, divides the mass out)
        self.register_buffer("scale", torch.ones(channels))

    def _raw(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, 5)
        xs = x / self.scale[None, :, None]
        return self.net(self.pool(xs))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, 2)
        out = self._raw(x)
        return torch.stack([out[:, 0], out[:, 4]], dim=1)

    def theta(self, x: torch.Tensor) -> torch.Tensor:
        """(batch, 4): mass (kg) and first moments (kg m), the moments in units of the mass std."""
        out = self._raw(x)
        return torch.cat([(out[:, :1] * self.y[1] + self.y[0]), out[:, 1:4] * self.y[1] * 0.1], dim=1)

    def physics_residual(self, x: torch.Tensor) -> torch.Tensor:
        """Mean squared residual of the torque difference after Y @ theta, Coulomb and offset
        terms projected out per joint, relative to the torque difference's own size."""
        n = self.dof
        b, _, t = x.shape
        y = x[:, :10 * n].reshape(b, n, 10, t)[:, :, :4]  # (batch, dof, 4, time)
        dtau, sg = x[:, 10 * n:11 * n], x[:, 11 * n:12 * n]  # (batch, dof, time)
        basis = torch.stack([sg, torch.ones_like(sg)], dim=-1)  # (batch, dof, time, 2)
        # ridge on the 2 x 2 normal equations: a joint that never reverses has sign == +-1, collinear with 1
        gram = basis.transpose(-1, -2) @ basis + 1e-3 * t * torch.eye(2, dtype=x.dtype)  # (batch, dof, 2, 2)

        def project(v):  # (batch, dof, time, k): v minus its least-squares fit on the basis
            return v - basis @ torch.linalg.solve(gram, basis.transpose(-1, -2) @ v)

        pd = project(dtau[..., None])[..., 0]  # (batch, dof, time)
        py = project(y.transpose(2, 3))  # (batch, dof, time, 4)
        r = pd - (py @ self.theta(x)[:, None, :, None])[..., 0]
        return (r**2).mean(dim=(1, 2)) / ((pd**2).mean(dim=(1, 2)) + 1e-12)
