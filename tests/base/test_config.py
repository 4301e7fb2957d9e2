"""Scenario config: defaults, YAML loading, validation messages (pure Python)."""

from __future__ import annotations

import math

import pytest

from comocavs_sumo.base.config import ScenarioConfig, from_dict, load_scenario
from comocavs_sumo.base.errors import ConfigError


def test_defaults_are_the_paper_and_sigmarl_values():
    cfg = ScenarioConfig()
    assert (cfg.n_cavs, cfg.n_slow, cfg.dt) == (6, 3, 0.1)
    assert (cfg.cav.length, cfg.cav.width, cfg.cav.lf, cfg.cav.lr) == (0.22, 0.107, 0.075, 0.075)
    assert cfg.cav.steer_max == pytest.approx(math.radians(31))
    assert (cfg.cav.v_min, cfg.cav.v_max) == (0.0, 1.0)


def test_yaml_overrides_and_cli_overrides(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("scenario:\n  n_cavs: 4\n  slow:\n    speed_min: 0.25\n  cav:\n    accel_limit: null\n")
    cfg = load_scenario(path, n_slow=5)
    assert cfg.n_cavs == 4 and cfg.n_slow == 5 and cfg.slow.speed_min == 0.25 and cfg.cav.accel_limit is None
    assert from_dict(ScenarioConfig, cfg.to_dict()) == cfg  # round trip


@pytest.mark.parametrize(
    "data, message",
    [
        ({"n_cavs": -2}, "n_cavs = -2"),
        ({"n_cavs": 0, "n_slow": 0}, "at least 1 vehicle"),
        ({"dt": -0.1}, "dt = -0.1"),
        ({"n_cavs": 2.5}, "not an integer"),
        ({"cav": {"v_min": 2.0}}, "cav.v_min"),
        ({"sumo": {"lateral_resolution": 0.5}}, "sumo.lateral_resolution"),
        ({"spawn": []}, "spawn must be a mapping"),
        ({"sumo": {"sumo_collision_check": "yes"}}, "not a boolean"),
    ],
)
def test_bad_values_name_the_key(data, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(".", r"\.")):
        from_dict(ScenarioConfig, data)


def test_shipped_scenario_yaml_is_the_default():
    from comocavs_sumo.base.paths import SOURCE_ROOT

    assert load_scenario(SOURCE_ROOT / "training" / "configs" / "scenario.yaml") == ScenarioConfig()
