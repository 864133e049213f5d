"""The report's pictures (matplotlib, Agg), each returned as PNG bytes."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def predicted_vs_true(results: list[dict], test: str, title: str) -> bytes:
    """Predicted against true load, one marker set per method, and the relative error beside it."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    lo = hi = 0.0
    for r in results:
        t = r["tests"].get(test)
        if t is None:
            continue
        x, y = np.asarray(t["truth"]), np.asarray(t["estimate"])
        a.plot(x, y, "o", ms=3, label=r["label"])
        big = x >= 0.5
        b.plot(x[big], (y[big] - x[big]) / x[big] * 100, "o-", ms=3, lw=0.8, label=r["label"])
        hi = max(hi, float(np.nanmax(x)))
    a.plot([lo, hi], [lo, hi], "k-", lw=0.8)
    a.set(xlabel="true load (kg)", ylabel="predicted load (kg)", title=title)
    b.axhline(0, color="k", lw=0.8)
    b.set(xlabel="true load (kg)", ylabel="relative error (%)", title="relative error (loads >= 0.5 kg)")
    a.legend(fontsize=7)
    return _png(fig)


def loss_curves(results: list[dict], title: str) -> bytes:
    fig, ax = plt.subplots(figsize=(6, 4))
    for r in results:
        h = r.get("history")
        if not h:
            continue
        ep = [e["epoch"] for e in h]
        ax.semilogy(ep, [e["train_mse"] for e in h], "-", label=f"{r['label']} train")
        ax.semilogy(ep, [e["val_mse"] for e in h], "--", label=f"{r['label']} held out")
    ax.set(xlabel="epoch", ylabel="MSE (normalised mass)", title=title)
    ax.legend(fontsize=7)
    return _png(fig)


def sweep(xs, series: dict, xlabel: str, ylabel: str, title: str, logy: bool = False, categorical: bool = False) -> bytes:
    """One line per series over a swept setting."""
    fig, ax = plt.subplots(figsize=(6, 4))
    pos = np.arange(len(xs)) if categorical else np.asarray(xs, float)
    for name, ys in series.items():
        ax.plot(pos, ys, "o-", label=name)
    if categorical:
        ax.set_xticks(pos, [str(x) for x in xs])
    if logy:
        ax.set_yscale("log")
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    ax.legend(fontsize=7)
    return _png(fig)


def bars(labels, values: dict, ylabel: str, title: str, logy: bool = False) -> bytes:
    """Grouped bars: values maps a series name to one value per label (NaN: no bar)."""
    fig, ax = plt.subplots(figsize=(max(6, len(labels) * 0.9), 4))
    n = max(len(values), 1)
    w = 0.8 / n
    x = np.arange(len(labels))
    for k, (name, ys) in enumerate(values.items()):
        ax.bar(x + (k - (n - 1) / 2) * w, np.nan_to_num(np.asarray(ys, float), nan=0.0), w, label=name)
    ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
    if logy:
        ax.set_yscale("log")
    ax.set(ylabel=ylabel, title=title)
    ax.legend(fontsize=7)
    return _png(fig)


def heatmap(rows: list[str], cols: list[str], values, title: str, unit: str) -> bytes:
    v = np.asarray(values, float)
    fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(cols), 0.9 + 0.32 * len(rows)))
    im = ax.imshow(np.log10(np.maximum(np.abs(v), 1e-3)), aspect="auto", cmap="viridis")
    ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(rows)), rows, fontsize=7)
    for i in range(v.shape[0]):
        for j in range(v.shape[1]):
            if np.isfinite(v[i, j]):
                ax.text(j, i, f"{v[i, j]:.2g}", ha="center", va="center", fontsize=6, color="w")
    fig.colorbar(im, ax=ax, label=f"log10 {unit}")
    ax.set_title(title)
    return _png(fig)
