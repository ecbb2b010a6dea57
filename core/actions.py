"""What a drone can do in one tick: one of 8 Moore moves or stay, and whether to drop a ball.

Move k in 0..7 points at 45*k degrees counter-clockwise from east (x grows east, y grows north);
move 8 (STAY) keeps the cell.  The RL policy chooses among the 8 moves only, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# moves 0..8: E, NE, N, NW, W, SW, S, SE, stay (x grows east, y grows north)
MOVE_DX = np.array([1, 1, 0, -1, -1, -1, 0, 1, 0], dtype=np.int64)
MOVE_DY = np.array([0, 1, 1, 1, 0, -1, -1, -1, 0], dtype=np.int64)
N_MOVES = 8
STAY = 8

# Flight modes a drone reports (the world decides them from battery, payload and drops; a ground station's
# command may set return, search or hold: world/commands.py).
MODE_SEARCH = 0
MODE_SUPPRESS = 1
MODE_RETURN = 2
MODE_LOST = 3
MODE_HOLD = 4  # hovering on its cell, dropping nothing, until commanded on (or its battery sends it home)
MODE_NAMES = ("search", "suppress", "return", "lost", "hold")


def policy_moves(mode: np.ndarray) -> np.ndarray:
    """Where a drone's move is its policy's: not while it returns to base or holds its cell, when the world flies
    it home or keeps it (world.step) whatever the policy said."""
    return (mode != MODE_RETURN) & (mode != MODE_HOLD)


@dataclass
class Actions:
    """The actions of all drones for one tick, indexed like the world's drone arrays."""

    move: np.ndarray  # (N,) int64 in 0..8
    drop: np.ndarray  # (N,) bool

    @staticmethod
    def stay(n: int) -> Actions:
        return Actions(np.full(n, STAY, dtype=np.int64), np.zeros(n, dtype=bool))
