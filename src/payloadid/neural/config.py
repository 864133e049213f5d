"""Training settings of the networks (no torch here: the CLI reads its defaults from this)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from payloadid.errors import PayloadIDError


# sim2real: the twin's training payloads have their centre of mass anywhere within this radius
# (m) of the default one (5 cm out from the flange), since the real tool's is not known: a
# gripper and its workpiece put it 5-20 cm out (docs/BENCHMARKS.md, "Sim to real"). A network
# that reads raw currents trained at one COM misreads a payload at another.
SIM2REAL_COM_SPREAD = 0.2

# a network's size (width, kept modes K, Fourier layers) where none is given: seed 2's for the
# networks of the papers; physics_fno's FNO only corrects its least squares, and with 8 modes
# (its window averaged to 32 samples) it reads the same over three seeds at about half the
# cost (docs/BENCHMARKS.md, "physics_fno's size")
SIZE = {"width": 32, "modes": 16, "layers": 4}
MODEL_SIZES = {"physics_fno": {"width": 32, "modes": 8, "layers": 4}}


def model_size(model: str, width: int | None = None, modes: int | None = None, layers: int | None = None) -> dict:
    """The size a network of `model` is built with: each setting given, else the model's own."""
    own = MODEL_SIZES.get(model, SIZE)
    given = {"width": width, "modes": modes, "layers": layers}
    return {k: int(own[k] if v is None else v) for k, v in given.items()}


def size_help(key: str) -> str:
    """What the CLI says a size option defaults to."""
    own = ", ".join(f"{v[key]} for {m}" for m, v in MODEL_SIZES.items() if v[key] != SIZE[key])
    return f"the model's own: {own}, else {SIZE[key]}" if own else str(SIZE[key])


@dataclass(frozen=True)
class TrainConfig:
    model: str = "physics_fno"  # the best of benchmarks/bench_neural.py (docs/BENCHMARKS.md)
    signals: str = "auto"  # auto (the largest set the recordings have) | 3 | 6 | 9 (seed 2 Table 5)
    width: int | None = None  # channels inside the network (None: the model's own, model_size)
    modes: int | None = None  # Fourier modes kept, K (None: the model's own)
    layers: int | None = None  # Fourier layers (None: the model's own)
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
            if getattr(self, k) is not None and not int(getattr(self, k)) >= 1:
                raise PayloadIDError(f"{k} must be at least 1, got {getattr(self, k)}.")
        if self.window < 16:
            raise PayloadIDError(f"window must be at least 16 samples, got {self.window}.")
        if self.validation not in ("loads", "recordings"):
            raise PayloadIDError(f"validation must be loads or recordings, not {self.validation!r}.")
        if not self.lr > 0 or (self.rate is not None and not self.rate > 0):
            raise PayloadIDError("lr and rate must be positive.")

    def to_dict(self) -> dict:
        return asdict(self)
