"""The SUMO network this project builds: its edge, route and vehicle-type ids, and its files.

Shared by the builder (:mod:`comocavs_sumo.sim.net_builder`, which writes them) and the
simulation (:mod:`comocavs_sumo.sim.sumo_sim`, which starts SUMO on them), so that neither
imports the other.
"""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from comocavs_sumo.base.errors import NetError
from comocavs_sumo.base.paths import NET_BASENAME

SUMO_APIS = ("libsumo", "traci")
"""How SUMO can run: inside this process (libsumo) or as a process of its own over a socket (TraCI)."""
EDGE_IDS = ("ring_east", "ring_west")
"""The east half runs from the top-straight middle down the right side; the west half closes the ring."""
ROUTE_ID = "ring"
CAV_TYPE = "cav"
SLOW_TYPE = "slow"
SUMO_DRIVEN_CAV_TYPES = {"LC2013": "cav_lc2013", "SL2015": "cav_sl2015"}
"""vType of the CAVs when SUMO itself drives them, by SUMO lane-change model (the baselines)."""
TARGET_LANE_PARAM = "target_lane"
"""Vehicle parameter that runs in sumo-gui set to each CAV's target lane (the view settings show it by the car)."""
EDGE_SPEED_LIMIT = 2.0
"""Lab m/s: above every vehicle's own maximum, so each vehicle's vType/maxSpeed decides."""


@dataclass(frozen=True)
class NetFiles:
    """Paths of the generated SUMO files of one net directory."""

    directory: Path

    def _p(self, suffix: str) -> Path:
        return self.directory / f"{NET_BASENAME}{suffix}"

    @property
    def nodes(self) -> Path:
        return self._p(".nod.xml")

    @property
    def edges(self) -> Path:
        return self._p(".edg.xml")

    @property
    def net(self) -> Path:
        return self._p(".net.xml")

    @property
    def routes(self) -> Path:
        return self._p(".rou.xml")

    @property
    def additional(self) -> Path:
        return self._p(".add.xml")

    @property
    def sumocfg(self) -> Path:
        return self._p(".sumocfg")

    @property
    def view(self) -> Path:
        """sumo-gui view settings made for the lab's scale (``sumo-gui -c cpm_ring.sumocfg -g cpm_ring.view.xml``)."""
        return self._p(".view.xml")

    def all(self) -> list[Path]:
        """Every file ``build-net`` writes."""
        return [*self.required(), self.view]

    def required(self) -> list[Path]:
        """The files every run needs (the view settings only a sumo-gui run needs, and it checks them itself)."""
        return [self.nodes, self.edges, self.net, self.routes, self.additional, self.sumocfg]

    def check(self) -> None:
        """Raise NetError unless every file exists and the net is the two-lane ring this project builds."""
        if not self.directory.is_dir():
            raise NetError(f"SUMO net directory not found: {self.directory}; run `comocavs build-net` first")
        missing = [p.name for p in self.required() if not p.is_file()]
        if missing:
            raise NetError(
                f"SUMO net files missing in {self.directory}: {', '.join(missing)}; run `comocavs build-net` first"
            )
        try:
            root = ET.parse(self.net).getroot()
        except ET.ParseError as exc:
            raise NetError(f"SUMO net file {self.net} is not well-formed XML: {exc}") from None
        edges = {e.get("id"): e for e in root.iter("edge") if e.get("function") != "internal"}
        if set(edges) != set(EDGE_IDS):
            raise NetError(
                f"SUMO net file {self.net} has edges {sorted(edges)}; expected the ring edges {list(EDGE_IDS)} "
                "(rebuild with `comocavs build-net`)"
            )
        for eid, edge in edges.items():
            n_lanes = len(edge.findall("lane"))
            if n_lanes != 2:
                raise NetError(
                    f"SUMO net file {self.net}: edge {eid} has {n_lanes} lane(s); expected 2 (rebuild with `comocavs "
                    "build-net`)"
                )
        try:
            types = {t.get("id") for t in ET.parse(self.routes).getroot().iter("vType")}
        except ET.ParseError as exc:
            raise NetError(f"SUMO route file {self.routes} is not well-formed XML: {exc}") from None
        missing_types = sorted({CAV_TYPE, SLOW_TYPE, *SUMO_DRIVEN_CAV_TYPES.values()} - types)
        if missing_types:
            raise NetError(
                f"SUMO route file {self.routes} lacks vType(s) {', '.join(missing_types)}; rebuild with `comocavs "
                "build-net`"
            )


def sumo_binary(name: str) -> str:
    """Path of a SUMO program (``sumo``, ``sumo-gui``, ``netconvert``) from the eclipse-sumo wheel, else from PATH."""
    try:
        import sumo  # the eclipse-sumo wheel, which may be missing: then the program comes from PATH

        candidate = Path(sumo.SUMO_HOME) / "bin" / name
        if candidate.is_file():
            return str(candidate)
    except ImportError:
        pass
    found = shutil.which(name)
    if not found:
        raise NetError(f"{name} not found: install the eclipse-sumo package (pip install eclipse-sumo)")
    return found
