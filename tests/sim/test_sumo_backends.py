"""SUMO through libsumo and through TraCI, SUMO's FCD output and trace replay: the same numbers every way, and SUMO's
files agree with the trace (read with sumolib, converted here independently of the package)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
import sumolib
from timings import numbers_text

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.control.base import Commands
from comocavs_sumo.control.rule import RuleController
from comocavs_sumo.evaluation.registry import CONTROLLERS
from comocavs_sumo.evaluation.replay import replay
from comocavs_sumo.evaluation.runner import evaluate
from comocavs_sumo.evaluation.trace import read_trace
from comocavs_sumo.sim.cosim import CoSimulation
from comocavs_sumo.sim.sumo_sim import SumoBackend

pytestmark = pytest.mark.sumo  # every test here runs SUMO

TRACI = SumoBackend("traci")
SUMO_SCALE = 10.0
"""SUMO metres per lab metre (written here again, so that the FCD checks do not use the package's conversion)."""


@pytest.mark.parametrize("controller", ["cdgmp", "sumo-lc2013"])
def test_traci_gives_the_same_json_and_trace_as_libsumo(tmp_path, controller):
    cfg = ScenarioConfig()
    runs = {}
    for name, backend in (("libsumo", SumoBackend()), ("traci", TRACI)):
        trace = tmp_path / f"{name}.csv"
        result = evaluate(controller, cfg, [0, 3], 300, trace_path=trace, progress=False, backend=backend)
        runs[name] = (numbers_text(result.to_dict()), trace.read_bytes())
    assert runs["traci"][0] == runs["libsumo"][0]
    assert runs["traci"][1] == runs["libsumo"][1]


def test_traci_simulations_share_a_process_with_a_libsumo_one():
    cfg = ScenarioConfig(n_cavs=2, n_slow=1)
    sims = [CoSimulation(cfg), CoSimulation(cfg, backend=TRACI), CoSimulation(cfg, backend=TRACI)]
    try:
        snaps = [sim.reset(7) for sim in sims]
        speed, steer = np.full(2, 0.5), np.zeros(2)
        for _ in range(20):
            snaps = [sim.step(speed, steer).snapshot for sim in sims]
        for snap in snaps[1:]:
            assert np.array_equal(snap.xy, snaps[0].xy)  # three live simulations, one seed: one motion
    finally:
        for sim in sims:
            sim.close()


def _listening_inodes() -> set[str]:
    inodes = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as fh:
            for line in fh.readlines()[1:]:
                fields = line.split()
                if fields[3] == "0A":  # LISTEN
                    inodes.add(fields[9])
    return inodes


def test_sumo_over_traci_listens_on_no_port_once_connected():
    sim = CoSimulation(ScenarioConfig(n_cavs=1, n_slow=0), backend=TRACI)
    try:
        sim.reset(0)
        pid = sim.sumo._process.pid
        sockets = set()
        for fd in os.listdir(f"/proc/{pid}/fd"):
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
            if target.startswith("socket:["):
                sockets.add(target[8:-1])
        assert sockets, "SUMO holds its TraCI connection"
        assert not sockets & _listening_inodes()
    finally:
        sim.close()
    assert sim.sumo._process is None


def fcd_centres(path: Path, length: float) -> dict[tuple[int, str], np.ndarray]:
    """(step, vehicle) -> box centre (lab m) from SUMO's FCD: front bumper in SUMO metres, compass angle."""
    out = {}
    for timestep in sumolib.xml.parse(str(path), "timestep"):
        t = float(timestep.time)
        for v in timestep.vehicle or []:
            psi = math.radians(90.0 - float(v.angle))
            front = np.array([float(v.x), float(v.y)]) / SUMO_SCALE
            out[(t, v.id)] = front - 0.5 * length * np.array([math.cos(psi), math.sin(psi)])
    return out


def assert_fcd_matches_trace(fcd: Path, trace_path: Path, seed: int, cfg: ScenarioConfig) -> None:
    """Every trace row of ``seed`` (step k) is in the FCD at time k x dt, at the trace's position."""
    centres = fcd_centres(fcd, cfg.cav.length)  # the default CAVs and slow vehicles have one length
    trace = read_trace(trace_path)
    rows = trace.select(trace.seed == seed)
    assert len(rows.step) > 0
    for step, vid, x, y in zip(rows.step, rows.veh_id, rows.x, rows.y, strict=True):
        key = (round(step * cfg.dt, 3), str(vid))
        assert key in centres, f"FCD lacks {vid} at step {step}"
        assert np.hypot(*(centres[key] - (x, y))) < 1e-5


def test_fcd_of_every_seed_opens_in_sumolib_and_agrees_with_the_trace(tmp_path):
    cfg = ScenarioConfig()
    assert cfg.cav.length == cfg.slow.length
    trace = tmp_path / "run.csv"
    evaluate("rule", cfg, [0, 2], 200, trace_path=trace, progress=False, fcd_path=tmp_path / "run.xml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv", "run.seed0.xml", "run.seed2.xml"]
    for seed in (0, 2):
        assert_fcd_matches_trace(tmp_path / f"run.seed{seed}.xml", trace, seed, cfg)


class FailsAtStep3(RuleController):
    name = "test-fails-at-step-3"

    def act(self, snap) -> Commands:
        if snap.step == 3:
            raise ComocavsError("this controller stops at step 3")
        return super().act(snap)


def test_a_failed_run_leaves_no_fcd_file(tmp_path):
    CONTROLLERS[FailsAtStep3.name] = f"{__name__}:FailsAtStep3"
    try:
        with pytest.raises(ComocavsError, match="stops at step 3"):
            evaluate(FailsAtStep3.name, ScenarioConfig(), [0], 20, progress=False, fcd_path=tmp_path / "f.xml")
    finally:
        del CONTROLLERS[FailsAtStep3.name]
    assert list(tmp_path.iterdir()) == []


class Crashes(RuleController):
    """Drives straight on at full speed: it leaves the road and collides, so the trace holds re-spawns."""

    name = "test-crashes"

    def act(self, snap) -> Commands:
        cmd = super().act(snap)
        return Commands(np.full(snap.n_cavs, self.cfg.cav.v_max), np.zeros(snap.n_cavs), cmd.target_lane)


def test_replay_puts_every_vehicle_where_the_trace_says(tmp_path):
    cfg = ScenarioConfig()
    trace = tmp_path / "run.csv"
    CONTROLLERS[Crashes.name] = f"{__name__}:Crashes"
    try:
        result = evaluate(Crashes.name, cfg, [4], 150, trace_path=trace, progress=False)
    finally:
        del CONTROLLERS[Crashes.name]
    assert result.per_seed[0].collisions > 0  # re-spawns happened: the replay jumps those CAVs
    replayed = replay(trace, cfg, fcd_path=tmp_path / "replay.xml", progress=False)
    assert (replayed.seed, replayed.steps, replayed.n_cavs, replayed.n_slow) == (4, 150, 6, 3)
    assert replayed.max_position_error < 1e-9  # read back from SUMO every step
    assert_fcd_matches_trace(tmp_path / "replay.xml", trace, 4, cfg)  # and SUMO's own output says so too
