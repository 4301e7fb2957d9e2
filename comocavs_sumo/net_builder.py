"""Build the SUMO network of the CPM Lab outer ring with netconvert, deterministically.

The ring is encoded as two edges (east half and west half) joined on the middle of the top and
bottom straights, so there are only two junctions, both on straight road. The edge shape is the
dashed centre line with ``spreadType="center"``; the net is built ``SUMO_SCALE`` times larger
than the lab (see :mod:`comocavs_sumo.units`) so that SUMO's internal-lane minimums vanish.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from comocavs_sumo.config import ScenarioConfig
from comocavs_sumo.cpm_map import RingPolylines, read_ring
from comocavs_sumo.errors import NetError
from comocavs_sumo.io import write_text_atomic
from comocavs_sumo.paths import MAP_PATH, NET_BASENAME, SUMO_NET_DIR
from comocavs_sumo.track import LANE_WIDTH, RingTrack
from comocavs_sumo.units import to_sumo_length

EDGE_IDS = ("ring_east", "ring_west")
"""The east half runs from the top-straight middle down the right side; the west half closes the ring."""
ROUTE_ID = "ring"
CAV_TYPE = "cav"
SLOW_TYPE = "slow"
SUMO_DRIVEN_CAV_TYPES = {"LC2013": "cav_lc2013", "SL2015": "cav_sl2015"}
"""vType of the CAVs when SUMO itself drives them, by SUMO lane-change model (the baselines)."""
EDGE_SPEED_LIMIT = 2.0
"""Lab m/s: above every vehicle's own maximum, so each vehicle's vType/maxSpeed decides."""
PRECISION = 4
NETCONVERT_OPTIONS = (
    "--offset.disable-normalization", "true",
    "--no-turnarounds", "true",
    "--precision", str(PRECISION),
    "--junctions.corner-detail", "0",
    "--junctions.limit-turn-speed", "-1",
    "--default.spreadtype", "center",
    "--no-warnings", "false",
)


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

    def all(self) -> list[Path]:
        return [self.nodes, self.edges, self.net, self.routes, self.additional, self.sumocfg]

    def check(self) -> None:
        """Raise NetError unless every file exists and the net is the two-lane ring this project builds."""
        if not self.directory.is_dir():
            raise NetError(f"SUMO net directory not found: {self.directory}; run `comocavs build-net` first")
        missing = [p.name for p in self.all() if not p.is_file()]
        if missing:
            raise NetError(f"SUMO net files missing in {self.directory}: {', '.join(missing)}; run `comocavs build-net` first")
        try:
            root = ET.parse(self.net).getroot()
        except ET.ParseError as exc:
            raise NetError(f"SUMO net file {self.net} is not well-formed XML: {exc}") from None
        edges = {e.get("id"): e for e in root.iter("edge") if e.get("function") != "internal"}
        if set(edges) != set(EDGE_IDS):
            raise NetError(f"SUMO net file {self.net} has edges {sorted(edges)}; expected the ring edges {list(EDGE_IDS)} (rebuild with `comocavs build-net`)")
        for eid, edge in edges.items():
            n_lanes = len(edge.findall("lane"))
            if n_lanes != 2:
                raise NetError(f"SUMO net file {self.net}: edge {eid} has {n_lanes} lane(s); expected 2 (rebuild with `comocavs build-net`)")
        try:
            types = {t.get("id") for t in ET.parse(self.routes).getroot().iter("vType")}
        except ET.ParseError as exc:
            raise NetError(f"SUMO route file {self.routes} is not well-formed XML: {exc}") from None
        missing_types = sorted({CAV_TYPE, SLOW_TYPE, *SUMO_DRIVEN_CAV_TYPES.values()} - types)
        if missing_types:
            raise NetError(f"SUMO route file {self.routes} lacks vType(s) {', '.join(missing_types)}; rebuild with `comocavs build-net`")


def edge_split_vertices(ring: RingPolylines) -> tuple[int, int]:
    """Vertex indices of the two junctions: the ring start and the first vertex of the 9th lanelet pair."""
    return ring.lanelet_start_vertex[0], ring.lanelet_start_vertex[len(ring.lanelet_start_vertex) // 2]


def _xy(points: np.ndarray) -> str:
    sumo = to_sumo_length(points)
    return " ".join(f"{x:.{PRECISION}f},{y:.{PRECISION}f}" for x, y in sumo)


def nodes_xml(ring: RingPolylines) -> str:
    a, b = edge_split_vertices(ring)
    pts = ring.dashed_line
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<!-- Generated by `comocavs build-net` from sumo_net/source/cpm.xml. -->", "<nodes>"]
    for name, k in (("n_top", a), ("n_bottom", b)):
        x, y = to_sumo_length(pts[k])
        lines.append(f'    <node id="{name}" x="{x:.{PRECISION}f}" y="{y:.{PRECISION}f}" type="priority"/>')
    lines.append("</nodes>")
    return "\n".join(lines) + "\n"


def edges_xml(ring: RingPolylines) -> str:
    a, b = edge_split_vertices(ring)
    pts = ring.dashed_line
    east = pts[a : b + 1]
    west = np.vstack([pts[b:], pts[: a + 1]])
    width = to_sumo_length(LANE_WIDTH)
    speed = to_sumo_length(EDGE_SPEED_LIMIT)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<!-- Generated by `comocavs build-net` from sumo_net/source/cpm.xml. -->", "<edges>"]
    for eid, frm, to, shape in ((EDGE_IDS[0], "n_top", "n_bottom", east), (EDGE_IDS[1], "n_bottom", "n_top", west)):
        lines.append(
            f'    <edge id="{eid}" from="{frm}" to="{to}" priority="1" numLanes="2" speed="{speed:.4f}" '
            f'width="{width:.4f}" spreadType="center" shape="{_xy(shape)}"/>'
        )
    lines.append("</edges>")
    return "\n".join(lines) + "\n"


def vtype_xml(cfg: ScenarioConfig) -> list[str]:
    """vType definitions in SUMO units from the scenario defaults (the simulation re-applies the run's values)."""
    c, s, d = cfg.cav, cfg.slow, cfg.sumo_driver
    L = to_sumo_length
    return [
        f'    <vType id="{CAV_TYPE}" length="{L(c.length):.4f}" width="{L(c.width):.4f}" minGap="{L(0.05):.4f}" '
        f'maxSpeed="{L(2 * c.v_max):.4f}" accel="{L(10.0):.4f}" decel="{L(10.0):.4f}" emergencyDecel="{L(10.0):.4f}" '
        f'sigma="0" color="0,128,255" guiShape="passenger" maxSpeedLat="{L(1.0):.4f}" minGapLat="0" '
        f'lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0" lcCooperative="-1"/>',
        f'    <vType id="{SLOW_TYPE}" length="{L(s.length):.4f}" width="{L(s.width):.4f}" minGap="{L(s.min_gap):.4f}" '
        f'maxSpeed="{L(s.speed_max):.4f}" accel="{L(s.accel):.4f}" decel="{L(s.decel):.4f}" '
        f'emergencyDecel="{L(s.emergency_decel):.4f}" tau="{s.tau:.4f}" sigma="0" speedFactor="1" speedDev="0" '
        f'color="128,128,128" guiShape="passenger" maxSpeedLat="{L(0.1):.4f}" minGapLat="0" '
        f'lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0" lcCooperative="-1" lcSublane="0"/>',
    ] + [
        f'    <vType id="{type_id}" laneChangeModel="{model}" length="{L(c.length):.4f}" width="{L(c.width):.4f}" '
        f'minGap="{L(d.min_gap):.4f}" maxSpeed="{L(c.v_max):.4f}" accel="{L(d.accel):.4f}" decel="{L(d.decel):.4f}" '
        f'emergencyDecel="{L(d.emergency_decel):.4f}" tau="{d.tau:.4f}" sigma="0" speedFactor="1" speedDev="0" '
        f'color="255,128,0" guiShape="passenger" maxSpeedLat="{L(d.max_speed_lat):.4f}" minGapLat="0"/>'
        for model, type_id in SUMO_DRIVEN_CAV_TYPES.items()
    ]


def routes_xml(cfg: ScenarioConfig) -> str:
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<!-- Generated by `comocavs build-net`: vehicle types (default scenario) and the ring route. -->", "<routes>"]
    lines += vtype_xml(cfg)
    lines.append(f'    <route id="{ROUTE_ID}" edges="{" ".join(EDGE_IDS)}"/>')
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def additional_xml() -> str:
    """Two rerouters that send every vehicle round the ring forever, whatever the run length."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<!-- Generated by `comocavs build-net`: endless looping on the ring. -->", "<additional>"]
    for here, there in ((EDGE_IDS[0], EDGE_IDS[1]), (EDGE_IDS[1], EDGE_IDS[0])):
        lines += [
            f'    <rerouter id="loop_{here}" edges="{here}">',
            '        <interval begin="0" end="1e9">',
            f'            <destProbReroute id="{there}"/>',
            "        </interval>",
            "    </rerouter>",
        ]
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


def sumocfg_xml(files: NetFiles) -> str:
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        "<!-- Generated by `comocavs build-net`. Run options (step length, sublanes, collisions) are set by comocavs_sumo.sumo_sim. -->",
        "<configuration>",
        "    <input>",
        f'        <net-file value="{files.net.name}"/>',
        f'        <route-files value="{files.routes.name}"/>',
        f'        <additional-files value="{files.additional.name}"/>',
        "    </input>",
        "</configuration>",
    ]) + "\n"


def netconvert_binary() -> str:
    """Path of netconvert from the eclipse-sumo wheel, else from PATH."""
    try:
        import sumo  # eclipse-sumo wheel

        candidate = Path(sumo.SUMO_HOME) / "bin" / "netconvert"
        if candidate.is_file():
            return str(candidate)
    except ImportError:
        pass
    found = shutil.which("netconvert")
    if not found:
        raise NetError("netconvert not found: install the eclipse-sumo package (pip install eclipse-sumo)")
    return found


_HEADER_RE = re.compile(r"<!-- generated on .*?-->\n", re.DOTALL)


def run_netconvert(nodes: Path, edges: Path, out: Path) -> None:
    """Run netconvert and strip its dated header comment so that builds are byte-identical."""
    tmp = out.with_suffix(".tmp.xml")
    cmd = [netconvert_binary(), "--node-files", str(nodes), "--edge-files", str(edges), "--output-file", str(tmp), *NETCONVERT_OPTIONS]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise NetError(f"netconvert failed (exit {proc.returncode}): {proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else 'no message'}")
    warnings = [ln for ln in proc.stderr.splitlines() if ln.startswith("Warning")]
    if warnings:
        tmp.unlink(missing_ok=True)
        raise NetError(f"netconvert warned, which means the ring would be distorted: {warnings[0]}")
    text = _HEADER_RE.sub("", tmp.read_text(), count=1)
    tmp.unlink()
    write_text_atomic(out, text)


@dataclass(frozen=True)
class BuildReport:
    files: NetFiles
    lane_lengths: dict[int, float]
    """Paper lane -> centre-line length (lab m) from the map geometry."""
    centre_length: float


def build_net(map_path: Path = MAP_PATH, out_dir: Path = SUMO_NET_DIR) -> BuildReport:
    """Regenerate every file of ``out_dir`` from the map: plain XML, net, routes, rerouters, sumocfg."""
    ring = read_ring(Path(map_path))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = NetFiles(out_dir)
    defaults = ScenarioConfig()
    write_text_atomic(files.nodes, nodes_xml(ring))
    write_text_atomic(files.edges, edges_xml(ring))
    run_netconvert(files.nodes, files.edges, files.net)
    write_text_atomic(files.routes, routes_xml(defaults))
    write_text_atomic(files.additional, additional_xml())
    write_text_atomic(files.sumocfg, sumocfg_xml(files))
    track = RingTrack(ring)
    return BuildReport(files, {lane: float(track.lane_lengths[lane]) for lane in (0, 1)}, track.length)
