"""Agent boxes as flat columns, one row per (frame, agent): :class:`AgentTable`.

Boxes are in one frame of reference, the caller's (a clip's anchor frame: x forward, y left,
z up, metres; yaw radians counter-clockwise from +x; velocity m/s in that frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AgentRow = tuple[int, int, int, np.ndarray, np.ndarray, float, np.ndarray]
"""One agent-table row: frame, id, class id, centre xyz, size lwh, yaw, velocity xy."""


@dataclass
class AgentTable:
    """Agent states as flat columns, one row per (frame, agent).

    ``frame`` int32[N] (clip frame index, or 10 Hz step for scenario futures), ``id``
    int32[N] (stable across a clip; matches ``Clip.instances``), ``cls`` uint8[N] (class
    id), ``center`` float32[N, 3] (box centre, m), ``size`` float32[N, 3] (length, width,
    height, m), ``yaw`` float32[N] (rad), ``velocity`` float32[N, 2] (m/s, anchor frame).
    """

    frame: np.ndarray
    id: np.ndarray
    cls: np.ndarray
    center: np.ndarray
    size: np.ndarray
    yaw: np.ndarray
    velocity: np.ndarray

    FIELDS = ("frame", "id", "cls", "center", "size", "yaw", "velocity")

    @classmethod
    def empty(cls) -> AgentTable:
        """A table with no rows."""
        return cls(
            frame=np.zeros(0, np.int32),
            id=np.zeros(0, np.int32),
            cls=np.zeros(0, np.uint8),
            center=np.zeros((0, 3), np.float32),
            size=np.zeros((0, 3), np.float32),
            yaw=np.zeros(0, np.float32),
            velocity=np.zeros((0, 2), np.float32),
        )

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def select(self, rows: np.ndarray) -> AgentTable:
        """The rows picked by a boolean mask or index array."""
        return AgentTable(**{f: getattr(self, f)[rows] for f in self.FIELDS})

    def at_frame(self, frame: int) -> AgentTable:
        """Rows of one frame."""
        return self.select(self.frame == frame)

    @staticmethod
    def from_rows(rows: list[AgentRow]) -> AgentTable:
        """A table of ``rows`` (frame, id, class id, centre xyz, size lwh, yaw, velocity xy), sorted by frame then id."""
        if not rows:
            return AgentTable.empty()
        rows = sorted(rows, key=lambda r: (r[0], r[1]))
        return AgentTable(
            frame=np.array([r[0] for r in rows], np.int32),
            id=np.array([r[1] for r in rows], np.int32),
            cls=np.array([r[2] for r in rows], np.uint8),
            center=np.array([r[3] for r in rows], np.float32).reshape(-1, 3),
            size=np.array([r[4] for r in rows], np.float32).reshape(-1, 3),
            yaw=np.array([r[5] for r in rows], np.float32),
            velocity=np.array([r[6] for r in rows], np.float32).reshape(-1, 2),
        )
