"""Where the arm may go: a floor, a box, and no link into another.

Each moving link is a capsule: the segment between consecutive joint origins (the last
one to the flange, and on past it by the tool length) with a radius from the robot's size.
Every capsule after the shoulder keeps `margin` above the floor and inside the box (the
base and the first link turn about the vertical axis and stay where they are mounted);
capsules of links that are not neighbours in the chain keep apart by their radii. Pairs that already touch at the
home pose (the short wrist links) are structural and not checked. That is a coarse model,
enough to keep an excitation off the table and out of itself; a user with meshes should
check those.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from payloadid.dynamics.model import Dynamics
from payloadid.errors import PayloadIDError


@dataclass(frozen=True)
class Workspace:
    floor: float | None = 0.0  # m, height of the floor in the base frame (the base plane); None: no floor
    box: tuple | None = None  # (xmin, ymin, zmin, xmax, ymax, zmax) m in the base frame; None: no box
    margin: float = 0.05  # m kept from the floor and the box's walls
    self_collision: bool = True
    tool_length: float = 0.1  # m the payload reaches past the flange along its z axis
    radius: float | None = None  # m, capsule radius; None: 6 % of the robot's reach

    def __post_init__(self):
        if self.margin < 0 or self.tool_length < 0 or (self.radius is not None and not self.radius > 0):
            raise PayloadIDError("workspace margin and tool_length must not be negative, radius must be positive.")
        if self.box is not None:
            b = np.asarray(self.box, float)
            if b.shape != (6,) or not np.all(np.isfinite(b)) or np.any(b[3:] <= b[:3]):
                raise PayloadIDError("workspace box must be six numbers xmin, ymin, zmin, xmax, ymax, zmax with each "
                                     "max above its min.")

    @classmethod
    def none(cls) -> "Workspace":
        return cls(floor=None, box=None, self_collision=False)


class Capsules:
    """Capsule segments of a robot, evaluated along trajectories."""

    def __init__(self, dyn: Dynamics, ws: Workspace):
        self.dyn, self.ws = dyn, ws
        self.model = dyn.model
        home = np.asarray(dyn.spec.home, float)
        pts = self.points(home[None])[0]
        reach = max(float(np.max(np.linalg.norm(pts - pts[0], axis=1))), 0.2)
        self.radius = ws.radius if ws.radius is not None else 0.06 * reach
        n = pts.shape[0] - 1  # segments: point k to k + 1
        # the base and the link from the first joint to the second only turn about the base's
        # vertical axis: they stay where they are mounted, so the floor and the box start after them
        self.moving = list(range(2, n))
        pairs = [(a, b) for a in range(n) for b in range(a + 2, n)]
        d0 = seg_distance(pts[None, [a for a, _ in pairs]], pts[None, [a + 1 for a, _ in pairs]],
                          pts[None, [b for _, b in pairs]], pts[None, [b + 1 for _, b in pairs]])[0] if pairs else []
        self.pairs = [p for p, d in zip(pairs, d0) if d > 2 * self.radius]
        # a link that sits lower than the margin at the home pose (a shoulder near the table)
        # may not go lower than it is there
        self.slack = {k: np.minimum(0.0, v[0]) for k, v in self._raw(home[None]).items() if k != "self"}

    def points(self, q: np.ndarray) -> np.ndarray:
        """(N, nv + 2, 3): base, every joint origin, the flange, the tool tip; base frame.
        Forward kinematics batched over the samples (a serial chain of revolute joints)."""
        q = np.asarray(q, float)
        n = q.shape[0]
        rot = np.broadcast_to(np.eye(3), (n, 3, 3))
        pos = np.zeros((n, 3))
        out = np.empty((n, self.model.njoints + 2, 3))
        out[:, 0] = 0.0
        for i, (r0, p0, axis) in enumerate(self._chain):
            pos = pos + rot @ p0
            rot = rot @ r0 @ _axis_rotation(axis, q[:, i])
            out[:, i + 1] = pos
        fr, fp = self._flange
        fpos = pos + rot @ fp
        out[:, -2] = fpos
        out[:, -1] = fpos + (rot @ fr)[:, :, 2] * self.ws.tool_length
        return out

    @property
    def _chain(self):
        if not hasattr(self, "_chain_cache"):
            m = self.model
            chain = []
            for i in range(1, m.njoints):
                kind = m.joints[i].shortname()
                if kind == "JointModelRevoluteUnaligned":
                    axis = np.array(m.joints[i].extract().axis, float)
                else:
                    axis = {"X": np.array([1.0, 0, 0]), "Y": np.array([0, 1.0, 0]), "Z": np.array([0, 0, 1.0])}[kind[-1]]
                pl = m.jointPlacements[i]
                chain.append((np.array(pl.rotation), np.array(pl.translation), axis))
            f = m.frames[self.dyn.flange_id].placement
            self._chain_cache = chain
            self._flange_cache = (np.array(f.rotation), np.array(f.translation))
        return self._chain_cache

    @property
    def _flange(self):
        self._chain  # noqa: B018 (fills the cache)
        return self._flange_cache

    def clearances(self, q: np.ndarray, per_sample: bool = False) -> dict[str, np.ndarray]:
        """Per kind, the clearance (m, negative: violated) by segment: the smallest over the
        samples, or (per_sample) (N, segments)."""
        raw = self._raw(q)
        out = {k: v - self.slack[k] if k in self.slack else v for k, v in raw.items()}
        return out if per_sample else {k: v.min(0) for k, v in out.items()}

    def penalty(self, q: np.ndarray) -> float:
        """Smooth measure of how far the samples leave the workspace: sum of squared
        violations in units of 0.1 m (0 when clear)."""
        return float(sum(np.sum(np.minimum(v, 0.0) ** 2) for v in self.clearances(q, True).values()) / 0.01)

    def _raw(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Per kind, (N, segments) clearances before the home-pose slack."""
        pts = self.points(q)
        r, ws, out = self.radius, self.ws, {}
        segs = np.array(self.moving)
        if ws.floor is not None and len(segs):
            low = np.minimum(pts[:, segs, 2], pts[:, segs + 1, 2])  # (N, S)
            out["floor"] = low - r - ws.floor - ws.margin
        if ws.box is not None and len(segs):
            b = np.asarray(ws.box, float)
            ends = np.minimum(pts[:, segs], pts[:, segs + 1]), np.maximum(pts[:, segs], pts[:, segs + 1])
            inside = np.minimum(ends[0] - b[:3], b[3:] - ends[1]) - r - ws.margin  # (N, S, 3)
            if ws.floor is not None:
                inside[..., 2] = np.minimum(b[5] - ends[1][..., 2] - r - ws.margin, np.inf)  # the floor covers the bottom
            out["box"] = inside.min(axis=2)
        if ws.self_collision and getattr(self, "pairs", None):
            a = np.array([p[0] for p in self.pairs])
            b = np.array([p[1] for p in self.pairs])
            dist = seg_distance(pts[:, a], pts[:, a + 1], pts[:, b], pts[:, b + 1])  # (N, P)
            out["self"] = dist - 2 * r
        return out

    def violations(self, q: np.ndarray, t: np.ndarray) -> list[str]:
        """Sentences naming what leaves the workspace and when (empty if nothing)."""
        pts_names = self.segment_names()
        out = []
        for kind, c in self.clearances(q).items():
            for s, v in enumerate(c):
                if v < -1e-9:
                    if kind == "self":
                        a, b = self.pairs[s]
                        out.append(f"{pts_names[a]} and {pts_names[b]} come within {2 * self.radius + v:.3f} m of each "
                                   f"other (capsules of radius {self.radius:.3f} m).")
                    else:
                        seg = self.moving[s]
                        where = "below the floor" if kind == "floor" else "outside the box"
                        out.append(f"{pts_names[seg]} goes {-v:.3f} m {where} (margin {self.ws.margin:g} m included).")
        return out

    def segment_names(self) -> list[str]:
        names = [self.model.names[i] for i in range(1, self.model.njoints)]
        segs = ["the base"] + [f"the link after {n}" for n in names[:-1]] + [f"the link after {names[-1]}",
                                                                             "the tool"]
        return segs


def _axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations by angle (N,) about a unit axis (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def seg_distance(p1, q1, p2, q2) -> np.ndarray:
    """Smallest distance between segments p1-q1 and p2-q2, (..., 3) each -> (...)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("...i,...i", d1, d1)
    e = np.einsum("...i,...i", d2, d2)
    f = np.einsum("...i,...i", d2, r)
    c = np.einsum("...i,...i", d1, r)
    b = np.einsum("...i,...i", d1, d2)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-12, np.clip((b * f - c * e) / denom, 0, 1), 0.0)
        t = np.where(e > 1e-12, (b * s + f) / e, 0.0)
        s = np.where(t < 0, np.where(a > 1e-12, np.clip(-c / a, 0, 1), 0.0), s)
        s = np.where(t > 1, np.where(a > 1e-12, np.clip((b - c) / a, 0, 1), 0.0), s)
    t = np.clip(t, 0, 1)
    diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t[..., None])
    return np.linalg.norm(diff, axis=-1)


__all__ = ["Capsules", "Workspace", "seg_distance"]
