"""Pictures of an identification and of an excitation (matplotlib, Agg: no screen needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from payloadid.errors import PayloadIDError  # noqa: E402


def _save(fig, path) -> None:
    try:
        fig.savefig(str(path), dpi=110)
    except OSError as e:
        raise PayloadIDError(f"--plot {path} cannot be written ({e.strerror or e}).") from None
    finally:
        plt.close(fig)


def plot_identification(est, path, title: str = "") -> Path:
    """Aligned runs, the torque difference per joint with the fitted model and the residual."""
    s = getattr(est, "samples_", None)
    if s is None:
        raise PayloadIDError(f"--plot draws the torque fit of TS; {est.method.upper()} has none to draw.")
    t, b, model = s["t"], s["torque_difference"], s["model"]
    nv = b.shape[1]
    fig, axes = plt.subplots(nv + 1, 1, figsize=(10, 2.0 * (nv + 1)), sharex=True)
    ax = axes[0]
    for j in range(nv):
        ax.plot(t, s["q_unloaded"][:, j], lw=1.0, color=f"C{j}")
        ax.plot(t, s["q_loaded"][:, j], lw=0.8, ls="--", color=f"C{j}")
    ax.set_ylabel("q, rad")
    ax.set_title(title or f"{est.method.upper()}: {est.mass_:.4f} +- {est.mass_std_:.4f} kg "
                          "(runs aligned: unloaded solid, loaded dashed)")
    for j in range(nv):
        ax = axes[j + 1]
        ax.plot(t, b[:, j], ".", ms=2, color="0.4", label="torque difference")
        ax.plot(t, model[:, j], lw=1.0, color="C0", label="model")
        ax.plot(t, b[:, j] - model[:, j], lw=0.8, color="C3", label="residual")
        ax.set_ylabel(f"joint {j + 1}, N.m")
    axes[1].legend(loc="upper right", fontsize=7, ncol=3)
    axes[-1].set_xlabel("t, s")
    fig.tight_layout()
    _save(fig, path)
    return Path(path)


def plot_excitation(spec, traj, points, path, workspace=None) -> Path:
    """Joint paths against their limits, and the flange path (side and top views) with the floor."""
    t, q, qd, _ = traj.sample(200.0)
    lim = spec.limits()
    nv = q.shape[1]
    fig = plt.figure(figsize=(11, 7))
    for j in range(nv):
        ax = fig.add_subplot(nv, 2, 2 * j + 1)
        ax.plot(t, q[:, j], lw=1.0)
        for v in (lim["lower"][j], lim["upper"][j]):
            if abs(v) < 10:
                ax.axhline(v, color="C3", lw=0.6, ls="--")
        ax.set_ylabel(spec.joints[j].name, fontsize=7)
        ax.tick_params(labelsize=7)
    flange = points[:, -2]
    ax = fig.add_subplot(2, 2, 2)
    ax.plot(flange[:, 0], flange[:, 2], lw=0.8)
    if workspace is not None and workspace.floor is not None:
        ax.axhline(workspace.floor, color="C3", lw=1.0, label="floor")
        ax.axhline(workspace.floor + workspace.margin, color="C3", lw=0.6, ls="--", label="floor + margin")
        ax.legend(fontsize=7)
    ax.set_xlabel("x, m")
    ax.set_ylabel("z, m")
    ax.set_title("flange path, side view")
    ax = fig.add_subplot(2, 2, 4)
    ax.plot(flange[:, 0], flange[:, 1], lw=0.8)
    if workspace is not None and workspace.box is not None:
        b = workspace.box
        ax.add_patch(plt.Rectangle((b[0], b[1]), b[3] - b[0], b[4] - b[1], fill=False, color="C3"))
    ax.set_xlabel("x, m")
    ax.set_ylabel("y, m")
    ax.set_title("top view")
    ax.set_aspect("equal", adjustable="datalim")
    fig.tight_layout()
    _save(fig, path)
    return Path(path)


__all__ = ["plot_excitation", "plot_identification"]


def plot_losses(history: list[dict], path, title: str = "") -> Path:
    """Training and validation MSE (normalised mass) per epoch, log scale."""
    fig, ax = plt.subplots(figsize=(7, 4))
    ep = [h["epoch"] for h in history]
    ax.semilogy(ep, [h["train_mse"] for h in history], label="training")
    ax.semilogy(ep, [h["val_mse"] for h in history], label="validation (held-out recordings)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE of the normalised mass")
    ax.set_title(title)
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
    return Path(path)
