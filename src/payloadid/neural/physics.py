"""physics_fno, past the papers: an operator whose input is physics, not raw signals.

Per sample of a loaded run aligned to an unloaded run of the same trajectory (the classical
pair preparation): the payload regressor rows Y(q, qd, qdd) of every joint (10 columns a
joint), the measured torque difference k (i_loaded - i_unloaded) less the nominal arm's own
torque change between the two motions (TS's tracking correction) and sign(qd). The
kinematics come from the model; the network learns the part the rigid-body model misses
(friction change, drive, lag) and the map from (Y, torque difference) to the mass. The
training set's unloaded run is kept in the checkpoint, so predict needs only the new
recording (or another unloaded run of another trajectory, even of another robot).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch
from torch import nn

from payloadid.dynamics.model import Dynamics
from payloadid.errors import PayloadIDError
from payloadid.identification.base import register
from payloadid.identification.classical import load_calibration
from payloadid.identification.design import motion_torques
from payloadid.identification.solve import N_BLOCKS, time_blocks
from payloadid.neural.data import Reference
from payloadid.neural.estimator import (
    ESTIMATORS, UNLOADED_SIGNALS, NeuralEstimator, line_loo_errors, output_fit, unloaded_recording_of,
    unloaded_signals,
)
from payloadid.neural.models import register_model
from payloadid.neural.models.fno import FNOTrunk, Head
from payloadid.recording.record import Recording
from payloadid.robots.catalog import get_robot
from payloadid.signal.prepare import SignalConfig, prepare_pair

PAIR_SIGNAL = SignalConfig(decimate_to=None)  # every sample: the network wants the whole sequence
SIGNALS = UNLOADED_SIGNALS  # the pair's signals, what its unloaded run is kept with
CORRECTION = 0.25  # largest correction of the least-squares mass, in std of the training masses
# the correction's FNO (and, in a network trained now, the least squares) reads the window averaged
# down to this many samples per kept mode: its spectral layers keep K modes, and 4 K samples hold
# twice those; more only costs (docs/NEURAL.md)
SAMPLES_PER_MODE = 4
# added to the diagonal of the least squares' normal equations before any unknown is eliminated (the
# pivots then stay at least this): a column of zeros (a joint at rest all window) has a zero row too,
# which then drops out. Not smaller: ONNX Runtime removes an Add of a constant
# that is 0 in float32 (1e-300 was), and its graph gave NaN for such a window
PIVOT_FLOOR = 1e-30


def trunk_pool(window: int, modes: int) -> int:
    """Samples averaged into one for the correction's FNO: window // (SAMPLES_PER_MODE modes), at least 1."""
    return max(1, int(window) // (SAMPLES_PER_MODE * int(modes)))


def _spread(x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, channels, 1)
    """x.std(-1) + 1e-6 with the window's length a constant: an exported graph then reads it
    without computing the length from the input's shape (five operations fewer)."""
    t = int(x.shape[-1])
    d = x - x.mean(dim=-1, keepdim=True)
    return torch.sqrt((d * d).sum(dim=-1, keepdim=True) * (1.0 / (t - 1))) + 1e-6


def eliminate(g: torch.Tensor, pivots) -> torch.Tensor:
    """Gaussian elimination of the unknowns `pivots` from the normal equations g (..., n, n) of
    a least-squares fit (its last row and column the right-hand side): what remains is the fit
    of the other unknowns with these projected out (Frisch-Waugh). A fixed handful of matrix
    operations: it exports to ONNX, and at a window's size an ONNX run costs by its operations.
    No pivot may be zero: _mass adds PIVOT_FLOOR to the diagonal first (once, not a pivot at a time)."""
    for p in pivots:
        row = g[..., p:p + 1, :]
        g = g - g[..., :, p:p + 1] * (row / row[..., p:p + 1])
    return g


def _ls_columns(dof: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """index (7 dof,), keep and ones (7 dof, 1): channels[index] * keep + ones are, per joint, the
    columns [offset, Coulomb, 3 first moments, mass] and the torque difference (one gather,
    not a slice a column)."""
    index = torch.zeros(7 * dof, dtype=torch.long)
    keep = torch.ones(7 * dof, 1, dtype=torch.float64)
    ones = torch.zeros(7 * dof, 1, dtype=torch.float64)
    for j in range(dof):
        r = 7 * j
        keep[r], ones[r] = 0.0, 1.0  # the offset's column is ones
        index[r + 1] = 11 * dof + j  # sign(qd)
        index[r + 2:r + 5] = torch.arange(10 * j + 1, 10 * j + 4)  # Y's first-moment columns
        index[r + 5] = 10 * j  # Y's mass column
        index[r + 6] = 10 * dof + j  # torque difference
    return index, keep, ones


def _joint_columns(x: torch.Tensor, index, keep, ones, dof: int, offset=1.0) -> torch.Tensor:
    """(batch, dof, 7, time) each joint's least-squares columns and torque difference from
    channels x (batch, channels, time), in float64 (_ls_columns' gather). offset 0: the offset
    columns are zeros, so each joint's offset drops out of the fit (PIVOT_FLOOR)."""
    return (x[:, index].double() * keep + ones * offset).reshape(-1, dof, 7, int(x.shape[-1]))


@register_model("physics_fno")
class PhysicsFNO(nn.Module):
    """Least squares inside, an FNO for what it misses. Channels (raw units, not normalised):
    Y rows (dof x 10), torque difference (dof), sign(qd) (dof). Per window, the torque
    difference is solved for the mass and COM columns of Y with a Coulomb and an offset term
    per joint (what TS does, without its calibration); an FNO on the channels, each scaled by
    its own spread in the window (so the sizes of a robot do not enter), learns the correction:
    the drive's gain, friction change, lag. Output: the LS mass through a learned line + a bounded
    correction."""

    # Untrained, the correction is zero and the operator is its least squares: early stopping
    # keeps that start where no epoch beats it on the held-out loads. A network from random
    # weights is no such candidate: it predicts about the training mean, which a held-out
    # load in the middle of the range favours.
    start_is_an_estimate = True

    def __init__(self, channels: int, length: int, width: int = 32, modes: int = 16, layers: int = 4,
                 y_mean: float = 0.0, y_std: float = 1.0, pool: int = 1, pool_all: bool = False):
        super().__init__()
        self.dof = channels // 12
        # pool: samples the FNO's input averages into one (trunk_pool; 1, every sample, in a checkpoint
        # from before it). pool_all: the least squares and the spread read that averaged window too
        # (False in a checkpoint from before: they read every sample)
        self.pool = int(pool)
        self.pool_all = bool(pool_all)
        if self.pool < 1 or length // self.pool < 2:
            raise PayloadIDError(f"physics_fno cannot average {pool} samples into one in a window of {length}.")
        if channels != 12 * self.dof:
            raise PayloadIDError(f"physics_fno needs 12 channels a joint, got {channels}.")
        self.trunk = FNOTrunk(channels, width, modes, layers)
        self.head = Head(width)
        # the least squares' mass read as ls_offset (kg) + ls_scale x it: set before training to
        # the line of the training runs' masses on it (start_line), so the correction learns
        # only what that line misses
        self.ls_scale = nn.Parameter(torch.ones(1))
        self.ls_offset = nn.Parameter(torch.zeros(1))
        # untrained, the operator is the least squares: the correction's output starts at zero
        # (a random start moved the mass by up to the bound and took many epochs to undo)
        with torch.no_grad():
            self.head.net[-1].weight[0].zero_()
            self.head.net[-1].bias[0].zero_()
        self.register_buffer("y", torch.tensor([y_mean, y_std], dtype=torch.float32))
        index, keep, ones = _ls_columns(self.dof)  # constants, not state: checkpoints stay as they were
        self.register_buffer("index", index, persistent=False)
        self.register_buffer("keep", keep, persistent=False)
        self.register_buffer("ones", ones, persistent=False)
        self.register_buffer("index_centred", index.reshape(self.dof, 7)[:, 1:].reshape(-1), persistent=False)
        self.register_buffer("ridge", 1.0 + 1e-9 * torch.eye(7, dtype=torch.float64), persistent=False)
        # each joint's weight in the least squares: 1 / its residual variance over the training
        # windows (the estimator sets it; WLS, as TS weighs its joints); ones: plain least squares
        self.register_buffer("joint_w", torch.ones(self.dof, dtype=torch.float64))
        # 1: the least squares fits an offset a joint (a current offset that differs between the
        # runs), 0: it does not (the offset can also absorb the payload's gravity torque where that
        # is nearly constant along the trajectory). Chosen at training on the training runs
        # (choose_offset), as TS chooses its nuisance terms from the data
        self.register_buffer("offset", torch.ones(1, dtype=torch.float64))
        # False: the least squares alone, without the learned correction (another robot than the
        # training one, PhysicsFNOEstimator.use_robot); not state, a checkpoint loads with it on
        self.correct = True

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # a checkpoint from before the joint weights: its least squares weighed the joints alike
        state_dict.setdefault(prefix + "joint_w", torch.ones(self.dof, dtype=torch.float64))
        state_dict.setdefault(prefix + "ls_offset", torch.zeros(1))  # from before the start line: none
        state_dict.setdefault(prefix + "offset", torch.ones(1, dtype=torch.float64))  # from before: always an offset
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def joint_normal_equations(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time)
        """(batch, dof, 7, 7): each joint's normal equations of its columns [offset, Coulomb,
        3 first moments, mass | torque difference], unweighted."""
        cols = _joint_columns(x, self.index, self.keep, self.ones, self.dof, self.offset)  # (batch, dof, 7, time)
        return cols @ cols.transpose(-1, -2)

    def weighted_normal_equations(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time)
        """(batch, dof, 7, 7) joint_normal_equations with each joint's weight and the ridge: a
        ridge of 1e-9 of each diagonal, so an unknown the rows do not determine (a joint that
        never reverses: its sign is its offset) drops out instead of dividing by zero."""
        return self.joint_normal_equations(x) * (self.ridge * self.joint_w[:, None, None])

    def least_squares_mass(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch,)
        return self._mass(self.weighted_normal_equations(x), own=2)

    def run_least_squares(self, x: torch.Tensor, chunk: int = 256) -> tuple[float, float]:  # (windows, channels, time)
        """(The least-squares mass of one run from all its windows x at once, the mean of the
        windows' own masses), from one pass over the windows. The run's: their normal
        equations summed before any unknown is eliminated, so the run has one offset and one
        Coulomb term a joint, as TS fits a run; each window's own least squares (what forward
        reads, least_squares_mass) has its own, and the mean of the windows' masses is the
        noisier (docs/NEURAL.md). Overlapping windows count a sample as often as it is in
        one: a weighted least squares."""
        total, own = self._run_normal_equations(x, chunk)
        return float(self._mass(total[None], own=2)[0]), float(own.double().mean())

    def run_least_squares_without_each_joint(self, x: torch.Tensor, chunk: int = 256) -> np.ndarray:
        """(dof,) run_least_squares' run mass with joint j's rows left out, for each j: how far
        the joints agree on the mass (physics_fno's jackknife over joints on another robot)."""
        total, _ = self._run_normal_equations(x, chunk)
        keep = 1.0 - torch.eye(self.dof, dtype=total.dtype)  # (dof, dof): row j leaves joint j out
        return self._mass(total[None] * keep[:, :, None, None], own=2).double().numpy()

    def _run_normal_equations(self, x: torch.Tensor, chunk: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(dof, 7, 7) the weighted normal equations of all the windows x summed, (windows,) each
        window's own mass, in chunks of windows."""
        total, own = 0.0, []
        for c in range(0, x.shape[0], chunk):
            g = self.weighted_normal_equations(self.rows(x[c:c + chunk]))  # (batch, dof, 7, 7)
            total = total + g.sum(0)
            own.append(self._mass(g, own=2))
        return total, torch.cat(own)

    def least_squares_mass_centred(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch,)
        """least_squares_mass with each joint's offset eliminated by centring its columns on
        their means instead of a row of ones: the same mass to the ridge's 1e-9 (here on the
        centred diagonal), with a seventh fewer columns, one pivot fewer and no pass over the
        samples in float64 but the centring and the product: faster in an exported graph.
        Without the offset (self.offset 0) the columns are not centred."""
        n, t = self.dof, int(x.shape[-1])
        cols = x[:, self.index_centred].double()  # (batch, 6 dof, time): [Coulomb, 3 first moments, mass | dtau]
        mean = self.offset * cols.mean(-1, keepdim=True)  # (batch, 6 dof, 1)
        cols = (cols - mean).reshape(-1, n, 6, t)
        mean = mean.reshape(-1, n, 6, 1)
        # ridge and joint weights are constants: one product in a graph. forward's ridge is 1e-9 of
        # each uncentred column's sum of squares (the centred one plus t mean^2), and eliminating
        # its offset leaves 1e-9 t mean mean^T besides: both are added here, so a column nearly
        # constant in the window (a joint that does not reverse) drops out as it does in forward,
        # instead of its last 1e-4 of variation being fitted
        w = self.joint_w[:, None, None]
        g = (cols @ cols.transpose(-1, -2)) * (self.ridge[1:, 1:] * w) \
            + (mean @ mean.transpose(-1, -2)) * ((self.ridge[1:, 1:] - 1.0 + 1e-9) * t * w)
        return self._mass(g, own=1)

    def _mass(self, g: torch.Tensor, own: int) -> torch.Tensor:  # (batch, dof, m, m) -> (batch,)
        """The mass from each joint's weighted normal equations whose first `own` unknowns are
        its own (offset and Coulomb, or Coulomb alone once the offset is out), then 3 first
        moments, the mass, the torque difference."""
        g = g + PIVOT_FLOOR * torch.eye(int(g.shape[-1]), dtype=g.dtype)  # every pivot nonzero (eliminate)
        g = eliminate(g, range(own)).sum(1)  # (batch, m, m): each joint's own unknowns out
        g = eliminate(g, range(own, own + 3))  # the first moments out
        return (g[:, -2, -1] / g[:, -2, -2]).float()  # the mass

    def rows(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, channels, rows)
        """The rows the least squares reads: the window averaged over `pool` samples with
        pool_all (the regression averaged row by row, which keeps it linear in the payload),
        else every sample."""
        return nn.functional.avg_pool1d(x, self.pool) if self.pool_all and self.pool > 1 else x

    def prepare(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The parts of forward without weights: the least-squares mass (batch,) and the
        channels each by its own spread in the window (batch, channels, time). Training
        computes them once, not every epoch (a third of a training step). The channels are
        averaged over `pool` samples (batch, channels, time // pool): with pool_all before
        the least squares and the spread, else after."""
        x = self.rows(x)
        xs = x / (x.std(dim=-1, keepdim=True) + 1e-6)
        if self.pool > 1 and not self.pool_all:
            xs = nn.functional.avg_pool1d(xs, self.pool)
        return self.least_squares_mass(x), xs

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, 2)
        return self.forward_prepared(*self.prepare(x))

    def forward_export(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, 2)
        """forward, computed the way an exported graph runs fastest: the window averaged by a
        sum over a reshaped axis (with pool_all, once, before everything; else the channels
        averaged before they are divided by their spread), the FNO time-major
        (FNOTrunk.forward_time_major), the offsets out of the least squares by centring
        (least_squares_mass_centred). The same outputs to float rounding (test); training
        keeps forward, so a trained network reads the same either way."""
        return self._output(*self._export_reads(x))

    def forward_export_run(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # (windows, channels, time)
        """forward_export of one run's windows x (batch 1 upwards), and what the run's least
        squares over all of them (run_least_squares: their normal equations summed, one offset
        and one Coulomb term a joint for the run) adds to the mean of the windows' outputs,
        through the line, in normalised mass units (a scalar): what predict reads a run by
        (PhysicsFNOEstimator._run_moved and _run_shift), in one graph."""
        rows = self._export_rows(x)
        # the windows' normal equations once: each window's mass from its own, the run's from their sum
        g = self.weighted_normal_equations(rows)  # (windows, dof, 7, 7)
        m_ls = self._mass(g, own=2)
        out = self._output(m_ls, self._export_head(rows))
        return out, self.ls_scale[0] * (self._mass(g.sum(0, keepdim=True), own=2)[0] - m_ls.mean()) / self.y[1]

    def export_mass(self, x: torch.Tensor, y_mean: float, y_std: float) -> tuple[torch.Tensor, torch.Tensor]:
        """forward_export's outputs as a deployed graph reads them, mass out[:, 0] y_std + y_mean
        (batch,) and log variance out[:, 1] (batch,), with the line, the mass normalisation and
        y_std folded into one scale and one offset of the least squares' mass: ONNX Runtime folds
        products of constants, not a chain of operations on the window's mass (five operations
        fewer; the same outputs to float rounding)."""
        m_ls, out = self._export_reads(x)
        per = y_std / self.y[1]  # kg of mass a normalised unit
        mass = m_ls * (self.ls_scale * per) + ((self.ls_offset - self.y[0]) * per + y_mean)
        if self.correct:  # _output's bounded correction
            mass = mass + torch.tanh(out[:, 0] * (1.0 / CORRECTION)) * (CORRECTION * y_std)
        return mass, out[:, 1]

    def _export_reads(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The windows' least-squares masses (batch,) and the FNO's head (batch, 2: its correction
        and log variance before _output), computed as an exported graph runs fastest
        (forward_export)."""
        x = self._export_rows(x)
        return self.least_squares_mass_centred(x), self._export_head(x)

    def _export_rows(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, channels, rows)
        """rows, as an exported graph runs it fastest (_average)."""
        return self._average(x) if self.pool_all and self.pool > 1 else x  # the one pass over every sample

    def _export_head(self, rows: torch.Tensor) -> torch.Tensor:  # (batch, channels, rows) -> (batch, 2)
        """The FNO's head (correction, log variance before _output) on the rows, time-major."""
        return self.head(self.trunk.forward_time_major(self.export_channels(rows)))

    def _average(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time) -> (batch, channels, time // pool)
        """avg_pool1d as an exported graph runs it fastest: a sum over a reshaped last axis
        (ONNX Runtime's average pools reorder the window's layout first, which costs more
        than the pool)."""
        c, t = int(x.shape[1]), int(x.shape[-1]) // self.pool  # ints, and -1 for the batch: no shape operations
        if t * self.pool != int(x.shape[-1]):  # the tail avg_pool1d drops (a slice copies the window: only then)
            x = x[..., :t * self.pool]
        return x.reshape(-1, c, t, self.pool).sum(-1) * (1.0 / self.pool)

    def export_channels(self, x: torch.Tensor) -> torch.Tensor:  # (batch, channels, time)
        """prepare's scaled, averaged channels, time-major (batch, time // pool, channels), as
        forward_export computes them from the rows the least squares reads: averaged first
        (without pool_all), then divided by their spread."""
        xs = x
        if self.pool > 1 and not self.pool_all:
            xs = self._average(x)
        return (xs / _spread(x)).transpose(1, 2)

    def line(self, m_ls: torch.Tensor) -> torch.Tensor:
        """The least squares' mass (kg) through the network's line, ls_offset + ls_scale x it (kg)."""
        return self.ls_scale * m_ls + self.ls_offset

    def forward_prepared(self, m_ls: torch.Tensor, xs: torch.Tensor) -> torch.Tensor:  # -> (batch, 2)
        return self._output(m_ls, self.head(self.trunk(xs)))

    def _output(self, m_ls: torch.Tensor, out: torch.Tensor) -> torch.Tensor:  # (batch,), (batch, 2) -> (batch, 2)
        """out: the FNO's (correction, log variance) in normalised mass units."""
        base = (self.line(m_ls) - self.y[0]) / self.y[1]
        if not self.correct:
            return torch.stack([base, out[:, 1]], dim=1)
        # the network corrects the least squares, it does not replace them: its part is bounded
        # (a quarter of the training masses' std), so an input unlike the training set cannot
        # move the mass further than that
        return torch.stack([base + CORRECTION * torch.tanh(out[:, 0] / CORRECTION), out[:, 1]], dim=1)


def choose_offset(net: PhysicsFNO, x_tr: torch.Tensor, runs: list[np.ndarray], masses: np.ndarray) -> dict:
    """Set net's offset term (and its joint weights for it) from the training runs, each read
    through the line of the others (line_loo_errors on run_least_squares): the offset a
    joint is kept only where it lowers their mean squared error by more than its standard
    error, the simpler fit otherwise (the one-standard-error rule TS's nuisance choice uses).
    A current offset that differs between runs needs it (the mismatch suite's ur5-offsets,
    its training runs: 0.4 g RMS with, 5.3 g without); where the payload's gravity torque is
    nearly constant along the trajectory the offset absorbs it (gp7-asymmetric-lag: 21.0 g
    with, 2.3 g without; docs/NEURAL.md). Returns what it compared (kg, kg^2) and chose."""
    errors, weights = {}, {}
    masses = np.asarray(masses, float)
    with torch.no_grad():
        for on in (1.0, 0.0):
            net.offset.fill_(on)
            weights[on] = joint_weights(joint_residual_variance(net, x_tr))
            net.joint_w.copy_(weights[on])
            errors[on] = line_loo_errors(np.array([net.run_least_squares(torch.from_numpy(r))[0] for r in runs]),
                                         masses)
        gain = errors[0.0] ** 2 - errors[1.0] ** 2  # (runs,) what the offset takes off each run's squared error
        se = float(gain.std(ddof=1) / np.sqrt(len(gain))) if len(gain) > 1 else np.inf
        on = 1.0 if float(gain.mean()) > se else 0.0
        net.offset.fill_(on)
        net.joint_w.copy_(weights[on])
    rms = {k: float(np.sqrt(np.mean(v ** 2))) for k, v in errors.items()}
    return {"offset": bool(on), "press_kg": {"with offset": rms[1.0], "without": rms[0.0]},
            "gain_kg2": float(gain.mean()), "gain_se_kg2": se}


def start_line(net: PhysicsFNO, runs: list[np.ndarray], masses: np.ndarray) -> None:
    """Set net's ls_offset and ls_scale to the line (output_fit) of the training runs' masses on
    their least squares (run_least_squares; runs: each (windows, channels, time)): where
    the drive's torque per ampere is off the catalog's on every joint alike, or the friction
    change between the two runs grows with the load, the least squares read every mass off by
    a few per cent (the KR 20 member of the mismatch suite: 8 % low). Left as it was, the
    correction learned that line, noisily: it read the member's unseen loads at 44 g, 27 g
    from the line (docs/NEURAL.md)."""
    with torch.no_grad():
        m = [net.run_least_squares(torch.from_numpy(r))[0] for r in runs]
        a, b = output_fit(np.array(m), np.asarray(masses, float))
        net.ls_offset.fill_(a)
        net.ls_scale.fill_(b)


def joint_weights(residual_var: torch.Tensor) -> torch.Tensor:
    """(dof,) each joint's weight in physics_fno's least squares, relative to their mean: 1 /
    its residual variance over the training windows (weighted least squares, as TS weighs its
    joints)."""
    w = 1.0 / torch.clamp(residual_var, min=1e-12 * float(residual_var.max()) + 1e-300)
    return w / w.mean()


def joint_solutions(g: torch.Tensor) -> torch.Tensor:  # (batch, dof, 7, 7) -> (batch, dof, 7)
    """Each joint's coefficients v of the unweighted least squares of the normal equations g
    (joint_normal_equations: every joint's offset and Coulomb, the payload's first moments and
    mass), with -1 on the torque difference: v . columns is minus the residual."""
    n = int(g.shape[1])
    own = [torch.tensor([2 * j, 2 * j + 1, *range(2 * n, 2 * n + 4)]) for j in range(n)]  # joint j's 6 unknowns
    a = torch.zeros(g.shape[0], 2 * n + 4, 2 * n + 4, dtype=torch.float64)
    r = torch.zeros(g.shape[0], 2 * n + 4, dtype=torch.float64)
    for j, ix in enumerate(own):
        a[:, ix[:, None], ix[None, :]] += g[:, j, :6, :6]
        r[:, ix] += g[:, j, :6, 6]
    sol = torch.linalg.lstsq(a, r[..., None], driver="gelsd").solution[..., 0]  # a joint at rest: rank-deficient
    minus = -torch.ones(sol.shape[0], 1, dtype=torch.float64)
    return torch.stack([torch.cat([sol[:, ix], minus], dim=1) for ix in own], dim=1)


def joint_residual_variance(net: PhysicsFNO, x: torch.Tensor, chunk: int = 256) -> torch.Tensor:
    """(dof,) each joint's residual variance (N.m^2), averaged over the windows x (batch,
    channels, time), of each window's own unweighted least squares (joint_solutions, on the
    rows least_squares_mass reads)."""
    n = net.dof
    total = torch.zeros(n, dtype=torch.float64)
    rows = 0
    for c in range(0, x.shape[0], chunk):
        xr = net.rows(x[c:c + chunk])
        rows += xr.shape[0] * xr.shape[-1]
        g = net.joint_normal_equations(xr)  # (batch, dof, 7, 7)
        v = joint_solutions(g)  # an offset column of zeros (net.offset 0): its coefficient 0
        total += torch.einsum("bji,bjik,bjk->j", v, g, v)  # the residual sums of squares
    return total / rows


def least_squares_residual(x: torch.Tensor, offset=1.0) -> np.ndarray:
    """(batch, dof, time) the torque difference less its unweighted least-squares fit
    (joint_solutions; offset 0: without the offsets) over each of x's (batch, channels, time)
    every sample: physics_fno's channels, whichever network reads them."""
    n = int(x.shape[1]) // 12
    cols = _joint_columns(x, *_ls_columns(n), n, offset)  # (batch, dof, 7, time)
    v = joint_solutions(cols @ cols.transpose(-1, -2))  # (batch, dof, 7)
    return (-(v[..., None] * cols).sum(2)).numpy()


def physics_channels(dyn: Dynamics, gains, unloaded: Recording, loaded: Recording,
                     rate: float | None = None, tracking: bool = True, braking=None) -> np.ndarray:
    """(N, channels) of the pair: Y rows (nv x 10), torque difference (nv), sign(qd) (nv), on a
    uniform clock of `rate` (None: the unloaded run's). tracking: the nominal arm's own torque
    change between the two motions taken out of the torque difference, as TS does
    (motion_torques); False in a checkpoint from before it. Without it the least squares read
    the UR10e twin's masses along a curve, +-11 g about their line (docs/NEURAL.md). braking:
    the drive's braking ratio per joint (signal.prepare.drive_torque; None: 1, as a
    checkpoint from before read): with one torque per ampere the mismatch suite's KR 20,
    trained on its own runs, read its test loads at 13.2 g RMSE; with the training runs' own
    ratios and the offset choice (choose_offset) 6.1 g, calibrated TS's (docs/NEURAL.md)."""
    return _channels_and_change(dyn, gains, unloaded, loaded, rate, tracking, braking)[0]


def _channels_and_change(dyn: Dynamics, gains, unloaded: Recording, loaded: Recording, rate: float | None,
                         tracking: bool, braking=None) -> tuple[np.ndarray, np.ndarray]:
    """physics_channels, and the arm's own torque change (N, nv) taken out of their torque
    difference (zeros without tracking): the torque difference's measured part is the sum."""
    u, lo, _ = prepare_pair(unloaded, loaded, PAIR_SIGNAL if rate is None else replace(PAIR_SIGNAL, rate=rate))
    tau_u, tau_l, y = motion_torques(dyn, u, lo)  # (N, nv), (N, nv), (N, nv, 10)
    dtau = lo.torque(gains, braking) - u.torque(gains, braking)  # (N, nv)
    change = tau_l - tau_u if tracking else np.zeros_like(dtau)
    x = np.hstack([y.reshape(y.shape[0], -1), dtau - change, np.tanh(lo.qd / 0.01)]).astype(np.float32)
    return x, change.astype(np.float32)


def channel_labels(dof: int) -> list[str]:
    return ([f"Y[{j + 1},{c}]" for j in range(dof) for c in range(10)] + [f"dtau[{j + 1}]" for j in range(dof)]
            + [f"sign_qd[{j + 1}]" for j in range(dof)])


def pair_windows(x: np.ndarray, length: int, hop: int, src: str = "the run") -> np.ndarray:
    """(n_windows, channels, length) every `hop` samples."""
    if x.shape[0] < length:
        raise PayloadIDError(f"{src} is too short for one window of {length} samples after alignment and trimming.")
    offs = range(0, x.shape[0] - length + 1, hop)
    return np.stack([x[o:o + length].T for o in offs])


class PhysicsFNOEstimator(NeuralEstimator):
    default_model = "physics_fno"
    normalise_inputs = False  # the least squares inside needs the channels in their units

    def _spec(self, robot):
        name = robot or self.robot
        if name is None:
            raise PayloadIDError("physics_fno needs the robot (its payload regressor): give robot=... or record it.")
        return get_robot(name)

    def _training_windows(self, recordings, masses, win, robot, k0, braking=None):
        masses = np.asarray(masses, float)
        if k0 is None:
            raise PayloadIDError("physics_fno needs an unloaded (0 kg) run among the training recordings.")
        spec = self._spec(robot)
        self._dyn = Dynamics(spec)
        u = recordings[k0]  # prepare_pair names a missing signal in one sentence
        gains = spec.torque_per_amp()
        keep = [k for k in range(len(recordings)) if k != k0]  # the reference itself is no example
        self.tracking_ = True
        self.run_least_squares_ = True
        # the training drive's braking ratios, 1 on a joint its runs do not determine
        self.braking_ = np.array([1.0 if r is None else r for r in (braking or [None] * spec.dof)], float)
        xs = [pair_windows(physics_channels(self._dyn, gains, u, recordings[k], braking=self.braking_), win.length,
                           win.hop, recordings[k].meta.get("source", f"run {k + 1}")) for k in keep]
        self.unloaded_ = unloaded_signals(u)
        self.gains_ = gains
        ref = Reference(u.t - u.t[0], u.signals["q"], float(u.rate), np.zeros(0, int), np.zeros(0, int))
        return SIGNALS, ref, xs, masses[keep]

    needs_unloaded = True  # predict takes the torque difference against an unloaded run

    @property
    def input_signals(self) -> tuple[str, ...]:
        return ("q", "qd", PAIR_SIGNAL.current)

    def unloaded_recording(self) -> Recording:
        """The training set's unloaded run (what predict compares with by default)."""
        return unloaded_recording_of(self.unloaded_, self.robot_)

    def _run_windows(self, rec: Recording, unloaded=None) -> np.ndarray:
        return self._run_windows_and_currents(rec, unloaded)[0]

    def _run_windows_and_currents(self, rec: Recording, unloaded=None) -> tuple[np.ndarray, np.ndarray]:
        """The windows, and the same with the measured torque difference in place of the
        tracking-corrected one: what a drive's torque per ampere multiplies."""
        if not hasattr(self, "_dyn"):
            self._dyn = Dynamics(self._spec(self.robot_))
        u = unloaded if unloaded is not None else self.unloaded_recording()
        # on the training clock: a window is as many samples as the network was trained on
        x, change = _channels_and_change(self._dyn, self.gains_, u, rec, float(self.reference_.rate), self.tracking_,
                                         self.braking_)
        src = rec.meta.get("source", "the run")
        measured = x.copy()
        measured[:, 10 * self.dof_:11 * self.dof_] += change
        return (pair_windows(x, self.window_.length, self.window_.predict_hop, src),
                pair_windows(measured, self.window_.length, self.window_.predict_hop, src))

    def _channel_names(self) -> list[str]:
        return channel_labels(self.dof_)

    def _residual_blocks(self, x: np.ndarray) -> list[np.ndarray]:
        """The run's windows x (pair_windows' every predict_hop samples) with the residual of
        the run's least squares (least_squares_residual, over all its samples) added to the
        torque difference over one time block (time_blocks) each."""
        n = self.dof_
        at = (np.arange(x.shape[0]) * self.window_.predict_hop)[:, None] + np.arange(x.shape[-1])  # (windows, time)
        samples = int(at.max()) + 1
        run = np.zeros((x.shape[1], samples), x.dtype)  # the run's channels, sample by sample
        for w in range(x.shape[0]):
            run[:, at[w]] = x[w]
        net = getattr(self, "net_", None)
        offset = net.offset if isinstance(net, PhysicsFNO) else 1.0
        r = least_squares_residual(torch.from_numpy(run[None]), offset)[0]  # (dof, samples)
        block = time_blocks(samples, 1, N_BLOCKS)
        dtau = slice(10 * n, 11 * n)
        out = []
        for b in np.unique(block):
            xb = x.copy()
            xb[:, dtau] += np.where(block == b, r, 0.0)[:, at].transpose(1, 0, 2)  # (windows, dof, time)
            out.append(xb)
        return out

    def _drive_reference(self, recordings, unloaded) -> None:
        return None  # unloaded_ is the reference, kept with the model

    def _reference_unloaded(self) -> Recording:
        return self.unloaded_recording()

    def _current_channels(self) -> list[list[int]]:
        """The torque difference reads both runs' currents: with both scaled, joint j's dtau is."""
        return [[10 * self.dof_ + j] for j in range(self.dof_)]

    def use_robot(self, robot: str) -> "PhysicsFNOEstimator":
        """Predict for another robot (its payload regressor and nominal gains; give the unloaded
        run of its trajectory to predict): whether the operator transfers without retraining.
        On another robot than the training one, physics_fno reads its least squares alone: the
        correction was learned on the training robot's drive, friction and signals, and on the
        mismatch suite's UR10e members it moved the lightest payload by several std
        (docs/BENCHMARKS.md, "The drive part through a calibration; another robot through the
        least squares alone"); use_robot(training robot) puts it back."""
        spec = get_robot(robot)
        if spec.dof != self.dof_:
            raise PayloadIDError(f"robot {robot} has {spec.dof} joints; the model was trained on {self.dof_}.")
        self._dyn, self.gains_, self._feature_robot = Dynamics(spec), spec.torque_per_amp(), robot
        if isinstance(getattr(self, "net_", None), PhysicsFNO):
            self.net_.correct = robot == self.robot_
        return self

    def use_calibration(self, calibration) -> "PhysicsFNOEstimator":
        """NeuralEstimator.use_calibration, and the least squares' offset a joint as the
        calibration chose it where the mass was known (Calibration.candidate: TS reads a pair
        through a calibration with its offset setting, since in a pair of unknown mass the
        offset trades with the payload's gravity torque); without one, the training runs'
        choice (choose_offset)."""
        cal = load_calibration(calibration)
        super().use_calibration(cal)
        if isinstance(getattr(self, "net_", None), PhysicsFNO):
            trained = (getattr(self, "least_squares_terms_", None) or {}).get("offset", True)
            self.net_.offset.fill_(float(trained if cal is None else cal.candidate[0]))
        return self

    def _check_robot(self, r: Recording) -> None:
        mine = getattr(self, "_feature_robot", self.robot_)
        if r.meta.get("robot") and mine and r.meta["robot"] != mine:
            raise PayloadIDError(f"{r.meta.get('source', 'the recording')} was recorded on {r.meta['robot']!r}; the "
                                 f"model's physics is {mine!r} (use_robot to predict for another robot).")

    def _model_extra(self, ynorm) -> dict:
        return {"y_mean": float(ynorm.mean), "y_std": float(ynorm.std),
                "pool": trunk_pool(self.window, self.size()["modes"]), "pool_all": True}

    def _start_model(self, net, x_tr: np.ndarray, runs: list[np.ndarray], masses: np.ndarray) -> None:
        self.least_squares_terms_ = choose_offset(net, torch.from_numpy(x_tr), runs, masses)
        start_line(net, runs, masses)

    def _summary_extra(self) -> dict:
        """The braking ratios its torque difference reads, and the least squares' offset choice
        (choose_offset; physics_fno, not the PINN)."""
        out = {"braking_ratios_read": np.asarray(self.braking_).tolist()}
        if getattr(self, "least_squares_terms_", None):
            out["least_squares"] = self.least_squares_terms_
        return out

    def _reads_run_least_squares(self, net) -> bool:
        """Whether a run is read through one least squares over all its windows (_run_moved): a
        physics_fno network, not a checkpoint from before it (which reads the mean of its
        windows, as it was trained)."""
        return isinstance(net, PhysicsFNO) and getattr(self, "run_least_squares_", False)

    def _run_moved(self, net, x: torch.Tensor) -> float:
        """The run's least squares over all its windows at once less the mean of the windows'
        own (run_least_squares), kg: a run is read by the first, not the mean of the second;
        the windows' corrections and spread as they are."""
        if not self._reads_run_least_squares(net):
            return 0.0
        with torch.no_grad():
            run, windows = net.run_least_squares(x)
        return run - windows

    def _joint_readings(self, x: np.ndarray) -> np.ndarray | None:
        """On another robot, where the correction is off: the run's reading with each joint left
        out of its least squares in turn (run_least_squares_without_each_joint, through the
        network's lines). Where the least squares misses that robot's effects (the mismatch
        suite's GP7: asymmetric friction and lag) its joints disagree on the mass, and the
        reading moved by 2x its std with the weights of the joints."""
        net = getattr(self, "net_", None)
        if not (self._reads_run_least_squares(net) and not net.correct):
            return None
        with torch.no_grad():
            m = net.run_least_squares_without_each_joint(self._network_input(x))  # as _predict_many reads x
        a, b = self.output_fit_
        with torch.no_grad():
            return a + b * net.line(torch.from_numpy(m)).numpy()

    def _run_shift(self, net, moved: float) -> float:
        """moved through the network's line, in its normalised mass units."""
        if not moved:
            return 0.0
        return float(net.ls_scale.detach()) * moved / float(net.y[1])

    def _extra_state(self) -> dict:
        return {"unloaded": {k: np.asarray(v).tolist() for k, v in self.unloaded_.items()},
                "gains": np.asarray(self.gains_).tolist(), "tracking_correction": bool(self.tracking_),
                "run_least_squares": bool(getattr(self, "run_least_squares_", False)),
                "braking": np.asarray(self.braking_).tolist()}

    def _load_extra(self, ck: dict) -> None:
        self.unloaded_ = {k: np.asarray(v) for k, v in ck["unloaded"].items()}
        self.gains_ = np.asarray(ck["gains"])
        self.tracking_ = bool(ck.get("tracking_correction", False))  # a checkpoint from before: trained without
        self.run_least_squares_ = bool(ck.get("run_least_squares", False))  # from before: the windows' mean
        self.braking_ = np.ones(len(self.gains_)) if ck.get("braking") is None else np.asarray(ck["braking"], float)
        # the training summary keeps the choice (from before it: the offset always)
        self.least_squares_terms_ = self.summary_.get("least_squares")
        if self.least_squares_terms_ and isinstance(getattr(self, "net_", None), PhysicsFNO):
            self.net_.offset.fill_(float(self.least_squares_terms_["offset"]))  # the trained choice, not a calibration's


ESTIMATORS["physics_fno"] = register("physics_fno", "neural")(PhysicsFNOEstimator)


class PINNEstimator(PhysicsFNOEstimator):
    """The PINN on physics_fno's channels: the rigid-body residual weighs into the loss."""

    default_model = "pinn"
    physics_weight = 0.1

    def _extra_loss(self, net, x):
        return self.physics_weight * net.physics_residual(x).mean()

    def _model_extra(self, ynorm) -> dict:
        extra = super()._model_extra(ynorm)
        del extra["pool"], extra["pool_all"]  # the PINN's own pooling is a setting of its own
        return extra

    def _start_model(self, net, x_tr, runs, masses):
        rms = np.sqrt(np.mean(np.square(x_tr, dtype=np.float64), axis=(0, 2)))  # (channels,)
        net.scale.copy_(torch.from_numpy(np.where(rms > 0, rms, 1.0).astype(np.float32)))


ESTIMATORS["pinn"] = register("pinn", "neural")(PINNEstimator)
