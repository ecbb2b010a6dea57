"""B worlds as one state: every grid stacked to (B, N, N), every drone array to (B, D).

The step (world.step.step_worlds) and the observations (world.sensing.observe_worlds) run on this
stack, so B episodes cost one vectorised program instead of B.  Each world is still a WorldState: its
arrays are views of its slice of the stack, so the per-world code (metrics, the map link, commands,
final.npz) reads and changes it in place.  One world alone is the stack of one, made of views of its own
arrays (``Worlds.view``): the single-world step is the same code with B = 1.

All worlds of a stack share one scenario (grid, drone count); each has its own seed, terrain and tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.config import Config

from .state import WorldState

GRIDS = ("cells", "fuel_left", "rho_fire", "rho_cov", "seen")  # (B, N, N)
BODIES = ("x", "y", "payload", "battery", "cooldown", "mode", "alive", "reward")  # (B, D)


@dataclass
class Worlds:
    """The stack.  ``states[b]`` is world b (views into the stack); ``ids[b]`` its slot when the stack was
    made, which stays with it when finished worlds leave (:meth:`keep`)."""

    states: list[WorldState]
    ids: np.ndarray  # (B,) int64
    cells: np.ndarray
    fuel_left: np.ndarray
    rho_fire: np.ndarray
    rho_cov: np.ndarray
    seen: np.ndarray
    x: np.ndarray
    y: np.ndarray
    payload: np.ndarray
    battery: np.ndarray
    cooldown: np.ndarray
    mode: np.ndarray
    alive: np.ndarray
    reward: np.ndarray
    spread_prob: np.ndarray  # (B, 8 * N * N) float32: each world's world.fire.spread_table
    burn_ticks: np.ndarray  # (B, N * N) int16

    @staticmethod
    def view(state: WorldState) -> Worlds:
        """One world as a stack of one, without copying: writes to the stack are writes to ``state``."""
        arrays = {k: getattr(state, k)[None] for k in (*GRIDS, *BODIES)}
        return Worlds([state], np.zeros(1, dtype=np.int64), **arrays,
                      spread_prob=state.static.spread_prob[None], burn_ticks=state.static.burn_ticks[None])

    @staticmethod
    def stack(states: list[WorldState], ids: np.ndarray | None = None) -> Worlds:
        """Copy ``states`` into one stack and point each state's arrays at its slice of it."""
        if not states:
            raise ValueError("a stack of worlds needs at least one world")
        first = states[0]
        for s in states[1:]:
            if (s.grid, s.n_drones) != (first.grid, first.n_drones):
                raise ValueError(f"worlds of one stack share grid and drone count: {first.grid}x{first.grid} with "
                                 f"{first.n_drones} drones, not {s.grid}x{s.grid} with {s.n_drones}")
        arrays = {k: np.stack([getattr(s, k) for s in states]) for k in (*GRIDS, *BODIES)}
        for b, s in enumerate(states):
            for k, a in arrays.items():
                setattr(s, k, a[b])
        ids = np.arange(len(states), dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
        return Worlds(list(states), ids, **arrays,
                      spread_prob=np.stack([s.static.spread_prob for s in states]),
                      burn_ticks=np.stack([s.static.burn_ticks for s in states]))

    def field_boxes(self) -> np.ndarray | None:
        """(2, B, 4): each world's WorldState.field_boxes, stacked; None when a world's are unknown."""
        if any(s.field_boxes is None for s in self.states):
            return None
        return np.stack([s.field_boxes for s in self.states], axis=1)

    def keep_field_boxes(self, boxes: np.ndarray) -> None:
        """Give each world its slice of the (2, B, 4) boxes the step found."""
        for b, s in enumerate(self.states):
            s.field_boxes = boxes[:, b].copy()

    def keep(self, which: list[int]) -> Worlds:
        """The stack of the worlds at positions ``which`` (the others have finished)."""
        return Worlds.stack([self.states[b] for b in which], self.ids[which])

    @property
    def cfg(self) -> Config:
        return self.states[0].static.cfg

    @property
    def size(self) -> int:
        return len(self.states)

    @property
    def grid(self) -> int:
        return int(self.cells.shape[-1])

    @property
    def n_drones(self) -> int:
        """Drones per world."""
        return int(self.x.shape[-1])

    def ticks(self) -> np.ndarray:
        return np.array([s.tick for s in self.states], dtype=np.int64)

    def cell_offset(self) -> np.ndarray | None:
        """(B * D,) where each drone's world starts in the flattened grids; None for one world (offset 0)."""
        if self.size == 1:
            return None
        return np.repeat(np.arange(self.size, dtype=np.int64) * self.grid * self.grid, self.n_drones)

    def bytes_per_world(self) -> int:
        """Memory of one world in the stack: its grids, bodies and fire tables."""
        arrays = [getattr(self, k) for k in (*GRIDS, *BODIES, "spread_prob", "burn_ticks")]
        return int(sum(a.nbytes for a in arrays) // self.size)
