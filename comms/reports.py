"""Map reports: what one drone adds to the pheromone map in one tick.

A report is the drone's cell and the burning cells it detected.  From it follow its deposits: one
``fire_deposit`` on every detected burning cell and one ``cov_deposit`` on every cell of the coverage
square around the drone.  Reports are what the link carries (up to the world's shared map, and between
drones in gossip), so the world map and every drone's own map are built from the same thing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.windows import inner, window_index


@dataclass
class Reports:
    """The map reports of M drones made at ``tick`` (rows keep the order of ``drone``)."""

    tick: np.ndarray  # (M,) int64 tick the report was made
    drone: np.ndarray  # (M,) int64 world index of the drone that made it
    x: np.ndarray  # (M,) int64
    y: np.ndarray  # (M,) int64
    burning: np.ndarray  # (M, 7, 7) bool detected burning cells (in the grid, within the detection radius)

    def __len__(self) -> int:
        return int(self.drone.shape[0])

    def rows(self, index: np.ndarray) -> Reports:
        return Reports(self.tick[index], self.drone[index], self.x[index], self.y[index], self.burning[index])

    @staticmethod
    def concat(parts: list[Reports]) -> Reports:
        return Reports(*(np.concatenate([getattr(p, f) for p in parts])
                         for f in ("tick", "drone", "x", "y", "burning")))

    @staticmethod
    def empty() -> Reports:
        z = np.zeros(0, dtype=np.int64)
        return Reports(z, z, z, z, np.zeros((0, 7, 7), dtype=bool))


def report_deposits(reports: Reports, grid: int, cov_radius: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                             np.ndarray]:
    """(fire_cells, fire_row, cov_cells, cov_row): flat cells of the deposits and the report row of each,
    in report order (the order matters: float sums of repeated cells are added in this order)."""
    flat, valid = window_index(reports.x, reports.y, reports.burning.shape[-1] // 2, grid)
    fire_rows, _, _ = np.nonzero(reports.burning)
    fire_cells = flat[reports.burning]
    cflat, cvalid = inner(flat, cov_radius), inner(valid, cov_radius)
    cov_rows = np.nonzero(cvalid)[0]
    return fire_cells, fire_rows, cflat[cvalid], cov_rows
