"""The documentation site builds with --strict (no broken link, reference or heading), its generated pages hold what
they promise, and the Python examples of the README and the quick-start and environment pages run as written."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from comocavs_sumo.base.paths import SOURCE_ROOT
from comocavs_sumo.cli.main import build_parser

EXAMPLE_PAGES = ("README.md", "docs/index.md", "docs/environments.md")
PYTHON_BLOCK = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)


def test_the_site_builds_strictly(tmp_path):
    site = tmp_path / "site"
    done = subprocess.run(
        [str(Path(sys.executable).parent / "mkdocs"), "build", "--strict", "--site-dir", str(site)],
        cwd=SOURCE_ROOT, capture_output=True, text=True, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )  # fmt: skip
    assert done.returncode == 0 and "WARNING" not in done.stderr, done.stderr[-3000:]
    cli = (site / "cli" / "index.html").read_text()
    commands = next(a for a in build_parser()._actions if a.dest == "command").choices
    assert all(f"comocavs {name}" in cli for name in commands)
    assert "--safety-threshold" in cli and "--resume" in cli
    api = (site / "api" / "index.html").read_text()
    assert "CoSimParallelEnv" in api and "GateEnvConfig" in api and "make_controller" in api
    envs = (site / "env-reference" / "index.html").read_text()
    assert all(f"comocavs/{kind}-v0" in envs for kind in ("Expert", "Gate", "Monolithic"))
    assert "ego_reference_path" in envs and "risky_lane" in envs and "lane0_ego_ring_phase" in envs
    assert (site / "reports" / "tables" / "index.html").is_file() and (site / "reports" / "suite.png").is_file()


def _examples() -> list[tuple[str, int, str]]:
    found = []
    for page in EXAMPLE_PAGES:
        for number, match in enumerate(PYTHON_BLOCK.finditer((SOURCE_ROOT / page).read_text())):
            found.append((page, number, match.group(1)))
    return found


@pytest.mark.sumo
@pytest.mark.parametrize(("page", "number", "code"), _examples(), ids=lambda v: str(v)[:20])
def test_the_examples_run_as_written(page, number, code, tmp_path):
    script = tmp_path / "example.py"
    script.write_text(code)
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{page} example {number}:\n{done.stderr[-3000:]}"
