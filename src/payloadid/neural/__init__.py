"""Neural payload identification (the seeds' networks), behind the shared estimator contract.

torch is imported by the submodules here and nowhere upstream; `payloadid.neural.config`
(the training settings) needs no torch, so the CLI starts fast."""

from payloadid.neural.config import TrainConfig

DEFAULT_MODEL = TrainConfig.model
_LAZY = {"NeuralEstimator": "estimator", "ESTIMATORS": "estimator", "MODELS": "models", "build_model": "models",
         "SIGNAL_SETS": "data", "WindowConfig": "data", "read_labels": "data",
         "payload_com_warning": "estimator"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        mod = importlib.import_module(f"payloadid.neural.{_LAZY[name]}")
        importlib.import_module("payloadid.neural.physics")  # the physics operator registers itself
        importlib.import_module("payloadid.neural.variable_k")  # and so does variable K
        return getattr(mod, name)
    raise AttributeError(name)


__all__ = ["DEFAULT_MODEL", "TrainConfig", *_LAZY]
