"""``rule-teacher``: the imitation teacher as a controller drives exactly as the teacher drives in ``comocavs
imitate``'s own loop (round 0: the teacher behind the preset's shield, every CAV), for every preset."""

from __future__ import annotations

import pytest

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.control.rule import TEACHER_CONFIG, teacher_settings
from comocavs_sumo.envs.observations import ExpertObservationParams, GateObservationParams
from comocavs_sumo.evaluation.runner import evaluate
from comocavs_sumo.learning.imitation import EpisodeSpec, load_imitation_config, run_imitation_episode

PRESETS = ("preview_teacher", "no_shield")


@pytest.mark.parametrize("preset", (*PRESETS, "smoke"))
def test_the_teacher_settings_are_those_imitate_reads(preset):
    cfg = load_imitation_config(TEACHER_CONFIG, preset)
    assert teacher_settings(preset) == (cfg.teacher, cfg.shield)


@pytest.mark.sumo
@pytest.mark.parametrize("preset", PRESETS)
def test_rule_teacher_drives_as_the_imitation_loop_teacher(preset):
    scenario, seed, steps = ScenarioConfig(n_cavs=8, n_slow=4), 5, 600
    teacher, shield = teacher_settings(preset)
    episode = run_imitation_episode(
        EpisodeSpec(scenario, seed, steps, 1.0, shield, teacher, ExpertObservationParams(), GateObservationParams(),
                    None, None)
    )  # fmt: skip
    options = ControllerOptions(teacher_preset=preset)
    result = evaluate("rule-teacher", scenario, [seed], steps, options, progress=False)
    (run,) = result.per_seed
    assert (run.collisions, run.road_departures) == (episode.collisions, episode.road_departures)
    assert run.mean_speed == pytest.approx(episode.speed_sum / episode.cav_steps, rel=1e-12, abs=0)
    assert run.lane_changes > 0  # it changed lanes, so the shield's checks and the teacher's holds were exercised
    assert result.controller_overrides == ([] if preset == "preview_teacher" else [f"teacher preset {preset}"])
