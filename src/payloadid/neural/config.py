"""Training settings of the networks (no torch here: the CLI reads its defaults from this)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from payloadid.errors import PayloadIDError


# sim2real: the twin's training payloads have their centre of mass anywhere within this radius
# (m) of the default one (5 cm out from the flange), since the real tool's is not known: a
# gripper and its workpiece put it 5-20 cm out (docs/BENCHMARKS.md, "Sim to real"). A network
# that reads raw currents trained at one COM misreads a payload at another.
SIM2REAL_COM_SPREAD = 0.2


@dataclass(frozen=True)
class TrainConfig:
    model: str = "physics_fno"  # the best of benchmarks/bench_neural.py (docs/BENCHMARKS.md)
    signals: str = "auto"  # auto (the largest set the recordings have) | 3 | 6 | 9 (seed 2 Table 5)
    width: int = 32  # channels inside the network
    modes: int = 16  # Fourier modes kept, K
    layers: int = 4  # Fourier layers
    window: int = 512  # samples per window
    hop: int = 32  # samples between training windows
    predict_hop: int = 64  # samples between the windows averaged for one prediction
    rate: float | None = None  # Hz; None: the reference run's rate
    epochs: int = 150
    lr: float = 1e-3  # Adam (seed 2; seed 1 uses 1e-2 for FADA-FNO)
    batch: int = 64
    patience: int = 25  # epochs without a better validation loss before stopping
    seed: int = 0
    # what is held out for early stopping and the std's scale: every run of some loads
    # between the lightest and the heaviest (the unseen-load case a user meets), or runs
    # drawn at random (their loads are then also in training: an optimistic scale)
    validation: str = "loads"

    def __post_init__(self):
        if str(self.signals) not in ("auto", "3", "6", "9"):
            raise PayloadIDError(f"signals must be auto, 3, 6 or 9, not {self.signals!r}.")
        for k in ("width", "modes", "layers", "window", "hop", "predict_hop", "epochs", "batch", "patience"):
            if not int(getattr(self, k)) >= 1:
                raise PayloadIDError(f"{k} must be at least 1, got {getattr(self, k)}.")
        if self.window < 16:
            raise PayloadIDError(f"window must be at least 16 samples, got {self.window}.")
        if self.validation not in ("loads", "recordings"):
            raise PayloadIDError(f"validation must be loads or recordings, not {self.validation!r}.")
        if not self.lr > 0 or (self.rate is not None and not self.rate > 0):
            raise PayloadIDError("lr and rate must be positive.")

    def to_dict(self) -> dict:
        return asdict(self)
