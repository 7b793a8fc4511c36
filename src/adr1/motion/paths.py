"""Arc-length parametrised polylines: lane centrelines and routes (the procedural world's, a scene's).

Coordinates are metres in the caller's frame (world or anchor); ``s`` is the distance along
the path from its first point, ``d`` the signed lateral offset (positive to the left of the
direction of travel).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


class Path:
    """A polyline resampled to roughly uniform spacing, with vectorised look-ups."""

    def __init__(self, points: np.ndarray, spacing: float = 1.0) -> None:
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"a path needs float[N>=2, 2] points, got {pts.shape}")
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-9])
        pts = pts[keep]
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        n = max(int(np.ceil(s[-1] / spacing)), 1) + 1
        s_new = np.linspace(0.0, s[-1], n)
        self.points = np.stack([np.interp(s_new, s, pts[:, 0]), np.interp(s_new, s, pts[:, 1])], axis=1)
        self.s = s_new
        d = np.gradient(self.points, self.s, axis=0)
        self.headings = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        self._tree = cKDTree(self.points)

    @property
    def length(self) -> float:
        """Total length in metres."""
        return float(self.s[-1])

    def point_at(self, s: np.ndarray | float, d: np.ndarray | float = 0.0) -> np.ndarray:
        """World point(s) float[..., 2] at arc length ``s`` and lateral offset ``d`` (clamped to the path)."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        x = np.interp(s, self.s, self.points[:, 0])
        y = np.interp(s, self.s, self.points[:, 1])
        h = np.interp(s, self.s, self.headings)
        d = np.asarray(d, dtype=np.float64)
        return np.stack([x - np.sin(h) * d, y + np.cos(h) * d], axis=-1)

    def heading_at(self, s: np.ndarray | float) -> np.ndarray:
        """Tangent heading(s) in radians at arc length ``s``."""
        return np.interp(np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length), self.s, self.headings)

    def curvature_at(self, s: np.ndarray | float, window: float = 4.0) -> np.ndarray:
        """Absolute curvature (1/m) at ``s``, from the heading change over ``window`` metres."""
        s = np.asarray(s, dtype=np.float64)
        return np.abs(self.heading_at(s + 0.5 * window) - self.heading_at(s - 0.5 * window)) / window

    def project(self, xy: np.ndarray, s_lo: float = 0.0, s_hi: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(s, d)`` of points float[M, 2] on the nearest part of the path.

        Points whose foot lies outside ``[s_lo, s_hi]`` get ``s = -inf`` so that callers
        looking for something ahead ignore them.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        s_hi = self.length if s_hi is None else s_hi
        _, idx = self._tree.query(xy)
        seg = np.stack([np.clip(idx - 1, 0, len(self.s) - 2), np.clip(idx, 0, len(self.s) - 2)], axis=1)
        a, b = self.points[seg], self.points[seg + 1]
        ab = b - a
        seg_len2 = np.maximum((ab**2).sum(axis=2), 1e-12)
        ap = xy[:, None, :] - a
        u = np.clip((ap * ab).sum(axis=2) / seg_len2, 0.0, 1.0)
        dist2 = ((ap - u[..., None] * ab) ** 2).sum(axis=2)
        k = np.argmin(dist2, axis=1)
        rows = np.arange(xy.shape[0])
        sel = seg[rows, k]
        s = self.s[sel] + u[rows, k] * np.sqrt(seg_len2[rows, k])
        cross = ab[rows, k, 0] * ap[rows, k, 1] - ab[rows, k, 1] * ap[rows, k, 0]
        d = np.sign(cross) * np.sqrt(dist2[rows, k])
        s = np.where((s >= s_lo) & (s <= s_hi), s, -np.inf)
        return s, d

    def polyline(self, s_lo: float = 0.0, s_hi: float | None = None, d: float = 0.0) -> np.ndarray:
        """The path's points in ``[s_lo, s_hi]`` offset by ``d``, float[N, 2]."""
        s_hi = self.length if s_hi is None else s_hi
        inner = self.s[(self.s > s_lo) & (self.s < s_hi)]
        return self.point_at(np.concatenate([[s_lo], inner, [s_hi]]), d)


def concatenate(paths: list[np.ndarray], spacing: float = 1.0) -> Path:
    """One path through the given polylines in order (consecutive duplicates dropped)."""
    return Path(np.concatenate(paths, axis=0), spacing=spacing)


def bezier_connector(p0: np.ndarray, h0: float, p1: np.ndarray, h1: float, n: int = 32) -> np.ndarray:
    """A smooth curve float[n, 2] leaving ``p0`` along heading ``h0`` and arriving at ``p1`` along ``h1``.

    When the two tangent lines meet ahead of ``p0`` and behind ``p1`` (a turn), the curve is
    the quadratic Bezier through their intersection, written as a cubic: its curvature is
    spread over the whole turn instead of peaking where equal-length arms would put it.
    Otherwise (nearly parallel tangents, a lane shift) a cubic with arms of 0.4 x the chord.
    """
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    t0 = np.array([np.cos(h0), np.sin(h0)])
    t1 = np.array([np.cos(h1), np.sin(h1)])
    det = t0[0] * (-t1[1]) - t0[1] * (-t1[0])
    chord = float(np.linalg.norm(p1 - p0))
    if abs(det) > 1e-3:
        a, b = np.linalg.solve(np.stack([t0, -t1], axis=1), p1 - p0)
        if a > 0 and b > 0:
            corner = p0 + a * t0
            c0, c1 = p0 + 2.0 / 3.0 * (corner - p0), p1 + 2.0 / 3.0 * (corner - p1)
        else:
            c0, c1 = p0 + 0.4 * chord * t0, p1 - 0.4 * chord * t1
    else:
        c0, c1 = p0 + 0.4 * chord * t0, p1 - 0.4 * chord * t1
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c0 + 3 * (1 - t) * t**2 * c1 + t**3 * p1
