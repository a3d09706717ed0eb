"""The task a pick tree executes (what the task interface accepted)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class PickTask:
    """task: the task id; request: the client's request id; target and place: positions in
    map (m), place None = keep holding; model: an oriented cloud (points, normals N×3, map)
    supplied with the request instead of orbiting, or None."""

    task: str
    request: str
    target: np.ndarray
    place: np.ndarray | None = None
    model: tuple[np.ndarray, np.ndarray] | None = None
