"""Heading-aware collision checks (oriented boxes, separating axis test) and onset counting.

A contact that lasts many steps is ONE collision: :class:`CollisionTracker` counts onsets per
pair of vehicles and per CAV for road departures.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

_CORNER_SIGNS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])
"""(longitudinal, lateral) signs of the four corners, in order around the box."""


def box_corners(xy: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Corners (N, 4, 2) of boxes centred at ``xy`` (N, 2) with the given heading, length and width."""
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    hl = np.broadcast_to(0.5 * np.asarray(length, dtype=float), c.shape[:1])
    hw = np.broadcast_to(0.5 * np.asarray(width, dtype=float), c.shape[:1])
    lon = _CORNER_SIGNS[None, :, 0] * hl[:, None]
    lat = _CORNER_SIGNS[None, :, 1] * hw[:, None]
    out = np.empty((len(c), 4, 2))
    out[..., 0] = xy[:, 0, None] + lon * c - lat * s
    out[..., 1] = xy[:, 1, None] + lon * s + lat * c
    return out


def boxes_overlap(ca: np.ndarray, ha: np.ndarray, cb: np.ndarray, hb: np.ndarray) -> np.ndarray:
    """Separating axis test for pairs of boxes: corners (P, 4, 2) and headings (P,) -> (P,) bool.

    Boxes that only touch (zero penetration) do not overlap.
    """
    # The four candidate axes: each box's longitudinal and lateral direction.
    axes = np.empty((len(ha), 4, 2))  # (P, axis, xy)
    for k, h in ((0, ha), (2, hb)):
        c, s = np.cos(h), np.sin(h)
        axes[:, k, 0], axes[:, k, 1] = c, s
        axes[:, k + 1, 0], axes[:, k + 1, 1] = -s, c
    pa = np.einsum("pkd,pcd->pkc", axes, ca)  # (P, axis, corner)
    pb = np.einsum("pkd,pcd->pkc", axes, cb)
    separated = (pa.max(axis=2) <= pb.min(axis=2)) | (pb.max(axis=2) <= pa.min(axis=2))
    return ~separated.any(axis=1)


def candidate_pairs(n_cavs: int, n_vehicles: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j), i < j, with at least one CAV: CAV-CAV and CAV-slow (slow-slow is SUMO's business)."""
    i, j = np.triu_indices(n_vehicles, k=1)
    keep = i < n_cavs
    return i[keep], j[keep]


def pairwise_contacts(
    xy: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray, corners: np.ndarray, pairs: tuple[np.ndarray, np.ndarray]
) -> np.ndarray:
    """Boolean contact per candidate pair; a cheap circle test skips the SAT for far-apart pairs."""
    i, j = pairs
    contact = np.zeros(len(i), dtype=bool)
    if len(i) == 0:
        return contact
    radius = 0.5 * np.hypot(length, width)
    d = xy[i] - xy[j]
    near = np.flatnonzero(d[:, 0] ** 2 + d[:, 1] ** 2 < (radius[i] + radius[j]) ** 2)
    if len(near):
        ii, jj = i[near], j[near]
        contact[near] = boxes_overlap(corners[ii], heading[ii], corners[jj], heading[jj])
    return contact


@dataclass
class CollisionEvents:
    """Collision onsets of one step (indices into the snapshot's vehicle arrays)."""

    cav_cav: list[tuple[int, int]] = field(default_factory=list)
    cav_slow: list[tuple[int, int]] = field(default_factory=list)
    road_departures: list[int] = field(default_factory=list)
    in_contact: np.ndarray | None = None
    """CAVs touching another vehicle or off the road this step (onset or continuing), shape (n_cavs,)."""

    @property
    def total(self) -> int:
        return len(self.cav_cav) + len(self.cav_slow) + len(self.road_departures)

    def involved_cavs(self) -> np.ndarray:
        """CAV indices with a collision onset this step."""
        ids = {i for pair in self.cav_cav for i in pair} | {i for i, _ in self.cav_slow} | set(self.road_departures)
        return np.array(sorted(ids), dtype=int)


class CollisionTracker:
    """Counts onsets: a pair (or a CAV off the road) counts again only after it has separated."""

    def __init__(self, n_cavs: int, n_vehicles: int) -> None:
        self.n_cavs = n_cavs
        self.pairs = candidate_pairs(n_cavs, n_vehicles)
        self._prev_contact = np.zeros(len(self.pairs[0]), dtype=bool)
        self._prev_off_road = np.zeros(n_cavs, dtype=bool)

    def update(self, contact: np.ndarray, off_road: np.ndarray) -> CollisionEvents:
        onset = contact & ~self._prev_contact
        departure = off_road & ~self._prev_off_road
        self._prev_contact = contact
        self._prev_off_road = off_road
        events = CollisionEvents()
        i, j = self.pairs
        for k in np.flatnonzero(onset):
            (events.cav_cav if j[k] < self.n_cavs else events.cav_slow).append((int(i[k]), int(j[k])))
        events.road_departures = [int(k) for k in np.flatnonzero(departure)]
        in_contact = off_road.copy()
        in_contact[i[contact]] = True
        cav_j = j[contact]
        in_contact[cav_j[cav_j < self.n_cavs]] = True
        events.in_contact = in_contact
        return events

    def forget(self, cav_indices: np.ndarray) -> None:
        """Clear the contact memory of re-spawned CAVs, so that their next contact is a new onset."""
        cav_indices = np.asarray(cav_indices, dtype=int)
        if len(cav_indices) == 0:
            return
        i, j = self.pairs
        self._prev_contact[np.isin(i, cav_indices) | np.isin(j, cav_indices)] = False
        self._prev_off_road[cav_indices] = False
