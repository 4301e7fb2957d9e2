"""A controller from outside the package: ``module:Class`` from the current folder, or a name an installed package
offers as an entry point; a bad one is one line, and nothing is written (all through the real console script)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from comocavs_sumo.evaluation.metrics import TIMING_FIELDS

pytestmark = pytest.mark.sumo

COMOCAVS = Path(sys.executable).parent / "comocavs"
"""The console script a user runs: unlike ``python -m``, it does not put the current folder on the Python path."""

SAME_AS_RULE = '''
from comocavs_sumo.control.rule import RuleController


class SameAsRule(RuleController):
    """The rule driver under another name: its runs must equal rule's."""

    name = "same-as-rule"
'''

EAGER = '''
from comocavs_sumo.control.rule import RuleController, RuleDriverParams


class EagerRule(RuleController):
    """The rule driver, changing lanes for a slower leader within 2 m (rule: 1.2 m)."""

    name = "eager-rule"

    def __init__(self, track, cfg, options=None):
        super().__init__(track, cfg, options, RuleDriverParams(change_threshold=2.0))
'''


def comocavs(*args: str, cwd: Path, pythonpath: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(pythonpath), env.get("PYTHONPATH")]))
    return subprocess.run([str(COMOCAVS), *args], capture_output=True, text=True, cwd=cwd, env=env)


def _runs(path: Path) -> list[dict]:
    return [
        {k: v for k, v in run.items() if k not in TIMING_FIELDS} for run in json.loads(path.read_text())["per_seed"]
    ]


@pytest.fixture
def installed(tmp_path) -> Path:
    """A folder holding an installed distribution, ``eager-pkg 0.1``, whose entry points offer ``eager-rule`` and
    ``gone`` (a module that is not there): what ``pip install`` leaves in site-packages."""
    site = tmp_path / "site"
    (site / "eager_pkg").mkdir(parents=True)
    (site / "eager_pkg" / "__init__.py").write_text(EAGER)
    info = site / "eager_pkg-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: eager-pkg\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[comocavs_sumo.controllers]\neager-rule = eager_pkg:EagerRule\ngone = eager_pkg.missing:Gone\n"
    )
    return site


def test_a_controller_of_the_current_folder_runs_as_module_and_class(tmp_path):
    (tmp_path / "my_rule.py").write_text(SAME_AS_RULE)
    common = ["--seeds", "0-1", "--steps", "300", "--workers", "2", "--no-progress"]
    own = comocavs("evaluate", "--controller", "my_rule:SameAsRule", *common, "--json", "own.json", cwd=tmp_path)
    assert own.returncode == 0, own.stderr
    rule = comocavs("evaluate", "--controller", "rule", *common, "--json", "rule.json", cwd=tmp_path)
    assert rule.returncode == 0, rule.stderr
    assert json.loads((tmp_path / "own.json").read_text())["controller"] == "my_rule:SameAsRule"
    assert _runs(tmp_path / "own.json") == _runs(tmp_path / "rule.json")  # the class ran, in both worker processes
    drawn = comocavs("render", "--controller", "my_rule:SameAsRule", "--steps", "20", "--out", "x.png", cwd=tmp_path)
    assert drawn.returncode == 0 and (tmp_path / "x.png").stat().st_size > 0, drawn.stderr


@pytest.mark.long  # a suite run; the fast tier keeps the current-folder controller and every bad entry
def test_an_installed_package_offers_its_controller_by_name(tmp_path, installed):
    listing = comocavs("controllers", cwd=tmp_path, pythonpath=installed)
    assert listing.returncode == 0, listing.stderr
    rows = {line.split()[0]: line.split()[1:] for line in listing.stdout.splitlines()[1:] if line.strip()}
    assert rows["eager-rule"] == ["eager_pkg:EagerRule", "eager-pkg", "0.1"]
    assert rows["cdgmp"] == ["comocavs_sumo.learning.controllers:CdgmpController", "comocavs-sumo"]
    done = comocavs(
        "suite", "--controllers", "eager-rule", "rule", "--scenarios", "default", "--seeds", "0", "--steps", "300",
        "--no-progress", "--json", "suite.json", cwd=tmp_path, pythonpath=installed,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    runs = json.loads((tmp_path / "suite.json").read_text())["scenarios"]["default"]["results"]
    assert set(runs) == {"eager-rule", "rule", "sumo-lc2013"}
    eager, rule = (
        {k: v for k, v in runs[name]["per_seed"][0].items() if k not in TIMING_FIELDS}
        for name in ("eager-rule", "rule")
    )
    assert eager != rule  # its own parameters drove


BAD = [
    ("nope", [], "unknown controller 'nope'; allowed: cdgmp, "),
    ("not_here:Controller", [], "controller 'not_here:Controller': no module named 'not_here'"),
    ("my_rule:Missing", [], "controller 'my_rule:Missing': module my_rule has no 'Missing'"),
    ("my_rule:RuleDriverParams", [], "my_rule:RuleDriverParams is not a subclass of comocavs_sumo.control.base.Co"),
    ("my_rule:Controller", [], "controller 'my_rule:Controller': my_rule:Controller does not define act, reset"),
    ("broken:Anything", [], "controller 'broken:Anything': importing broken failed: RuntimeError: no licence here"),
    ("gone", ["installed"], "controller 'gone': no module named 'eager_pkg.missing'"),
    ("my_rule:SameAsRule", ["--backbone", "mlp"], "controller 'my_rule:SameAsRule' takes no --backbone; it accepts"),
]


@pytest.mark.parametrize(("name", "extra", "message"), BAD, ids=[name for name, _, _ in BAD])
def test_a_bad_controller_is_one_line_and_nothing_is_written(tmp_path, installed, name, extra, message):
    (tmp_path / "my_rule.py").write_text(
        SAME_AS_RULE + "from comocavs_sumo.control.base import Controller\nfrom comocavs_sumo.control.rule import "
        "RuleDriverParams\n"
    )
    (tmp_path / "broken.py").write_text("raise RuntimeError('no licence here')\n")
    options = [arg for arg in extra if arg != "installed"]
    done = comocavs(
        "evaluate", "--controller", name, *options, "--seeds", "0", "--steps", "20", "--no-progress", "--json",
        "out.json", cwd=tmp_path, pythonpath=installed if "installed" in extra else None,
    )  # fmt: skip
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and message in done.stderr, done.stderr
    assert "Traceback" not in done.stderr and not (tmp_path / "out.json").exists()


def test_a_bad_controller_in_the_suite_is_refused_before_any_run(tmp_path):
    (tmp_path / "my_rule.py").write_text(SAME_AS_RULE)
    done = comocavs(
        "suite", "--controllers", "rule", "my_rule:Missing", "--scenarios", "default", "--seeds", "0", "--steps",
        "20", "--no-progress", "--json", "suite.json", cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 2 and done.stderr.strip().splitlines() == [
        "comocavs: error: controller 'my_rule:Missing': module my_rule has no 'Missing'"
    ]
    assert not (tmp_path / "suite.json").exists()
