"""Read the CPM Lab CommonRoad map and extract the outer two-lane ring ("highway" lanelets).

The ring is found by following successor links from one lane pair, so the lanelet order comes
from the map itself; the README in ``sumo_net/source`` documents the expected result.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from comocavs_sumo.base.errors import MapError

RING_LANELET_TYPE = "highway"
RING_START_PAIR = (2, 1)
"""(left, right) lanelet ids where the ring starts: the middle of the top straight, x = 2.25 m."""
RING_PAIRS = 16
"""Number of (left, right) lanelet pairs around the ring."""
SHARED_BOUND_TOLERANCE = 1e-4
"""Metres: the dashed boundary must be the same polyline in both lanelets of a pair."""


@dataclass(frozen=True)
class Lanelet:
    """One CommonRoad lanelet: its two bounds (K x 2, metres), markings and links."""

    id: int
    left: np.ndarray
    right: np.ndarray
    left_marking: str
    right_marking: str
    successors: tuple[int, ...]
    adjacent_left: int | None
    adjacent_right: int | None
    lanelet_type: str


@dataclass(frozen=True)
class RingPolylines:
    """The ring as closed polylines (M x 2, first vertex not repeated) with vertex-wise correspondence.

    Vertex k of every polyline lies on the same normal to the road, so arc lengths can be mapped
    between lines by vertex index.
    """

    left_lanelets: tuple[int, ...]
    right_lanelets: tuple[int, ...]
    outer_boundary: np.ndarray
    """Solid line left of lane 0."""
    dashed_line: np.ndarray
    """Dashed line between the lanes: the road centre."""
    inner_boundary: np.ndarray
    """Solid line right of lane 1."""
    lanelet_start_vertex: tuple[int, ...]
    """Index of the first vertex of each lanelet pair along the ring."""

    @property
    def left_centre(self) -> np.ndarray:
        return 0.5 * (self.outer_boundary + self.dashed_line)

    @property
    def right_centre(self) -> np.ndarray:
        return 0.5 * (self.dashed_line + self.inner_boundary)


def _points(bound: ET.Element, where: str) -> np.ndarray:
    pts = []
    for p in bound.findall("point"):
        x, y = p.findtext("x"), p.findtext("y")
        try:
            pts.append((float(x), float(y)))
        except (TypeError, ValueError):
            raise MapError(f"{where}: point with x={x!r}, y={y!r}; expected two numbers") from None
    if len(pts) < 2:
        raise MapError(f"{where}: has {len(pts)} points; a bound needs at least 2")
    return np.array(pts, dtype=float)


def _ref(el: ET.Element, tag: str) -> int | None:
    child = el.find(tag)
    if child is None or child.get("drivingDir", "same") != "same":
        return None
    return int(child.get("ref"))


def read_lanelets(path: Path) -> dict[int, Lanelet]:
    """Parse every lanelet of a CommonRoad XML file; raises MapError on a missing or malformed file."""
    path = Path(path)
    if not path.is_file():
        raise MapError(f"map file not found: {path} (expected a CommonRoad XML file such as sumo_net/source/cpm.xml)")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise MapError(f"map file {path} is not well-formed XML: {exc}") from None
    lanelets: dict[int, Lanelet] = {}
    for el in root.iter("lanelet"):
        try:
            lid = int(el.get("id"))
        except (TypeError, ValueError):
            raise MapError(f"map file {path}: lanelet with id={el.get('id')!r}; expected an integer id") from None
        bounds = {}
        for side in ("leftBound", "rightBound"):
            b = el.find(side)
            if b is None:
                raise MapError(f"map file {path}: lanelet {lid} has no <{side}>; every lanelet needs both bounds")
            bounds[side] = (_points(b, f"map file {path}: lanelet {lid} <{side}>"), b.findtext("lineMarking", ""))
        left, right = bounds["leftBound"][0], bounds["rightBound"][0]
        if len(left) != len(right):
            raise MapError(
                f"map file {path}: lanelet {lid} has {len(left)} left and {len(right)} right bound points; they must "
                "match"
            )
        try:
            lanelets[lid] = Lanelet(
                id=lid,
                left=left,
                right=right,
                left_marking=bounds["leftBound"][1],
                right_marking=bounds["rightBound"][1],
                successors=tuple(int(s.get("ref")) for s in el.findall("successor")),
                adjacent_left=_ref(el, "adjacentLeft"),
                adjacent_right=_ref(el, "adjacentRight"),
                lanelet_type=(el.findtext("laneletType") or "").strip(),
            )
        except (TypeError, ValueError):
            raise MapError(
                f"map file {path}: lanelet {lid} has a successor/adjacent ref that is not an integer"
            ) from None
    if not lanelets:
        raise MapError(f"map file {path} contains no <lanelet> elements; expected a CommonRoad map")
    return lanelets


def _follow_lane(lanelets: dict[int, Lanelet], start: int, where: str) -> list[int]:
    order = [start]
    while True:
        current = lanelets[order[-1]]
        nxt = [s for s in current.successors if s in lanelets and lanelets[s].lanelet_type == RING_LANELET_TYPE]
        if len(nxt) != 1:
            raise MapError(
                f"{where}: lanelet {current.id} has {len(nxt)} '{RING_LANELET_TYPE}' successors; the ring needs "
                "exactly 1"
            )
        if nxt[0] == start:
            return order
        if nxt[0] in order or len(order) > RING_PAIRS:
            raise MapError(
                f"{where}: following successors from lanelet {start} does not close a ring of {RING_PAIRS} lanelets"
            )
        order.append(nxt[0])


def extract_ring(lanelets: dict[int, Lanelet], where: str = "map") -> RingPolylines:
    """Assemble the outer two-lane ring from its lanelet pairs, checking structure and shared bounds."""
    left_start, right_start = RING_START_PAIR
    for lid in RING_START_PAIR:
        if lid not in lanelets:
            raise MapError(f"{where}: lanelet {lid} of the ring's start pair {RING_START_PAIR} is missing")
    left_order = _follow_lane(lanelets, left_start, where)
    right_order = _follow_lane(lanelets, right_start, where)
    if len(left_order) != RING_PAIRS or len(right_order) != RING_PAIRS:
        raise MapError(
            f"{where}: ring lanes have {len(left_order)} and {len(right_order)} lanelets; expected {RING_PAIRS} each"
        )
    outer, dashed, inner, starts = [], [], [], []
    n = 0
    for lid, rid in zip(left_order, right_order, strict=True):
        left, right = lanelets[lid], lanelets[rid]
        if left.adjacent_right != rid or right.adjacent_left != lid:
            raise MapError(
                f"{where}: lane pair ({lid}, {rid}) missing: lanelet {lid} must have adjacentRight={rid} and {rid} "
                f"adjacentLeft={lid}"
            )
        if left.right.shape != right.left.shape or np.max(np.abs(left.right - right.left)) > SHARED_BOUND_TOLERANCE:
            raise MapError(f"{where}: lanelets {lid} and {rid} do not share their dashed boundary point for point")
        starts.append(n)
        # The last vertex of a lanelet is the first of its successor: keep it once.
        outer.append(left.left[:-1])
        dashed.append(0.5 * (left.right[:-1] + right.left[:-1]))
        inner.append(right.right[:-1])
        n += len(left.left) - 1
    return RingPolylines(
        left_lanelets=tuple(left_order),
        right_lanelets=tuple(right_order),
        outer_boundary=np.concatenate(outer),
        dashed_line=np.concatenate(dashed),
        inner_boundary=np.concatenate(inner),
        lanelet_start_vertex=tuple(starts),
    )


def read_ring(path: Path) -> RingPolylines:
    """Read a CommonRoad map file and return its outer two-lane ring."""
    return extract_ring(read_lanelets(path), where=f"map file {path}")
