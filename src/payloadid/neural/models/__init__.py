"""The network registry: one readable file per model, each registering itself by name.

Every model maps (batch, channels, time) to (batch, 2): the normalised mass and the log of
its variance (the uncertainty head)."""

from __future__ import annotations

from payloadid.errors import PayloadIDError

MODELS: dict[str, type] = {}


def register_model(name: str):
    def deco(cls):
        MODELS[name] = cls
        cls.name = name
        return cls
    return deco


def build_model(name: str, channels: int, length: int, **settings):
    if name not in MODELS:
        raise PayloadIDError(f"unknown model {name!r}; known: {', '.join(sorted(MODELS))}.")
    return MODELS[name](channels=channels, length=length, **settings)


def _load_all():
    import importlib

    for name in ("fno", "fno_ffnn", "ffnn", "fcn", "fada_fno", "pinn"):  # each file registers its model
        importlib.import_module(f"payloadid.neural.models.{name}")


_load_all()
