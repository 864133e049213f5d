"""Variable K (seed 2, Fig. 15): one network per number of kept Fourier modes K, and per
load range the K that predicts it best.

Seed 2 finds that the best K differs between light, medium and heavy loads, and improves
FNO_FFNN by letting a coarse estimate pick the model whose K suits the load. Here the
ranges and their K come from a sweep, not by hand: every K in `ks` is trained on the same
recordings with the same split (the network's own, by seed); the load range of the
training masses is cut at its quantiles into `ranges` parts; on the held-out recordings,
each part gets the K with the smallest mean absolute error there. The networks hold out
at least one whole load a part (the loads spread over the range; with fewer inner loads
than parts, a part without a held-out recording gets the K that is best over all of them). predict() takes the coarse
estimate from the network with K = `modes`, finds its part, and returns that part's
network's prediction, with the K and the coarse mass beside it.
"""

from __future__ import annotations

import numpy as np

from payloadid import __version__
from payloadid.errors import PayloadIDError
from payloadid.identification.base import NotFittedError, register
from payloadid.neural.config import TrainConfig
from payloadid.neural.estimator import CHECKPOINT_SCHEMA, ESTIMATORS, NeuralEstimator, with_uncertain_warning
from payloadid.recording.record import Recording

KS = (4, 8, 12, 16, 20, 24)  # seed 2's sweep of K
# what the monitor and the checks read, taken from the coarse network: its trajectory and signals
FROM_COARSE = ("net_", "signals_", "reference_", "window_", "x_norm_", "y_norm_", "robot_", "dof_", "channels_",
               "history_", "std_scale_", "output_fit_")


class VariableKEstimator(NeuralEstimator):
    """ks: the numbers of kept modes K to train; ranges: load ranges to choose a K for;
    modes: the K of the network that gives the coarse estimate; model: the network
    (fno_ffnn, as seed 2). The other settings are every network's."""

    fitted_attr = "members_"
    default_model = "fno_ffnn"
    _d = TrainConfig

    def __init__(self, model: str | None = None, robot: str | None = None, signals=_d.signals,
                 width: int | None = _d.width, modes: int | None = _d.modes, layers: int | None = _d.layers,
                 window: int = _d.window, hop: int = _d.hop,
                 predict_hop: int = _d.predict_hop, rate: float | None = _d.rate, epochs: int = _d.epochs,
                 lr: float = _d.lr, batch: int = _d.batch, patience: int = _d.patience, seed: int = _d.seed,
                 threads: int | None = None, validation: str = _d.validation, ks: tuple = KS, ranges: int = 3):
        super().__init__(model, robot, signals, width, modes, layers, window, hop, predict_hop, rate, epochs, lr,
                         batch, patience, seed, threads, validation)
        self.ks, self.ranges = ks, ranges

    def _member_settings(self, k: int) -> dict:
        own = {p: getattr(self, p) for p in NeuralEstimator._param_names()}
        return {**own, "model": self.model_name, "modes": int(k)}

    def _ks(self) -> list[int]:
        ks = sorted({int(k) for k in self.ks} | {self.size()["modes"]})
        if not ks or ks[0] < 1 or int(self.ranges) < 1:
            raise PayloadIDError("variable K needs positive numbers of modes (ks) and at least one load range.")
        return ks

    def fit(self, recordings: list[Recording], masses, progress=None, held_loads: int | None = None,
            coms=None, unloaded: Recording | None = None) -> "VariableKEstimator":
        """held_loads: at least one held-out load in each range (default: ranges), where there are enough."""
        ks = self._ks()
        masses = np.asarray(masses, float)
        held = int(self.ranges) if held_loads is None else int(held_loads)
        members = {k: ESTIMATORS[self.model_name](**self._member_settings(k)).fit(
            recordings, masses, progress, held, coms, unloaded) for k in ks}
        _, va = self._split(masses, held)  # the networks' own split
        edges = np.unique(np.quantile(masses, np.arange(1, int(self.ranges)) / int(self.ranges)))
        part = np.searchsorted(edges, masses[va], side="right")
        err = {k: np.array([abs(members[k].predict([recordings[i]])[0]["mass_kg"] - masses[i]) for i in va])
               for k in ks}
        overall = min(ks, key=lambda k: float(err[k].mean()) if err[k].size else np.inf)
        best, table = [], []
        for b in range(edges.size + 1):
            here = part == b
            row = {k: float(err[k][here].mean()) if here.any() else None for k in ks}
            best.append(min(ks, key=lambda k: row[k]) if here.any() else overall)
            table.append({"part": b, "validation_recordings": int(here.sum()),
                          "mean_abs_error_kg": {str(k): v for k, v in row.items()}, "k": best[-1]})
        self.members_, self.edges_, self.best_k_, self.sweep_ = members, edges, best, table
        k0 = self.size()["modes"]
        coarse = self._take_coarse(k0)
        self.summary_ = {**coarse.summary_, "model": self.method, "ks": ks, "coarse_k": k0,
                         "edges_kg": [float(x) for x in edges], "best_k": [int(k) for k in best], "sweep": table,
                         "train_time_s": float(sum(m.summary_["train_time_s"] for m in members.values()))}
        self.train_time_s_ = self.summary_["train_time_s"]
        return self

    def _coarse_k(self) -> int:
        """The coarse network's K, as fit took it (a checkpoint from before it was kept: the setting's)."""
        return int(self.summary_.get("coarse_k") or self.modes)

    def _take_coarse(self, k: int) -> NeuralEstimator:
        coarse = self.members_[int(k)]
        for a in FROM_COARSE:
            setattr(self, a, getattr(coarse, a))
        return coarse

    @property
    def needs_unloaded(self) -> bool:
        return bool(getattr(ESTIMATORS.get(self.model_name), "needs_unloaded", False))

    def use_calibration(self, calibration) -> "VariableKEstimator":
        """Every network reads the currents on the training drive's scale (NeuralEstimator.use_calibration)."""
        self._check_fitted()
        self.known_ = None
        for m in self.members_.values():
            m.use_calibration(calibration)
        self.current_scale_ = self.members_[self._coarse_k()].current_scale_
        return self

    def predict(self, recordings: list[Recording], names=None, unloaded: Recording | None = None,
                unloaded_is_training: bool = False) -> list[dict]:
        if not hasattr(self, self.fitted_attr):
            raise NotFittedError(f"{type(self).__name__} is not fitted yet; call fit(...) or load a checkpoint.")
        out = []
        kw = {"unloaded": unloaded, "unloaded_is_training": unloaded_is_training}
        for i, r in enumerate(recordings):
            coarse = self.members_[self._coarse_k()].predict([r], **kw)[0]
            k = int(self.best_k_[int(np.searchsorted(self.edges_, coarse["mass_kg"], side="right"))])
            p = dict(self.members_[k].predict([r], **kw)[0])
            p.update(file=None if names is None else str(names[i]), model=self.method, k=k,
                     coarse_kg=coarse["mass_kg"])
            out.append(with_uncertain_warning(self._with_known(p)))
        self.last_ = out
        self.mass_, self.mass_std_ = out[-1]["mass_kg"], out[-1]["mass_std_kg"]
        return out

    def result(self) -> dict:
        self._check_fitted()
        return {"method": self.method, "family": "neural", "training": dict(self.summary_),
                "last_prediction": getattr(self, "last_", None)}

    def checkpoint(self) -> dict:
        self._check_fitted()
        return {"kind": "payloadid neural", "schema_version": CHECKPOINT_SCHEMA, "payloadid": __version__,
                "estimator": self.method, "settings": self.get_params(deep=False),
                "members": [m.checkpoint() for m in self.members_.values()], "edges": [float(x) for x in self.edges_],
                "best_k": [int(k) for k in self.best_k_], "sweep": self.sweep_, "summary": self.summary_}

    @classmethod
    def from_checkpoint(cls, ck: dict) -> "VariableKEstimator":
        est = cls(**ck["settings"])
        members = [NeuralEstimator.from_checkpoint(m) for m in ck["members"]]
        est.members_ = {int(m.modes): m for m in members}
        est.edges_, est.best_k_, est.sweep_ = np.asarray(ck["edges"], float), list(ck["best_k"]), ck["sweep"]
        est.summary_ = ck["summary"]
        est._take_coarse(est._coarse_k())
        return est

    exports_onnx = False  # the routing between networks is not one graph

    def export_onnx(self, path, run_outputs: bool = False) -> float:
        raise PayloadIDError("fno_ffnn_vk picks one of its networks per run from a coarse estimate, which one ONNX "
                             "graph does not hold; export a single-K network (--model fno_ffnn --modes K).")


ESTIMATORS["fno_ffnn_vk"] = register("fno_ffnn_vk", "neural")(VariableKEstimator)
