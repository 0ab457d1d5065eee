"""The plant's true state beside each ATTITUDE of a flight (``sim --truth``), kept in
blocks of float64 rows: an hour at 250 Hz as a list of tuples of Python floats would hold
about 300 MB and build ten objects per row; as blocks it is 65 MB, and no object per row.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

BLOCK = 4096  # rows per block (288 KiB)
N_COLS = 9  # time_boot_ms, then the 8 states of PlantBackend.truth()


class TruthLog:
    def __init__(self) -> None:
        self._blocks: list[np.ndarray] = []
        self._n = BLOCK  # rows in the last block (full: none yet)

    def append(self, t_ms: int, truth: np.ndarray) -> None:
        """One row: the instant's time_boot_ms and the plant's true state."""
        if self._n == BLOCK:
            self._blocks.append(np.empty((BLOCK, N_COLS)))
            self._n = 0
        row = self._blocks[-1][self._n]
        row[0] = t_ms
        row[1:] = truth
        self._n += 1

    def __len__(self) -> int:
        return (len(self._blocks) - 1) * BLOCK + self._n if self._blocks else 0

    def rows(self) -> np.ndarray:
        """Every row, in order, as one (n, N_COLS) array."""
        if not self._blocks:
            return np.empty((0, N_COLS))
        return np.concatenate([*self._blocks[:-1], self._blocks[-1][: self._n]])

    def __iter__(self) -> Iterator[list[float]]:
        for b, block in enumerate(self._blocks):
            n = self._n if b == len(self._blocks) - 1 else BLOCK
            yield from block[:n].tolist()
