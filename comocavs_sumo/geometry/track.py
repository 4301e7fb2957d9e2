"""Precomputed geometry of the ring: projection, lane arc lengths, boundaries, reference paths.

Every polyline of the ring has the same number of vertices, vertex k of each lying on one normal
to the road (see :class:`~comocavs_sumo.geometry.cpm_map.RingPolylines`). Points are projected once onto
the dashed centre line; lane arc lengths, lane headings and boundary distances follow from the
segment index and fraction, so one projection per step serves every query. The per-point math
is compiled (numba) so that the step kernels of the other modules can call it; the numpy
methods of :class:`LoopLine` remain for everything outside the step path.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit

from comocavs_sumo.base.lanes import LEFT_LANE, N_LANES, RIGHT_LANE, lane_from_offset
from comocavs_sumo.base.tables import kernel_args
from comocavs_sumo.base.units import wrap_angle
from comocavs_sumo.geometry.cpm_map import RingPolylines, read_ring

LANE_WIDTH = 0.15
"""Lab metres, every lane of the CPM Lab map."""


class GridTable(NamedTuple):
    """:class:`VertexGrid` as the compiled kernels read it."""

    origin: np.ndarray
    """Lower-left corner of the grid (m)."""
    cell: float
    shape: np.ndarray
    """Cells along x and y."""
    starts: np.ndarray
    """Cell c's candidates are ``vertices[starts[c]:starts[c + 1]]``."""
    vertices: np.ndarray


class LineTable(NamedTuple):
    """The dashed centre line as the compiled kernels read it (see :class:`LoopLine`)."""

    points: np.ndarray
    seg_vec: np.ndarray
    inv_len2: np.ndarray
    """1 / squared segment lengths."""
    grid: GridTable
    s_start: np.ndarray
    seg_len: np.ndarray
    vertex_heading: np.ndarray
    vertex_curvature: np.ndarray
    length: float


class LaneTable(NamedTuple):
    """A paper lane's arc lengths on the shared vertex indexing: what a centre-line foot point maps to."""

    s_start: np.ndarray
    seg_len: np.ndarray


class PointTable(NamedTuple):
    """A loop line's closed arc lengths and coordinates, for points at an arc length (:func:`point_at`)."""

    s_closed: np.ndarray
    x_closed: np.ndarray
    y_closed: np.ndarray
    length: float


class RoadFrameTables(NamedTuple):
    """What :func:`road_frame_into` reads: the centre line, and each paper lane's arc lengths on its vertices."""

    line: LineTable
    lanes: tuple[LaneTable, ...]


class TrackTables(NamedTuple):
    """Everything of the ring the compiled kernels read: the road frame, and each paper lane's centre-line points."""

    frame: RoadFrameTables
    lane_points: tuple[PointTable, ...]


GRID_CELL = 0.1
"""Cell size (m) of the nearest-vertex lookup grid."""
GRID_MARGIN = 1.0
"""The grid covers the dashed line's bounding box plus this margin (m); points outside it are searched exhaustively."""


class VertexGrid:
    """Exact nearest-vertex candidates per grid cell, so that a projection checks a few vertices instead of all.

    A vertex is a candidate of a cell when its smallest distance to the cell is at most the
    largest distance from the cell to the vertex nearest in that sense; so the nearest vertex of
    any point in the cell is always among the candidates, which are kept in index order (the same
    tie-breaking as an exhaustive search).
    """

    def __init__(self, points: np.ndarray, cell: float = GRID_CELL, margin: float = GRID_MARGIN) -> None:
        lo = points.min(axis=0) - margin
        shape = np.ceil((points.max(axis=0) + margin - lo) / cell).astype(int)
        ix, iy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
        cell_lo = lo + cell * np.stack([ix.ravel(), iy.ravel()], axis=1)  # (C, 2)
        rel_lo = points[None, :, :] - cell_lo[:, None, :]  # (C, V, 2)
        rel_hi = rel_lo - cell
        nearest_d = np.hypot(*np.maximum(np.maximum(-rel_lo, rel_hi), 0.0).transpose(2, 0, 1))  # (C, V)
        farthest_d = np.hypot(*np.maximum(np.abs(rel_lo), np.abs(rel_hi)).transpose(2, 0, 1))
        candidate = nearest_d <= farthest_d.min(axis=1, keepdims=True)
        self.origin = lo
        self.cell = float(cell)
        self.shape = shape
        self.starts = np.concatenate([[0], np.cumsum(candidate.sum(axis=1))]).astype(np.int32)
        # int32: a smaller table stays in cache
        self.vertices = (np.flatnonzero(candidate.ravel()) % len(points)).astype(np.int32)

    def table(self) -> GridTable:
        return GridTable(self.origin, self.cell, self.shape, self.starts, self.vertices)


@njit(cache=True, inline="always")  # once per projected point
def _nearest_vertex(px: float, py: float, a: np.ndarray, grid: GridTable) -> int:
    """Index of the vertex of ``a`` nearest to (px, py), among the grid cell's candidates."""
    cx = math.floor((px - grid.origin[0]) / grid.cell)  # an int64 in numba, as in Python
    cy = math.floor((py - grid.origin[1]) / grid.cell)
    if 0 <= cx < grid.shape[0] and 0 <= cy < grid.shape[1]:
        c = cx * grid.shape[1] + cy
        candidates = grid.vertices[grid.starts[c] : grid.starts[c + 1]]
    else:
        candidates = np.arange(a.shape[0]).astype(np.int32)
    nearest, best = 0, np.inf
    for m in candidates:
        dx, dy = px - a[m, 0], py - a[m, 1]
        d2 = dx * dx + dy * dy
        if d2 < best:
            nearest, best = m, d2
    return nearest


@njit(cache=True, inline="always")  # once per projected point
def project_point(px: float, py: float, line: LineTable, grid: GridTable) -> tuple[int, float, float]:
    """(segment, fraction, signed offset) of the point (px, py) on the closed polyline ``line`` (compiled code only; see
    :func:`project_onto_loop`)."""
    a, v, inv_len2 = line.points, line.seg_vec, line.inv_len2
    n = a.shape[0]
    nearest = _nearest_vertex(px, py, a, grid)
    best = np.inf
    segment, fraction, offset = 0, 0.0, 0.0
    for step in (-1, 0):
        k = (nearest + step) % n
        qx, qy = px - a[k, 0], py - a[k, 1]
        t = min(max((qx * v[k, 0] + qy * v[k, 1]) * inv_len2[k], 0.0), 1.0)
        ex, ey = qx - t * v[k, 0], qy - t * v[k, 1]
        e2 = ex * ex + ey * ey
        if e2 < best:
            best = e2
            segment, fraction = k, t
            offset = math.copysign(math.hypot(ex, ey), v[k, 0] * ey - v[k, 1] * ex)
    return segment, fraction, offset


@njit(cache=True)
def _project(
    p: np.ndarray, line: LineTable, grid: GridTable, segment: np.ndarray, fraction: np.ndarray, offset: np.ndarray
) -> None:
    """:func:`project_onto_loop` on the named tables."""
    for i in range(p.shape[0]):
        segment[i], fraction[i], offset[i] = project_point(p[i, 0], p[i, 1], line, grid)


@njit(cache=True)
def project_onto_loop(
    p: np.ndarray, line: tuple, segment: np.ndarray, fraction: np.ndarray, offset: np.ndarray
) -> None:
    """Compiled projection of points ``p`` (P, 2) onto the closed polyline ``line`` (the fields of :class:`LineTable`).

    Nearest vertex first (by ``line.grid``, see :class:`VertexGrid`), then the exact foot point on its two
    adjacent segments (the one before it, then the one starting at it; the first wins a tie). On
    this densely sampled, smooth ring the nearest segment always touches the nearest vertex.
    Writes segment index, fraction along it and signed offset (+ left) per point.
    """
    line = LineTable(*line)
    _project(p, line, GridTable(*line.grid), segment, fraction, offset)


@njit(cache=True)
def road_frame_into(
    p: np.ndarray,
    frame: tuple,
    s: np.ndarray,
    s_on_lane: np.ndarray,
    heading: np.ndarray,
    curvature: np.ndarray,
    segment: np.ndarray,
    fraction: np.ndarray,
    offset: np.ndarray,
) -> None:
    """Compiled projection of ``p`` (P, 2) plus the road quantities at each foot point, written into the output arrays.

    ``frame`` is :meth:`RingTrack.frame_tables` (the fields of :class:`RoadFrameTables`). Per point:
    centre-line arc length ``s`` (wrapped), arc length along each paper lane ``s_on_lane`` (P, 2),
    road heading and curvature interpolated between vertices, and the projection itself.
    """
    tables = RoadFrameTables(*frame)
    line = LineTable(*tables.line)
    _project(p, line, GridTable(*line.grid), segment, fraction, offset)
    left, right = LaneTable(*tables.lanes[LEFT_LANE]), LaneTable(*tables.lanes[RIGHT_LANE])
    n = line.points.shape[0]
    vertex_heading, vertex_curvature = line.vertex_heading, line.vertex_curvature
    for i in range(p.shape[0]):
        k, f = segment[i], fraction[i]
        nxt = (k + 1) % n
        s[i] = (line.s_start[k] + f * line.seg_len[k]) % line.length
        s_on_lane[i, LEFT_LANE] = left.s_start[k] + f * left.seg_len[k]
        s_on_lane[i, RIGHT_LANE] = right.s_start[k] + f * right.seg_len[k]
        heading[i] = wrap_angle(vertex_heading[k] + f * wrap_angle(vertex_heading[nxt] - vertex_heading[k]))
        curvature[i] = vertex_curvature[k] + f * (vertex_curvature[nxt] - vertex_curvature[k])


@njit(cache=True)
def lane_point_tables(lane_points: tuple) -> tuple[PointTable, PointTable]:
    """The paper lanes' :class:`PointTable` s, named, from their plain form (:attr:`RingTrack.lane_point_tables`)."""
    return PointTable(*lane_points[LEFT_LANE]), PointTable(*lane_points[RIGHT_LANE])


@njit(cache=True, inline="always")  # called in the kernels' inner loops: inlined, a call costs more than its work
def point_at(s: float, line: PointTable) -> tuple[float, float]:
    """Point at arc length ``s`` (wrapped) of a loop line given as :meth:`LoopLine.point_table`.

    The kernel form of :meth:`LoopLine.at`, with ``np.interp``'s arithmetic (same values).
    """
    s_closed, x_closed, y_closed = line.s_closed, line.x_closed, line.y_closed
    s = s % line.length
    if s >= s_closed[-1]:
        return x_closed[-1], y_closed[-1]
    j = np.searchsorted(s_closed, s, side="right") - 1
    if s_closed[j] == s:
        return x_closed[j], y_closed[j]
    ds = s - s_closed[j]
    span = s_closed[j + 1] - s_closed[j]
    x = (x_closed[j + 1] - x_closed[j]) / span * ds + x_closed[j]
    y = (y_closed[j + 1] - y_closed[j]) / span * ds + y_closed[j]
    return x, y


@njit(cache=True)
def lane_pose_into(lane: np.ndarray, lane_s: np.ndarray, track: tuple, xy: np.ndarray, heading: np.ndarray) -> None:
    """Compiled :meth:`RingTrack.lane_pose`: points on each paper lane's centre line and the road heading there."""
    tables = TrackTables(*track)
    lines = lane_point_tables(tables.lane_points)
    n = len(lane_s)
    for i in range(n):
        xy[i, 0], xy[i, 1] = point_at(lane_s[i], lines[lane[i]])
    s, s_on_lane, curvature = np.empty(n), np.empty((n, len(lines))), np.empty(n)
    segment, fraction, offset = np.empty(n, dtype=np.int64), np.empty(n), np.empty(n)
    road_frame_into(xy, tables.frame, s, s_on_lane, heading, curvature, segment, fraction, offset)


class LoopLine:
    """A closed polyline with precomputed segments, arc lengths, headings and curvature."""

    def __init__(self, points: np.ndarray) -> None:
        self.points = np.ascontiguousarray(points, dtype=float)
        nxt = np.roll(self.points, -1, axis=0)
        prv = np.roll(self.points, 1, axis=0)
        self.seg_vec = nxt - self.points
        self.seg_len = np.hypot(self.seg_vec[:, 0], self.seg_vec[:, 1])
        self.s_start = np.concatenate([[0.0], np.cumsum(self.seg_len)[:-1]])
        self.length = float(self.seg_len.sum())
        self.seg_heading = np.arctan2(self.seg_vec[:, 1], self.seg_vec[:, 0])
        tangent = nxt - prv
        self.vertex_heading = np.arctan2(tangent[:, 1], tangent[:, 0])
        # Signed Menger curvature (+ = turning left) from each vertex and its neighbours.
        a, b = self.points - prv, nxt - self.points
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        self.vertex_curvature = 2.0 * cross / (np.hypot(*a.T) * np.hypot(*b.T) * np.hypot(*(nxt - prv).T))
        # Closed copies for np.interp over one full loop.
        self._s_closed = np.append(self.s_start, self.length)
        self._x_closed = np.append(self.points[:, 0], self.points[0, 0])
        self._y_closed = np.append(self.points[:, 1], self.points[0, 1])
        self._kappa_closed = np.append(self.vertex_curvature, self.vertex_curvature[0])
        unwrapped = np.unwrap(self.vertex_heading)
        self._heading_closed = np.append(
            unwrapped,
            unwrapped[0] + (np.unwrap(np.append(self.vertex_heading, self.vertex_heading[0]))[-1] - unwrapped[0]),
        )

    def point_table(self) -> PointTable:
        """What :func:`point_at` reads: closed arc lengths, x, y, and the loop length."""
        return PointTable(self._s_closed, self._x_closed, self._y_closed, self.length)

    def at(self, s: np.ndarray) -> np.ndarray:
        """Points at arc lengths ``s`` (any shape, wrapped onto the loop) -> shape + (2,)."""
        s = np.mod(s, self.length)
        out = np.empty((*np.shape(s), 2))
        out[..., 0] = np.interp(s, self._s_closed, self._x_closed)
        out[..., 1] = np.interp(s, self._s_closed, self._y_closed)
        return out

    def curvature_at_s(self, s: np.ndarray) -> np.ndarray:
        """Signed curvature (1/m) at arc lengths ``s`` (wrapped onto the loop)."""
        return np.interp(np.mod(s, self.length), self._s_closed, self._kappa_closed)

    def heading_at_s(self, s: np.ndarray) -> np.ndarray:
        """Tangent heading (rad) at arc lengths ``s`` (wrapped onto the loop)."""
        return wrap_angle(np.interp(np.mod(s, self.length), self._s_closed, self._heading_closed))

    def s_at(self, segment: np.ndarray, fraction: np.ndarray) -> np.ndarray:
        """Arc length of the point at ``fraction`` of ``segment`` (same vertex indexing on every ring line)."""
        return self.s_start[segment] + fraction * self.seg_len[segment]

    def heading_at(self, segment: np.ndarray, fraction: np.ndarray) -> np.ndarray:
        """Tangent heading interpolated between vertex tangents, continuous along the loop."""
        h0 = self.vertex_heading[segment]
        h1 = self.vertex_heading[(segment + 1) % len(self.points)]
        return wrap_angle(h0 + fraction * wrap_angle(h1 - h0))

    def curvature_at(self, segment: np.ndarray, fraction: np.ndarray) -> np.ndarray:
        k0 = self.vertex_curvature[segment]
        k1 = self.vertex_curvature[(segment + 1) % len(self.points)]
        return k0 + fraction * (k1 - k0)


class Projection:
    """Points projected onto the ring's dashed centre line (all arrays of the input's leading shape).

    ``s``, ``offset``, ``segment`` and ``fraction`` are computed at once; ``heading`` and
    ``curvature`` only when asked for, since the step path rarely needs them.
    """

    __slots__ = ("_curvature", "_heading", "_line", "fraction", "offset", "s", "segment")

    def __init__(self, line: LoopLine, segment: np.ndarray, fraction: np.ndarray, offset: np.ndarray) -> None:
        self._line = line
        self.segment = segment
        self.fraction = fraction
        self.offset = offset
        """Signed lateral offset from the dashed line, + to the left (towards lane 0)."""
        self.s = np.mod(line.s_at(segment, fraction), line.length)
        """Arc length along the dashed centre line, in [0, centre length)."""
        self._heading = None
        self._curvature = None

    @property
    def heading(self) -> np.ndarray:
        """Road heading at the projection (rad)."""
        if self._heading is None:
            self._heading = self._line.heading_at(self.segment, self.fraction)
        return self._heading

    @property
    def curvature(self) -> np.ndarray:
        """Signed road curvature at the projection (1/m, + = left turn)."""
        if self._curvature is None:
            self._curvature = self._line.curvature_at(self.segment, self.fraction)
        return self._curvature

    @property
    def lane(self) -> np.ndarray:
        """Paper lane whose half of the road the point lies in (ignoring the road edges)."""
        return lane_from_offset(self.offset)


class RingTrack:
    """The two-lane ring: lane centre lines, solid boundaries and the dashed centre, in lab metres."""

    def __init__(self, ring: RingPolylines) -> None:
        self.ring = ring
        self.centre = LoopLine(ring.dashed_line)
        self.lane_lines = (LoopLine(ring.left_centre), LoopLine(ring.right_centre))
        self.outer_boundary = LoopLine(ring.outer_boundary)
        self.inner_boundary = LoopLine(ring.inner_boundary)
        self.lane_width = LANE_WIDTH
        self.half_width = LANE_WIDTH * N_LANES / 2.0
        """Distance from the dashed line to each solid boundary."""
        self.lane_centre_offset = np.array([+LANE_WIDTH / 2.0, -LANE_WIDTH / 2.0])
        """Lateral offset of each paper lane's centre line from the dashed line."""
        self.lane_lengths = np.array([line.length for line in self.lane_lines])
        c = self.centre
        line = LineTable(
            points=c.points,
            seg_vec=np.ascontiguousarray(c.seg_vec),
            inv_len2=1.0 / (c.seg_len**2),
            grid=VertexGrid(c.points).table(),
            s_start=c.s_start,
            seg_len=c.seg_len,
            vertex_heading=c.vertex_heading,
            vertex_curvature=c.vertex_curvature,
            length=c.length,
        )
        lanes = tuple(LaneTable(lane.s_start, lane.seg_len) for lane in self.lane_lines)
        self.tables = TrackTables(
            frame=RoadFrameTables(line=line, lanes=lanes),
            lane_points=tuple(lane.point_table() for lane in self.lane_lines),
        )
        """The precomputed arrays the compiled kernels read (:func:`road_frame_into`, :func:`lane_pose_into`, ...)."""
        self._kernel_tables = kernel_args(self.tables)
        plain = TrackTables(*self._kernel_tables)  # the same plain tuples, reached by name
        self._frame_args = plain.frame
        self._line_args = RoadFrameTables(*plain.frame).line
        self.lane_point_tables = plain.lane_points
        """Each paper lane's centre line as compiled kernels take it (see :func:`lane_point_tables`)."""

    def line_tables(self) -> tuple:
        """The dashed centre line as compiled kernels take it (the fields of :class:`LineTable`, for
        :func:`project_point`)."""
        return self._line_args

    def frame_tables(self) -> tuple:
        """:attr:`tables`' road frame as :func:`road_frame_into` takes it (the snapshot kernel needs no more)."""
        return self._frame_args

    @property
    def length(self) -> float:
        """Length of the dashed centre line: the ring's common arc-length coordinate."""
        return self.centre.length

    def project(self, xy: np.ndarray) -> Projection:
        """Project points of shape (..., 2) onto the dashed centre line, all at once."""
        xy = np.asarray(xy, dtype=float)
        lead = xy.shape[:-1]
        p = np.ascontiguousarray(xy.reshape(-1, 2))
        segment, fraction, offset = np.empty(len(p), dtype=np.int64), np.empty(len(p)), np.empty(len(p))
        project_onto_loop(p, self._line_args, segment, fraction, offset)
        return Projection(self.centre, segment.reshape(lead), fraction.reshape(lead), offset.reshape(lead))

    def boundary_distances(self, proj: Projection) -> tuple[np.ndarray, np.ndarray]:
        """Distances to the left (outer) and right (inner) solid boundaries; negative once beyond one."""
        return self.half_width - proj.offset, self.half_width + proj.offset

    def lane_s(self, lane: np.ndarray | int, proj: Projection) -> np.ndarray:
        """Arc length along paper lane ``lane``'s own centre line at the projected points."""
        lane = np.broadcast_to(np.asarray(lane), proj.segment.shape)
        left = self.lane_lines[LEFT_LANE].s_at(proj.segment, proj.fraction)
        right = self.lane_lines[RIGHT_LANE].s_at(proj.segment, proj.fraction)
        return np.where(lane == LEFT_LANE, left, right)

    def lane_points_ahead(self, lane: np.ndarray | int, lane_s: np.ndarray, distances: np.ndarray) -> np.ndarray:
        """Points on paper lane ``lane``'s centre line at ``distances`` (K,) ahead of ``lane_s`` (N,) -> (N, K, 2)."""
        lane_s = np.atleast_1d(np.asarray(lane_s, dtype=float))
        lane = np.broadcast_to(np.asarray(lane), lane_s.shape)
        s = lane_s[:, None] + np.asarray(distances, dtype=float)[None, :]
        left = lane == LEFT_LANE
        if left.all():
            return self.lane_lines[LEFT_LANE].at(s)
        if not left.any():
            return self.lane_lines[RIGHT_LANE].at(s)
        out = np.empty((*s.shape, 2))
        out[left] = self.lane_lines[LEFT_LANE].at(s[left])
        out[~left] = self.lane_lines[RIGHT_LANE].at(s[~left])
        return out

    def lane_pose(self, lane: np.ndarray | int, lane_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre-line point (N, 2) and road heading (N,) of paper lane ``lane`` at arc length ``lane_s``
        (compiled: :func:`lane_pose_into`)."""
        lane_s = np.ascontiguousarray(np.atleast_1d(np.asarray(lane_s, dtype=float)))
        lane = np.ascontiguousarray(np.broadcast_to(np.asarray(lane, dtype=np.int64), lane_s.shape))
        xy, heading = np.empty((len(lane_s), 2)), np.empty(len(lane_s))
        lane_pose_into(lane, lane_s, self._kernel_tables, xy, heading)
        return xy, heading

    def centre_s_from_lane_s(self, lane: int, lane_s: np.ndarray) -> np.ndarray:
        """Dashed-line arc length at the normal through arc length ``lane_s`` of paper lane ``lane``."""
        line = self.lane_lines[lane]
        s_closed = np.append(self.centre.s_start, self.centre.length)
        return np.mod(np.interp(np.mod(lane_s, line.length), line._s_closed, s_closed), self.centre.length)

    def forward_gap(self, s_from: np.ndarray, s_to: np.ndarray, loop_length: float) -> np.ndarray:
        """Distance driven from ``s_from`` forward to ``s_to`` along a loop, in [0, loop_length)."""
        return np.mod(np.asarray(s_to) - np.asarray(s_from), loop_length)


@lru_cache(maxsize=4)
def load_track(map_path: Path) -> RingTrack:
    """Read the map and build its track once per process (geometry is immutable)."""
    return RingTrack(read_ring(Path(map_path)))
