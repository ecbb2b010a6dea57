"""A drone's local observation: what one drone may know in one tick.

This is exactly what crosses the wire to a drone process (protocol/ encodes it field for field),
so the in-process simulator and the distributed run feed policies identical numbers.  That is
why the pheromone patches and energy are quantised integers here already.

Windows are square and centred on the drone; cells outside the grid read as
rho = 0, seen = True, burning = False, drone = False.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PATCH = 5  # rho patch side (the paper's 5x5 window)
PATCH_RADIUS = PATCH // 2
WINDOW = 7  # sensing window side (detection radius 3)
RHO_QUANTUM = 1.0 / 1000.0  # pheromone units per integer step on the wire (uint16, cap 65.535)
ENERGY_QUANTUM = 1.0 / 10000.0  # battery fraction per integer step (uint16)


def quantise_rho(values: np.ndarray) -> np.ndarray:
    """Pheromone -> uint16 steps of RHO_QUANTUM (rounded, clipped to 0..65535): the wire's form."""
    steps = np.asarray(np.rint(np.asarray(values) / RHO_QUANTUM))
    # minimum(maximum()) is np.clip's result (NaN aside, which no field holds) at a third of its cost
    return np.minimum(np.maximum(steps, 0, out=steps), _U16_MAX, out=steps).astype(np.uint16)


_U16_MAX = float(np.iinfo(np.uint16).max)


def quantise_field(rho: np.ndarray, box: tuple[int, int, int, int] | np.ndarray | None) -> np.ndarray:
    """:func:`quantise_rho` of a whole [h, w] field whose non-zero cells all lie in ``box`` (y0, y1, x0, x1,
    inclusive: core.pheromone.Box, WorldState.field_boxes), computed inside the box only: zero steps
    outside it.  A 1000 x 1000 snapshot quantised four million cells, most of them zero.  None = the
    whole field."""
    if box is None:
        return quantise_rho(rho)
    y0, y1, x0, x1 = (int(v) for v in box)
    out = np.zeros(rho.shape, dtype=np.uint16)
    if y1 >= y0 and x1 >= x0:
        out[y0:y1 + 1, x0:x1 + 1] = quantise_rho(rho[y0:y1 + 1, x0:x1 + 1])
    return out


@dataclass
class Observations:
    """Observations of M drones (M = all drones in-process, 1 in a drone process)."""

    tick: int
    grid: int  # side N of the square grid
    drone_id: np.ndarray  # (M,) int64, MAVLink system id = world index + 1
    x: np.ndarray  # (M,) int64
    y: np.ndarray  # (M,) int64
    rho_fire: np.ndarray  # (M, 5, 5) uint16, quantised by RHO_QUANTUM, [dy, dx] with dy growing north
    rho_cov: np.ndarray  # (M, 5, 5) uint16
    seen: np.ndarray  # (M, 7, 7) bool
    burning: np.ndarray  # (M, 7, 7) bool
    drones: np.ndarray  # (M, 7, 7) bool, other drones (the centre is always False)
    payload: np.ndarray  # (M,) int64 balls left
    energy: np.ndarray  # (M,) int64 battery, quantised by ENERGY_QUANTUM
    cooldown: np.ndarray  # (M,) int64 ticks until the next drop is allowed
    mode: np.ndarray  # (M,) int64 core.actions.MODE_*
    reward: np.ndarray  # (M,) float32 reward of the previous tick
    n_new: np.ndarray  # (M, 8) int64 never-seen cells in the count window around each candidate move (Eq. 2)
    # (M,) int64: each row's world when one call observes several (world.worlds); None = one world.  Never on
    # the wire: a drone lives in one world.  Policies with memory per drone keep it per (world, drone).
    world: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def rows(self, index: np.ndarray | slice) -> Observations:
        """The observations of a subset of drones (same tick)."""
        return Observations(self.tick, self.grid, *(getattr(self, f)[index] for f in _ARRAY_FIELDS),
                            world=None if self.world is None else self.world[index])

    @staticmethod
    def concat(parts: list[Observations]) -> Observations:
        first = parts[0]
        worlds = [p.world for p in parts]
        if any(w is None for w in worlds) and not all(w is None for w in worlds):
            raise ValueError("observations of one world cannot be joined with those of several")
        return Observations(first.tick, first.grid,
                            *(np.concatenate([getattr(p, f) for p in parts]) for f in _ARRAY_FIELDS),
                            world=None if worlds[0] is None else np.concatenate(worlds))


OFF_THE_WIRE = ("world",)  # fields of Observations that no message carries (a drone lives in one world)
_ARRAY_FIELDS = ("drone_id", "x", "y", "rho_fire", "rho_cov", "seen", "burning", "drones",
                 "payload", "energy", "cooldown", "mode", "reward", "n_new")


PAPER_DIM = 2 + 2 * PATCH * PATCH + 2  # 54: position, two rho patches, payload, energy


# Where the paper's 54 inputs hold each part (after x, y): the 5x5 rho_fire patch, then the 5x5 rho_cov patch
RHO_FIRE_FEATURES = slice(2, 2 + PATCH * PATCH)
RHO_COV_FEATURES = slice(2 + PATCH * PATCH, 2 + 2 * PATCH * PATCH)
RHO_FEATURES = slice(RHO_FIRE_FEATURES.start, RHO_COV_FEATURES.stop)  # both patches


def rl_features(obs: Observations, payload_capacity: int, rho_cap: float) -> np.ndarray:
    """The paper's 54-dim state: (x, y)/N, 5x5 rho_fire/cap, 5x5 rho_cov/cap, payload/capacity, energy."""
    m, p2 = len(obs), PATCH * PATCH
    out = np.empty((m, PAPER_DIM), dtype=np.float32)
    denom = max(obs.grid - 1, 1)
    out[:, 0] = obs.x / denom
    out[:, 1] = obs.y / denom
    scale = RHO_QUANTUM / rho_cap if rho_cap > 0 else 0.0
    out[:, RHO_FIRE_FEATURES] = obs.rho_fire.reshape(m, p2) * scale
    out[:, RHO_COV_FEATURES] = obs.rho_cov.reshape(m, p2) * scale
    out[:, -2] = obs.payload / max(payload_capacity, 1)
    out[:, -1] = obs.energy * ENERGY_QUANTUM
    return out


EXTENDED_EXTRA = 8 + WINDOW * WINDOW + PATCH * PATCH  # N_new shares, burning 7x7, other drones 5x5
GUIDED_EXTRA = 8 + 8 + 8  # the heuristic's score of each move, its pick (one-hot), each move's N_new share
OBS_DIMS = {"paper": PAPER_DIM, "extended": PAPER_DIM + EXTENDED_EXTRA, "guided": PAPER_DIM + GUIDED_EXTRA}
GUIDED_SCORES = slice(PAPER_DIM, PAPER_DIM + 8)  # where the guided input holds the heuristic's scores
GUIDED_PICK = slice(PAPER_DIM + 8, PAPER_DIM + 16)  # and the one-hot of their argmax, the heuristic's move
RESIDUAL_KEY = "residual_scale"  # a policy file's (1,) tensor of policy.residual_scale; absent = the plain MLP
RESIDUAL_CHOICE_KEY = "residual_choice"  # present (= [1]): policy.residual_in = choice, the prior outside Q
OFF_GRID_GAP = 1.0  # a move off the grid reads as the row's lowest on-grid score minus this (it scores -inf)


def finite_scores(scores: np.ndarray) -> np.ndarray:
    """The heuristic's (M, 8) scores with the -inf of moves off the grid replaced by the row's lowest on-grid
    score minus OFF_GRID_GAP: ranked last, as the heuristic ranks them, on the scale of the others."""
    scores = np.asarray(scores, dtype=np.float64)
    off = ~np.isfinite(scores)
    if not off.any():
        return scores
    low = np.where(off, np.inf, scores).min(axis=1, keepdims=True)
    return np.where(off, low - OFF_GRID_GAP, scores)


def residual_prior(x: np.ndarray, scale: float | np.ndarray) -> np.ndarray:
    """policy.residual's fixed part of Q, (M, 8): ``scale`` x (each move's heuristic score - the row's best),
    read from a guided input ``x`` (M, 78).  0 on the heuristic's move, below 0 on the others: with a learned
    correction of 0 the network's argmax is the heuristic's move."""
    s = x[:, GUIDED_SCORES]
    return scale * (s - s.max(axis=1, keepdims=True))


def observation_kind(obs_dim: int) -> str:
    """The observation kind whose feature vector has ``obs_dim`` entries (a policy file's input width)."""
    for kind, dim in OBS_DIMS.items():
        if dim == obs_dim:
            return kind
    raise ValueError(f"no observation kind has {obs_dim} features; known: {OBS_DIMS}")


def features(obs: Observations, kind: str, payload_capacity: int, rho_cap: float, count_radius: int,
             scores: np.ndarray | None = None) -> np.ndarray:
    """The Q-network's input for ``observation.kind``: ``paper`` = :func:`rl_features` (54); ``extended``
    adds what the heuristic and the reward use and the paper's state lacks: each candidate's N_new as a share
    of its count window, the 7x7 burning mask and the 5x5 mask of other drones (136); ``guided`` adds the
    heuristic's guidance: ``scores``, the (M, 8) scores it acts on (agent.heuristic.heuristic_scores, through
    :func:`finite_scores`), the one-hot of their argmax (its move: near-ties would otherwise take the network
    many updates to resolve) and each move's N_new share (78)."""
    paper = rl_features(obs, payload_capacity, rho_cap)
    if kind == "paper":
        return paper
    n_new_share = obs.n_new / float((2 * count_radius + 1) ** 2)
    if kind == "guided":
        if scores is None:
            raise ValueError("observation.kind = 'guided' needs the heuristic's scores of the 8 moves")
        pick = np.zeros(scores.shape, dtype=np.float32)
        pick[np.arange(pick.shape[0]), np.argmax(scores, axis=1)] = 1.0
        return np.concatenate([paper, finite_scores(scores), pick, n_new_share], axis=1, dtype=np.float32)
    if kind != "extended":
        raise ValueError(f"observation.kind = {kind!r} is not one of {sorted(OBS_DIMS)}")
    m = len(obs)
    c, r = WINDOW // 2, PATCH // 2
    near = obs.drones[:, c - r:c + r + 1, c - r:c + r + 1].reshape(m, PATCH * PATCH)
    return np.concatenate([paper, n_new_share, obs.burning.reshape(m, -1), near], axis=1, dtype=np.float32)
