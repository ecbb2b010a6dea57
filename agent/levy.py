"""Improved Levy-flight search (after Alsammak et al. 2023), vectorised over drones.

Flight segments have heavy-tailed lengths from Mantegna's algorithm,
    step = u / |v|^(1/beta),  u ~ N(0, sigma_u^2),  v ~ N(0, 1),
scaled by levy.step_scale cells and clipped to [1, levy.max_step], in a uniformly random heading.
"Improved": with levy.coverage_bias, four candidate headings are drawn and the one that looks at
the least coverage pheromone is kept, so flights lean toward unexplored ground.  When fire is in the
sensing window the drone flies to the nearest burning cell instead; drops follow the shared rule.
Per-drone memory (heading, steps left) is indexed by drone id, so K drones or one behave the same; drones
of several worlds at once (``obs.world``) keep it per (world, drone).
"""

from __future__ import annotations

import math

import numpy as np

from core.actions import MOVE_DX, MOVE_DY, Actions
from core.config import Config
from core.counter_rng import drone_uniforms
from core.observation import RHO_QUANTUM, WINDOW, Observations

from .policy import STREAM_LEVY, drop_decision

MAX_DRONE_ID = 255
N_HEADINGS = 4
_C = WINDOW // 2


def mantegna_sigma(beta: float) -> float:
    num = math.gamma(1 + beta) * math.sin(math.pi * beta / 2)
    den = math.gamma((1 + beta) / 2) * beta * 2 ** ((beta - 1) / 2)
    return (num / den) ** (1 / beta)


def _normal(u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """Box-Muller: a standard normal from two uniforms in [0, 1)."""
    return np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2 * np.pi * u2)


def heading_move(theta: np.ndarray) -> np.ndarray:
    """The Moore move closest to heading theta (radians counter-clockwise from east)."""
    return np.rint(theta / (np.pi / 4)).astype(np.int64) % 8


class LevyPolicy:
    name = "levy"

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.sigma_u = mantegna_sigma(cfg.levy.beta)
        self.reset()

    def reset(self) -> None:
        self.heading = np.zeros(MAX_DRONE_ID + 1)
        self.steps_left = np.zeros(MAX_DRONE_ID + 1, dtype=np.int64)

    def _memory(self, obs: Observations) -> np.ndarray:
        """Each row's slot in the memory arrays (grown to hold every world seen since the reset)."""
        if obs.world is None:
            return obs.drone_id
        slots = obs.world * (MAX_DRONE_ID + 1) + obs.drone_id
        need = int(slots.max()) + 1 if slots.size else 0
        if need > self.heading.size:
            self.heading = np.concatenate([self.heading, np.zeros(need - self.heading.size)])
            self.steps_left = np.concatenate([self.steps_left, np.zeros(need - self.steps_left.size, dtype=np.int64)])
        return slots

    def _new_segments(self, obs: Observations, ids: np.ndarray, u: np.ndarray) -> None:
        lv = self.cfg.levy
        step = self.sigma_u * _normal(u[:, 0], u[:, 1]) / np.abs(_normal(u[:, 2], u[:, 3])) ** (1 / lv.beta)
        length = np.clip(np.rint(lv.step_scale * np.abs(step)), 1, lv.max_step)
        theta = 2 * np.pi * u[:, 4:4 + N_HEADINGS]
        if lv.coverage_bias:
            k = heading_move(theta)  # (M, H): look one cell ahead in each candidate heading
            cov = obs.rho_cov[np.arange(len(obs))[:, None], 2 + MOVE_DY[k], 2 + MOVE_DX[k]] * RHO_QUANTUM
            best = np.argmin(cov, axis=1)
        else:
            best = np.zeros(len(obs), dtype=np.int64)
        self.heading[ids] = theta[np.arange(len(obs)), best]
        self.steps_left[ids] = length.astype(np.int64)

    def act(self, obs: Observations, seed: int | np.ndarray) -> Actions:
        ids = self._memory(obs)
        u = drone_uniforms(seed, obs.drone_id, obs.tick, 4 + N_HEADINGS, STREAM_LEVY)
        renew = self.steps_left[ids] <= 0
        if renew.any():
            self._new_segments(obs.rows(renew), ids[renew], u[renew])
        theta = self.heading[ids].copy()
        # Reflect off the boundary: flip the heading component that would leave the grid.
        k = heading_move(theta)
        out_x = (obs.x + MOVE_DX[k] < 0) | (obs.x + MOVE_DX[k] >= obs.grid)
        out_y = (obs.y + MOVE_DY[k] < 0) | (obs.y + MOVE_DY[k] >= obs.grid)
        theta = np.where(out_x, np.pi - theta, theta)
        theta = np.where(out_y, -theta, theta)
        self.heading[ids] = theta
        move = heading_move(theta)
        # Fire in sight: head for the nearest burning cell (Chebyshev, ties by scan order).
        m = len(obs)
        burning = obs.burning.reshape(m, -1)
        seen_fire = burning.any(axis=1)
        if seen_fire.any():
            r = np.arange(WINDOW) - _C
            dy, dx = np.meshgrid(r, r, indexing="ij")
            cheb = np.maximum(np.abs(dx), np.abs(dy)).reshape(-1)
            nearest = np.argmin(np.where(burning, cheb[None], 99), axis=1)
            fx, fy = dx.reshape(-1)[nearest], dy.reshape(-1)[nearest]
            chase = seen_fire & ((fx != 0) | (fy != 0))
            ang = np.arctan2(fy, fx)
            move = np.where(chase, heading_move(ang), move)
        self.steps_left[ids] -= 1
        return Actions(move, drop_decision(obs, self.cfg.drones.suppress_radius))
