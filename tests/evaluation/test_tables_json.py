"""The tables rebuild from their JSON (the committed report's, every field), so a picture or a table can be redrawn
without re-running them; the chart draws every family of the tables."""

from __future__ import annotations

import json

from comocavs_sumo.base.paths import SOURCE_ROOT
from comocavs_sumo.evaluation.tables import SETTINGS, Tables
from comocavs_sumo.viz.charts import SETTING_COLOURS, save_tables_plot

REPORT = SOURCE_ROOT / "training" / "reports" / "tables.json"


def test_the_committed_tables_rebuild_from_their_json_field_for_field():
    data = json.loads(REPORT.read_text())
    assert json.loads(json.dumps(Tables.from_dict(data).to_dict())) == data


def test_the_tables_chart_has_a_colour_for_every_family_and_draws_the_committed_tables(tmp_path):
    assert {s.name for s in SETTINGS} | {"baseline"} == set(SETTING_COLOURS)
    out = tmp_path / "tables.png"
    save_tables_plot(Tables.from_dict(json.loads(REPORT.read_text())), out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
