"""The estimator contract (scikit-learn's), for every payload identifier, classical or neural:
settings in __init__, fit(...) returns self, learned values end in '_', get_params /
set_params that scikit-learn's clone accepts, result() for the JSON a command prints, save /
load, and a registry by name. Two families derive from PayloadEstimator: the classical
least-squares identifiers (identification.classical) and the networks (payloadid.neural).
"""

from __future__ import annotations

import inspect
import json
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError

SCHEMA_VERSION = 1
REGISTRY: dict[str, type] = {}
UNCERTAIN = 0.05  # a mass whose stated std is above this share of it is said to be uncertain
UNCERTAIN_TEXT = "the mass is uncertain"


def uncertain_mass_warning(mass: float, std: float) -> list[str]:
    """Every estimator's warning where its stated std is a large share of the mass."""
    if std > UNCERTAIN * mass:
        return [f"{UNCERTAIN_TEXT}: standard error {std:.3g} kg is more than {UNCERTAIN:.0%} of {mass:.3g} kg."]
    return []


class NotFittedError(PayloadIDError):
    pass


def register(name: str, family: str):
    """Class decorator: the estimator is known by `name` (get_estimator, the CLI's --method)."""
    def deco(cls):
        if name in REGISTRY and REGISTRY[name] is not cls:
            raise PayloadIDError(f"estimator name {name!r} is registered twice.")
        cls.method, cls.family = name, family
        REGISTRY[name] = cls
        return cls
    return deco


def get_estimator(name: str, **settings) -> "PayloadEstimator":
    if name not in REGISTRY:
        raise PayloadIDError(f"unknown method {name!r}; known: {', '.join(sorted(REGISTRY))}.")
    return REGISTRY[name](**settings)


def _jsonable(v):
    """Settings and learned values as JSON: arrays as lists, dataclasses as dicts, a robot as its name."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if hasattr(v, "joints") and hasattr(v, "name"):  # a RobotSpec
        return v.name
    if is_dataclass(v):
        return {"__type__": type(v).__name__, **_jsonable(asdict(v))}
    raise TypeError(f"cannot store a {type(v).__name__} as JSON")


class PayloadEstimator:
    """Base class of every identifier."""

    method = "base"
    family = "base"
    fitted_attr = "mass_"  # present once fit(...) has run

    # ---- scikit-learn style parameters ------------------------------------------------
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p not in ("self", "args", "kwargs")]

    def get_params(self, deep: bool = True) -> dict:
        """The settings given to __init__ (deep: nested estimators' settings too, as scikit-learn)."""
        out = {k: getattr(self, k) for k in self._param_names()}
        if deep:
            for k, v in list(out.items()):
                if isinstance(v, PayloadEstimator):
                    out.update({f"{k}__{kk}": vv for kk, vv in v.get_params(True).items()})
        return out

    def set_params(self, **params) -> "PayloadEstimator":
        valid = self._param_names()
        for k, v in params.items():
            if k not in valid:
                raise PayloadIDError(f"{type(self).__name__} has no setting {k!r}; settings: {', '.join(valid)}.")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params(deep=False).items() if not hasattr(v, "joints"))
        return f"{type(self).__name__}({args})"

    # ---- results ------------------------------------------------------------------------
    def _check_fitted(self):
        if not hasattr(self, self.fitted_attr):
            raise NotFittedError(f"{type(self).__name__} is not fitted yet; call fit(...) first.")

    def learned(self) -> dict:
        """The learned values (attributes ending in '_')."""
        return {k: v for k, v in vars(self).items() if k.endswith("_") and not k.startswith("_")}

    def result(self) -> dict:
        """What the identifying command prints as JSON."""
        self._check_fitted()
        if hasattr(self, "_saved_result"):
            return dict(self._saved_result)
        raise NotImplementedError

    # ---- save / load (JSON; the neural family saves a checkpoint instead) ------------------
    def save(self, path) -> None:
        self._check_fitted()
        learned = {}
        for k, v in self.learned().items():
            try:
                learned[k] = _jsonable(v)
            except TypeError:
                continue  # working objects (fits, designs) are not kept; result() holds what they told
        doc = {"kind": "payloadid estimator", "schema_version": SCHEMA_VERSION, "method": self.method,
               "family": self.family, "settings": _jsonable(self.get_params(deep=False)), "learned": learned,
               "result": self.result()}
        Path(path).write_text(json.dumps(doc, indent=1))

    @staticmethod
    def load(path) -> "PayloadEstimator":
        """Any saved estimator, by its registered name (a neural checkpoint through payloadid.neural)."""
        p = Path(path)
        try:
            doc = json.loads(p.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise PayloadIDError(f"{p}: not a saved payloadid estimator ({e}).") from None
        if not isinstance(doc, dict) or doc.get("kind") != "payloadid estimator":
            raise PayloadIDError(f"{p}: not a saved payloadid estimator.")
        if doc.get("schema_version", 0) > SCHEMA_VERSION:
            raise PayloadIDError(f"{p}: estimator schema {doc['schema_version']} is newer than this payloadid reads.")
        cls = REGISTRY.get(doc.get("method"))
        if cls is None:
            raise PayloadIDError(f"{p}: unknown method {doc.get('method')!r}.")
        settings = {k: _restore(v) for k, v in doc["settings"].items()}
        est = cls(**settings)
        for k, v in doc["learned"].items():
            setattr(est, k, np.asarray(v) if isinstance(v, list) and v and isinstance(v[0], (int, float, list)) else v)
        est._saved_result = doc["result"]
        return est


def _restore(v):
    if isinstance(v, dict) and v.get("__type__") == "SignalConfig":
        from payloadid.signal.prepare import SignalConfig

        return SignalConfig(**{k: x for k, x in v.items() if k != "__type__"})
    if isinstance(v, dict) and v.get("__type__") == "Calibration":
        from payloadid.identification.calibration import Calibration

        return Calibration(**{k: x for k, x in v.items() if k != "__type__"})
    return v
