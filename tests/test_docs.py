"""The documentation site builds with --strict (no broken link, reference or heading), its generated pages hold what
they promise, and the Python examples of the README and the quick-start and environment pages run as written."""

from __future__ import annotations

import html
import importlib.util
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from comocavs_sumo.base.display import display_available
from comocavs_sumo.base.paths import SOURCE_ROOT
from comocavs_sumo.cli.main import build_parser

EXAMPLE_PAGES = ("README.md", "docs/index.md", "docs/environments.md", "docs/learn-with-envs.md")
PYTHON_BLOCK = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site built with --strict (once per module)."""
    site = tmp_path_factory.mktemp("docs") / "site"
    done = subprocess.run(
        [str(Path(sys.executable).parent / "mkdocs"), "build", "--strict", "--site-dir", str(site)],
        cwd=SOURCE_ROOT, capture_output=True, text=True, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )  # fmt: skip
    assert done.returncode == 0 and "WARNING" not in done.stderr, done.stderr[-3000:]
    return site


def test_the_site_builds_strictly(site):
    cli = (site / "cli" / "index.html").read_text()
    commands = next(a for a in build_parser()._actions if a.dest == "command").choices
    assert all(f"comocavs {name}" in cli for name in commands)
    assert "--safety-threshold" in cli and "--resume" in cli
    api = (site / "api" / "index.html").read_text()
    assert "CoSimParallelEnv" in api and "GateEnvConfig" in api and "make_controller" in api
    fields = (site / "results-reference" / "index.html").read_text()  # every field of the result JSON, documented
    assert "per_seed[]" in fields and "shield_steering_replaced" in fields and "collisions_ci" in fields
    envs = (site / "env-reference" / "index.html").read_text()
    assert all(f"comocavs/{kind}-v0" in envs for kind in ("Expert", "Gate", "Monolithic"))
    assert "ego_reference_path" in envs and "risky_lane" in envs and "lane0_ego_ring_phase" in envs
    assert (site / "reports" / "tables" / "index.html").is_file() and (site / "reports" / "suite.png").is_file()
    suite = (site / "suite" / "index.html").read_text()  # its tables made from the committed suites by the hook
    assert "<!-- comocavs suite-report" not in suite and suite.count("speed ratio to rule-teacher, mean") == 2
    assert "<td>default</td>" in suite and "P(faster than sumo-lc2013)" in suite
    evaluation = (site / "evaluation" / "index.html").read_text()  # the seed-interval and report tables, generated
    assert "<!-- comocavs" not in evaluation and evaluation.count(">90</td>") == 1 and ">sumo-sl2015</td>" in evaluation
    assert not [page for page in site.rglob("*.html") if "<!-- comocavs" in page.read_text()]  # every hook replaced
    bench = json.loads((SOURCE_ROOT / "training" / "reports" / "bench.json").read_text())
    benchmark = (site / "benchmark" / "index.html").read_text()  # numbers in sentences, read from the report
    assert f"(<code>ratio_traci</code> {bench['ratio_traci']:.2f})" in benchmark
    assert f">{bench['cdgmp_step_ms']['default']['ms']['steering_preview']:.3f}</td>" in benchmark


def _hooks():
    spec = importlib.util.spec_from_file_location("docs_hooks", SOURCE_ROOT / "docs" / "hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    return hooks


def test_a_value_in_a_sentence_is_read_from_its_report():
    hooks = _hooks()
    path = "training/reports/baselines.json"
    runs = json.loads((SOURCE_ROOT / path).read_text())["results"]
    lc2013 = next(r for r in runs if r["controller"] == "sumo-lc2013")["summary"]["mean_speed"]
    page = f"LC2013 drives <!-- comocavs value {path} results.controller=sumo-lc2013.summary.mean_speed .3f --> m/s."
    assert hooks.fill_values(page) == f"LC2013 drives {lc2013:.3f} m/s."
    with pytest.raises(ValueError, match=re.escape("has no value 'results.controller=nobody.summary'")):
        hooks.report_value(path, "results.controller=nobody.summary")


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


def test_the_reliability_page_states_the_caps_the_code_enforces():
    """The caps of a config's counts are written out on the reliability page by hand: each as the code has it."""
    from comocavs_sumo.base.config import MAX_NESTING, MAX_SEED
    from comocavs_sumo.base.workers import MAX_WORKERS
    from comocavs_sumo.learning.imitation import MAX_EPISODE_STEPS, MAX_EPISODES_PER_ROUND, MAX_ROUNDS
    from comocavs_sumo.learning.training import MAX_EPOCHS, MAX_FRAMES, MAX_WIDTH

    page = (SOURCE_ROOT / "docs" / "reliability.md").read_text()
    (row,) = [line for line in page.splitlines() if line.startswith("| counts that cannot run")]
    stated = (
        f"`n_workers` above {MAX_WORKERS:,}",
        f"`ppo.frames_per_batch` above {MAX_FRAMES:,}",
        f"`fit.epochs` above {MAX_EPOCHS:,}",
        f"`features_dim` above {MAX_WIDTH:,}",
        f"`rounds` above {MAX_ROUNDS:,}",
        f"`episodes_per_round` above {MAX_EPISODES_PER_ROUND:,}",
        f"`episode_steps` above {MAX_EPISODE_STEPS:,}",
        f"0 to 2**{MAX_SEED.bit_length()} - 1",
        f"from 0 to {MAX_WORKERS}",
    )
    assert [phrase for phrase in stated if phrase not in row] == []
    assert MAX_SEED == 2 ** MAX_SEED.bit_length() - 1
    assert (
        f"| nesting deeper than {MAX_NESTING} levels | `config file FILE nests deeper than {MAX_NESTING} levels` |"
        in page
    )


BASH_BLOCK = re.compile(r"^```bash\n(.*?)^```", re.MULTILINE | re.DOTALL)


@pytest.mark.sumo
@pytest.mark.long
def test_the_own_controller_tutorial_runs_as_written(tmp_path):
    """The tutorial's controller, saved as it says, and each of its commands run as a user types them (the console
    script, in that folder): every command succeeds and the results carry the controller's name."""
    page = (SOURCE_ROOT / "docs" / "own-controller.md").read_text()
    (tmp_path / "lane_keeper.py").write_text(PYTHON_BLOCK.search(page).group(1))
    commands = [shlex.split(block) for block in BASH_BLOCK.findall(page)]
    assert [c[:2] for c in commands] == [["comocavs", "compare"], ["comocavs", "suite"], ["comocavs", "render"]]
    script = Path(sys.executable).parent / "comocavs"
    for command in commands:
        outputs = ["--json", "out.json"] if command[1] != "render" else []
        done = subprocess.run(
            [str(script), *command[1:], *outputs, "--no-progress"], cwd=tmp_path, capture_output=True, text=True
        )
        assert done.returncode == 0, f"{' '.join(command)}:\n{done.stderr[-3000:]}"
        assert "lane_keeper:LaneKeeper" in done.stdout
    assert (tmp_path / "keeper.gif").stat().st_size > 0
    error = re.search(r"^```text\n(.*?)\n```", page, re.MULTILINE | re.DOTALL).group(1)
    done = subprocess.run(
        [str(script), "evaluate", "--controller", "lane_keeper:LaneKeepr", "--seeds", "0", "--steps", "10"],
        cwd=tmp_path, capture_output=True, text=True,
    )  # fmt: skip
    assert done.returncode == 2 and done.stderr.strip() == error


def _run_page_commands(page: str, tmp_path: Path) -> tuple[list[list[str]], list[str], list[str]]:
    """Each ``bash`` block of a tutorial as a user types it (the console script, in an empty folder), in order: the
    commands, what each printed, and the page's quoted ``text`` blocks. Every command must succeed."""
    text = (SOURCE_ROOT / "docs" / page).read_text()
    commands = [shlex.split(block) for block in BASH_BLOCK.findall(text)]
    script = Path(sys.executable).parent / "comocavs"
    printed = []
    for command in commands:
        done = subprocess.run(
            [str(script), *command[1:], "--no-progress"], cwd=tmp_path, capture_output=True, text=True
        )
        assert done.returncode == 0, f"{' '.join(command)}:\n{done.stderr[-3000:]}"
        printed.append(done.stdout)
    return commands, printed, re.findall(r"^```text\n(.*?)\n```", text, re.MULTILINE | re.DOTALL)


NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


def _close(quoted: str, printed: str) -> bool:
    """The numbers a page quotes are those the command printed: the same count, each within 0.006 + 3 % (another CPU
    may move a float's last bits, and a lane decision with them)."""
    shown, got = ([float(x) for x in NUMBER.findall(text)] for text in (quoted, printed))
    return len(shown) == len(got) and all(abs(a - b) <= 0.006 + 0.03 * abs(b) for a, b in zip(shown, got, strict=True))


def _cells(line: str) -> list[str]:
    return re.split(r"\s{2,}", line.strip())


def _assert_quoted_table(quoted: str, printed: str, timings: tuple[str, ...] = ("steps/s",)) -> None:
    """A table a page quotes (columns left out as ``...``, rows left out as a ``...`` line) holds, in every column it
    shows but the timings, the numbers the command printed in that row and column."""
    header, *rows = [line for line in quoted.splitlines() if line.strip() != "..."]
    columns = _cells(header)
    lines = printed.splitlines()
    printed_header = next(_cells(line) for line in lines if all(c in _cells(line) for c in columns if c != "..."))
    for row in rows:
        cells = _cells(row)
        match = next(_cells(line) for line in lines if _cells(line)[0] == cells[0])
        for column, cell in zip(columns, cells, strict=True):
            if column not in ("...", *timings) and column != columns[0]:
                assert _close(cell, match[printed_header.index(column)]), (row, column, match)


def _collisions(summary: str) -> float:
    return float(re.search(r"collisions avg ([0-9.]+)", summary).group(1))


@pytest.mark.sumo
@pytest.mark.long
def test_the_first_evaluation_tutorial_runs_as_written(tmp_path):
    """Each command of the first tutorial as a user types it (the console script): it succeeds, writes what the page
    says, and prints the tables the page quotes, with the numbers it quotes (within what another CPU may move)."""
    commands, printed, quoted = _run_page_commands("first-evaluation.md", tmp_path)
    assert [c[:2] for c in commands] == [["comocavs", "evaluate"], ["comocavs", "compare"], ["comocavs", "render"]]
    *table, summary = quoted[0].splitlines()
    assert table[0] in printed[0].splitlines()
    _assert_quoted_table("\n".join(table), printed[0])
    label = summary.split(":")[0] + ":"
    assert _close(summary, next(line for line in printed[0].splitlines() if line.startswith(label)))
    _assert_quoted_table(quoted[1], printed[1])
    assert all((tmp_path / name).stat().st_size > 0 for name in ("first.json", "first.md", "first.gif"))


@pytest.mark.sumo
@pytest.mark.long
@pytest.mark.skipif(display_available() is not None, reason=f"its last command opens sumo-gui: {display_available()}")
def test_the_train_expert_tutorial_runs_as_written(tmp_path):
    """The expert tutorial's commands: the short training writes what the page lists, its expert still leaves the road
    where the shipped one does not (as the page says), and the render and sumo-gui runs succeed."""
    commands, printed, quoted = _run_page_commands("train-expert.md", tmp_path)
    assert [c[:2] for c in commands] == [
        ["comocavs", "train-expert"], ["comocavs", "evaluate"], ["comocavs", "evaluate"], ["comocavs", "render"],
        ["comocavs", "evaluate"],
    ]  # fmt: skip
    assert quoted[0].split(":")[0] in printed[0]
    out = tmp_path / "my_expert"
    assert all((out / name).is_file() for name in ("model.zip", "model.json", "TRAINING.md", "training_curve.png"))
    mine, shipped = (next(line for line in p.splitlines() if line.startswith("expert: ")) for p in printed[1:3])
    assert [line.split(" avg ")[0] for line in quoted[1].splitlines()] == ["expert: collisions"] * 2
    assert _collisions(mine) > 5 and _collisions(shipped) == 0
    assert _close(quoted[1].splitlines()[1], shipped)  # the shipped expert's line as the page quotes it
    assert (tmp_path / "my_expert.gif").stat().st_size > 0


@pytest.mark.sumo
@pytest.mark.long
def test_the_teach_stack_tutorial_runs_as_written(tmp_path):
    """The teaching tutorial's commands: the quick preset's two rounds print the lines the page explains and write
    the stack, and the comparison runs it beside its teacher and LC2013 with the header the page quotes."""
    commands, printed, quoted = _run_page_commands("teach-stack.md", tmp_path)
    assert [c[:2] for c in commands] == [["comocavs", "imitate"], ["comocavs", "compare"]]
    rounds = [line for line in printed[0].splitlines() if line.startswith("round ")]
    assert [line.split(",")[0] for line in rounds] == [line.split(",")[0] for line in quoted[0].splitlines()[:2]]
    assert all((tmp_path / "my_stack" / part / "model.zip").is_file() for part in
               ("expert_lane0", "expert_lane1", "gate_transformer_t1"))  # fmt: skip
    header = printed[1].splitlines()[0]
    assert all(part.strip() in header for part in quoted[1].splitlines()[0].split("...") if part.strip())
    rows = [line.split("  ")[0] for line in printed[1].splitlines()[1:4]]
    assert rows == ["cdgmp (transformer)", "rule-teacher", "sumo-lc2013"]


@pytest.mark.sumo
@pytest.mark.long
def test_the_own_traffic_guide_runs_as_written(tmp_path):
    """The guide's YAML, saved as it says, runs in compare and, beside a named scenario, in the suite, which names it
    by its file name and judges CDGMP's targets on it."""
    page = (SOURCE_ROOT / "docs" / "own-traffic.md").read_text()
    (tmp_path / "my_mix.yaml").write_text(re.search(r"^```yaml\n(.*?)^```", page, re.MULTILINE | re.DOTALL).group(1))
    commands, printed, _ = _run_page_commands("own-traffic.md", tmp_path)
    assert [c[:2] for c in commands] == [["comocavs", "compare"], ["comocavs", "suite"]]
    assert [line.split("  ")[0] for line in printed[0].splitlines()[1:4]] == [
        "cdgmp (transformer)", "rule-teacher", "sumo-lc2013"
    ]  # fmt: skip
    suite = json.loads((tmp_path / "my_suite.json").read_text())["scenarios"]
    assert list(suite) == ["dense", "my_mix"] and suite["my_mix"]["scenario"]["n_cavs"] == 10
    assert set(suite["my_mix"]["cdgmp_targets"]["cdgmp (transformer)"]) == {"collisions", "road_departures", "speed"}


def test_the_readme_quotes_the_committed_suite():
    """The README is read where no hook runs (a repository's front page): its suite table and the sentence against
    the teacher are checked against what ``comocavs suite-report`` makes of the committed report."""
    from comocavs_sumo.cli.suite import load_suite_json, suite_report

    readme = (SOURCE_ROOT / "README.md").read_text()
    data = load_suite_json(SOURCE_ROOT / "training" / "reports" / "suite.json")
    table = [line for line in readme.splitlines() if line.startswith("| ") and "[" in line and " | 0." in line]
    generated = suite_report(data, None, "mean_speed")
    assert table and all(line in generated for line in table)
    teacher = next(line for line in suite_report(data, "rule-teacher", None) if line.startswith("- cdgmp"))
    probability = teacher[teacher.index("= ") + 2 : teacher.index(", over")]
    text = " ".join(readme.split())
    assert f"P(cdgmp (transformer) > rule-teacher) = {probability}" in text
    # The headline: the speed ratio over the suite on both seed sets, the collisions, the corner's ratio.
    label = "cdgmp (transformer)"
    both = [data, load_suite_json(SOURCE_ROOT / "training" / "reports" / "suite_seeds6-11.json")]
    ratios = [next(row for row in suite_report(d, "sumo-lc2013", None) if row.startswith(f"| {label} |")) for d in both]
    assert (
        f"drives {ratios[0].split(' | ')[2]} x LC2013's speed" in text
        and f"; {ratios[1].split(' | ')[2]} on seeds 6-11" in text
    )
    runs = [run for d in both for cell in d["scenarios"].values() for run in cell["results"][label]["per_seed"]]
    corner = [run for d in both for run in d["scenarios"]["corner_dense_crawling"]["results"][label]["per_seed"]]
    collisions, in_corner = sum(r["collisions"] for r in runs), sum(r["collisions"] for r in corner)
    assert f"It has {collisions} collisions in {len(runs)} runs, {in_corner} of them in `corner_dense_crawling`" in text
    assert sum(r["road_departures"] for r in runs) == 0 and "and no road departure" in text
    corner_ratio = next(
        row for row in suite_report(data, "sumo-lc2013", None) if row.startswith("| corner_dense_crawling")
    )
    assert f"({float(corner_ratio.split(' | ')[1]):.2f}x LC2013)" in text


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SEEN_PAGES = ("", "own-controller/", "own-traffic/", "suite/", "reports/suite/", "cli/", "changelog/")
"""The home page and one page of each section of the navigation."""
PAGE_CHECK = """<script>
window.addEventListener('load', () => {
  const images = [...document.images];
  const root = document.documentElement;
  document.body.setAttribute('data-check', JSON.stringify({
    images: images.length,
    broken: images.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.getAttribute('src')),
    scroll_width: root.scrollWidth, width: root.clientWidth}));
});
</script>"""


def _seen_by_chromium(page: Path) -> dict:
    """What headless Chromium at 1,280 px finds on ``page`` once it has loaded: its images, those that did not load,
    and the page's width against the window's."""
    page.write_text(page.read_text().replace("</body>", PAGE_CHECK + "</body>"))
    done = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--window-size=1280,900",
         "--virtual-time-budget=10000", "--dump-dom", page.as_uri()],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    found = re.search(r'data-check="([^"]*)"', done.stdout)
    assert found, f"{page}: no check result ({done.returncode}): {done.stderr[-2000:]}"
    return json.loads(html.unescape(found.group(1)))


@pytest.mark.long
@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (`.ci/run` installs Debian's chromium)")
def test_the_site_renders_in_chromium(site, tmp_path):
    """As a user sees it: the home page and a page of each section render at 1,280 px, every image loads, and nothing
    is wider than the window. A page made to fail both checks shows that they can."""
    control = tmp_path / "control.html"
    control.write_text('<html><body><img src="missing.png"><div style="width:3000px">wide</div></body></html>')
    failing = _seen_by_chromium(control)
    assert failing["broken"] == ["missing.png"] and failing["scroll_width"] > failing["width"]
    seen = {name or "home": _seen_by_chromium(site / name / "index.html") for name in SEEN_PAGES}
    for name, found in seen.items():
        assert not found["broken"], f"{name}: images that did not load: {found['broken']}"
        assert found["scroll_width"] <= found["width"], f"{name}: {found['scroll_width']} px wide in {found['width']}"
    assert seen["home"]["images"] >= 2  # the ring GIF and the suite's chart
