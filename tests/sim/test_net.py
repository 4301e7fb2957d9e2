"""The SUMO network: built by the real netconvert, deterministic, the committed files up to date."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest
import sumolib

from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.base.units import from_sumo_length
from comocavs_sumo.sim.net_builder import build_net
from comocavs_sumo.sim.sumo_net import EDGE_IDS, NetFiles

pytestmark = pytest.mark.sumo  # every test here runs SUMO


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    out = tmp_path_factory.mktemp("net")
    return build_net(MAP_PATH, out)


def test_committed_net_is_what_a_fresh_build_produces(fresh):
    committed = NetFiles(SUMO_NET_DIR)
    for new, old in zip(fresh.files.all(), committed.all(), strict=True):
        assert new.read_bytes() == old.read_bytes(), f"{old} is stale: run `comocavs build-net` and commit"


def test_build_is_byte_identical_twice(fresh, tmp_path):
    again = build_net(MAP_PATH, tmp_path)
    for a, b in zip(fresh.files.all(), again.files.all(), strict=True):
        assert a.read_bytes() == b.read_bytes()


def test_two_lanes_and_lengths(fresh):
    assert fresh.lane_lengths[0] == pytest.approx(14.20, rel=0.01)
    assert fresh.lane_lengths[1] == pytest.approx(13.26, rel=0.01)
    net = sumolib.net.readNet(str(fresh.files.net), withInternal=True)
    edges = [e for e in net.getEdges(withInternal=False)]
    assert sorted(e.getID() for e in edges) == sorted(EDGE_IDS)
    assert all(e.getLaneNumber() == 2 for e in edges)
    assert all(lane.getWidth() == pytest.approx(1.5) for e in edges for lane in e.getLanes())
    # Total SUMO length along the ring (edges + junction internal lanes) equals the dashed centre line.
    internal = [e for e in net.getEdges(withInternal=True) if e.getFunction() == "internal"]
    total = sum(e.getLength() for e in edges) + sum(e.getLength() for e in internal)
    assert from_sumo_length(total) == pytest.approx(fresh.centre_length, rel=1e-3)
    assert len(net.getNodes()) == 2


def test_net_geometry_is_the_map_at_the_build_scale(fresh, track):
    root = ET.parse(fresh.files.net).getroot()
    east = next(e for e in root.iter("edge") if e.get("id") == EDGE_IDS[0])
    pts = [tuple(map(float, p.split(","))) for p in east.get("shape").split()]
    lab = from_sumo_length(__import__("numpy").array(pts))
    proj = track.project(lab)
    assert abs(proj.offset).max() < 1e-4  # the edge shape is the dashed centre line
