"""Heading-aware collision checks (oriented boxes, separating axis test) and onset counting.

A contact that lasts many steps is ONE collision: :class:`CollisionTracker` counts onsets per
pair of vehicles and per CAV for road departures. The box geometry and the tests are compiled
(numba) kernels, called from the snapshot kernel of :mod:`comocavs_sumo.sim.cosim` every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

CORNER_SIGNS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])
"""(longitudinal, lateral) signs of the four corners, in order around the box."""


@njit(cache=True)
def corners_into(out: np.ndarray, xy: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray) -> None:
    """Corners (N, 4, 2) into ``out`` of boxes centred at ``xy`` with the given headings, lengths and widths."""
    for i in range(len(heading)):
        c, s = math.cos(heading[i]), math.sin(heading[i])
        hl, hw = 0.5 * length[i], 0.5 * width[i]
        for k in range(4):
            lon, lat = CORNER_SIGNS[k, 0] * hl, CORNER_SIGNS[k, 1] * hw
            out[i, k, 0] = xy[i, 0] + lon * c - lat * s
            out[i, k, 1] = xy[i, 1] + lon * s + lat * c


def box_corners(xy: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Corners (N, 4, 2) of boxes centred at ``xy`` (N, 2) with the given heading, length and width."""
    heading = np.ascontiguousarray(heading, dtype=float)
    n = len(heading)
    length, width = (np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), (n,))) for a in (length, width))
    out = np.empty((n, 4, 2))
    corners_into(out, np.ascontiguousarray(xy, dtype=float), heading, length, width)
    return out


@njit(cache=True)
def _separated_along(ax: float, ay: float, ca: np.ndarray, cb: np.ndarray) -> bool:
    """Whether the corners ``ca`` and ``cb`` (4, 2) project onto disjoint intervals of axis (ax, ay); touching
    counts as disjoint."""
    min_a, max_a, min_b, max_b = np.inf, -np.inf, np.inf, -np.inf
    for k in range(4):
        pa = ax * ca[k, 0] + ay * ca[k, 1]
        pb = ax * cb[k, 0] + ay * cb[k, 1]
        min_a, max_a = min(min_a, pa), max(max_a, pa)
        min_b, max_b = min(min_b, pb), max(max_b, pb)
    return max_a <= min_b or max_b <= min_a


@njit(cache=True)
def box_pair_overlaps(ca: np.ndarray, ha: float, cb: np.ndarray, hb: float) -> bool:
    """Separating axis test of two boxes (corners (4, 2), headings): the candidate axes are each box's two
    directions."""
    for h in (ha, hb):
        c, s = math.cos(h), math.sin(h)
        if _separated_along(c, s, ca, cb) or _separated_along(-s, c, ca, cb):
            return False
    return True


def boxes_overlap(ca: np.ndarray, ha: np.ndarray, cb: np.ndarray, hb: np.ndarray) -> np.ndarray:
    """Separating axis test for pairs of boxes: corners (P, 4, 2) and headings (P,) -> (P,) bool.

    Boxes that only touch (zero penetration) do not overlap.
    """
    return np.array([box_pair_overlaps(ca[p], float(ha[p]), cb[p], float(hb[p])) for p in range(len(ha))], dtype=bool)


def candidate_pairs(n_cavs: int, n_vehicles: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j), i < j, with at least one CAV: CAV-CAV and CAV-slow (slow-slow is SUMO's business)."""
    i, j = np.triu_indices(n_vehicles, k=1)
    keep = i < n_cavs
    return i[keep], j[keep]


@njit(cache=True)
def contacts_into(
    contact: np.ndarray,
    xy: np.ndarray,
    heading: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    corners: np.ndarray,
    i: np.ndarray,
    j: np.ndarray,
) -> None:
    """Contact per candidate pair (i[p], j[p]) into ``contact``; a cheap circle test skips the SAT for far-apart pairs.

    Boxes that only touch (zero penetration) do not overlap.
    """
    for p in range(len(i)):
        a, b = i[p], j[p]
        dx, dy = xy[a, 0] - xy[b, 0], xy[a, 1] - xy[b, 1]
        reach = 0.5 * math.hypot(length[a], width[a]) + 0.5 * math.hypot(length[b], width[b])
        contact[p] = dx * dx + dy * dy < reach * reach and box_pair_overlaps(
            corners[a], heading[a], corners[b], heading[b]
        )


@njit(cache=True)
def _contact_onsets(
    contact: np.ndarray,
    off_road: np.ndarray,
    prev_contact: np.ndarray,
    prev_off_road: np.ndarray,
    pairs: np.ndarray,
    in_contact: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(pair indices whose contact starts now, CAVs that leave the road now); ``in_contact`` gets every CAV touching
    or off the road."""
    n_cavs = len(off_road)
    n_onsets, n_departures = 0, 0
    for c in range(n_cavs):
        in_contact[c] = off_road[c]
        n_departures += off_road[c] and not prev_off_road[c]
    for p in range(len(contact)):
        if contact[p]:
            n_onsets += not prev_contact[p]
            for v in (pairs[0, p], pairs[1, p]):
                if v < n_cavs:
                    in_contact[v] = True
    onsets, departures = np.empty(n_onsets, dtype=np.int64), np.empty(n_departures, dtype=np.int64)
    k = 0
    for p in range(len(contact)):
        if contact[p] and not prev_contact[p]:
            onsets[k] = p
            k += 1
    k = 0
    for c in range(n_cavs):
        if off_road[c] and not prev_off_road[c]:
            departures[k] = c
            k += 1
    return onsets, departures


_NO_CAVS = np.zeros(0, dtype=int)
_NO_CAVS.flags.writeable = False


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
        if not (self.cav_cav or self.cav_slow or self.road_departures):
            return _NO_CAVS
        ids = {i for pair in self.cav_cav for i in pair} | {i for i, _ in self.cav_slow} | set(self.road_departures)
        return np.array(sorted(ids), dtype=int)


class CollisionTracker:
    """Counts onsets: a pair (or a CAV off the road) counts again only after it has separated."""

    def __init__(self, n_cavs: int, n_vehicles: int) -> None:
        self.n_cavs = n_cavs
        self.pairs = candidate_pairs(n_cavs, n_vehicles)
        i, j = self.pairs
        self.pair_array = np.stack(self.pairs)
        """The candidate pairs as one (2, P) array, for compiled kernels."""
        self._involves = (i[None, :] == np.arange(n_cavs)[:, None]) | (j[None, :] == np.arange(n_cavs)[:, None])
        """(n_cavs, P): whether candidate pair p involves CAV c."""
        self._prev_contact = np.zeros(len(self.pairs[0]), dtype=bool)
        self._prev_off_road = np.zeros(n_cavs, dtype=bool)

    def update(self, contact: np.ndarray, off_road: np.ndarray) -> CollisionEvents:
        in_contact = np.empty(self.n_cavs, dtype=bool)
        onsets, departures = _contact_onsets(
            contact, off_road, self._prev_contact, self._prev_off_road, self.pair_array, in_contact
        )
        self._prev_contact = contact
        self._prev_off_road = off_road
        events = CollisionEvents(in_contact=in_contact)
        if len(onsets) or len(departures):
            i, j = self.pairs
            for k in onsets:
                (events.cav_cav if j[k] < self.n_cavs else events.cav_slow).append((int(i[k]), int(j[k])))
            events.road_departures = [int(k) for k in departures]
        return events

    def forget(self, cav_indices: np.ndarray) -> None:
        """Clear the contact memory of re-spawned CAVs, so that their next contact is a new onset."""
        cav_indices = np.asarray(cav_indices, dtype=int)
        if len(cav_indices) == 0:
            return
        self._prev_contact = self._prev_contact & ~self._involves[cav_indices].any(axis=0)
        self._prev_off_road = self._prev_off_road.copy()
        self._prev_off_road[cav_indices] = False
