"""MkDocs hooks: pages made from the project's own files at build time, so they never go stale.

- ``reports/*``: every file of ``training/reports/``, of its ``archive/`` and of ``held_out/`` (the committed report
  tables and their pictures; the archive holds the reports of stacks that no longer ship);
- ``trained-policies.md``: ``training/checkpoints/README.md``;
- ``cli.md``: every command and option of ``comocavs``, with its help, from the argparse parsers;
- in any page, a line of one of these forms, so that no number of a committed report is copied by hand:
  ``<!-- comocavs suite-report ARGS -->``: the tables ``comocavs suite-report ARGS`` prints;
  ``<!-- comocavs report-table FILE [N] -->``: the N-th (default: first) table of a committed Markdown report;
  ``<!-- comocavs report-section FILE [HEADING] -->``: its section under ``## HEADING`` (or all of it below its title);
  ``<!-- comocavs seed-intervals FILE.json N ... -->``: an evaluation's intervals with its first N seeds, for each N;
  ``<!-- comocavs policies DIR -->``: every policy under DIR, from its checkpoint's metadata;
  ``<!-- comocavs bench FILE.json [parts] -->``: what ``comocavs bench`` printed for a committed benchmark (``parts``:
  its cdgmp step's parts as a table);
  and inside a sentence, ``<!-- comocavs value FILE.json KEY [FORMAT] -->``: one value of a committed JSON report
  (``KEY`` a dotted path, in a list a position or ``field=value``; ``FORMAT`` a Python format spec such as ``.2f``);
- ``results-reference.md``: every field of an evaluation's JSON (each run's, the summary's, the top level's), from
  the result classes and their docstrings;
- ``env-reference.md``: every environment's observation (each field, its size and meaning), actions, reward terms
  (weights of the training YAML's top level, each term's docstring) and episode end, from the code and configs.
"""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]


def on_files(files: Files, config) -> Files:
    reports = ROOT / "training" / "reports"
    for path in sorted([*reports.glob("*"), *(reports / "archive").glob("*"), *(reports / "held_out").glob("*")]):
        if path.is_file():
            name = path.relative_to(reports).as_posix()
            files.append(
                File(f"reports/{name}", str(ROOT / "training"), config["site_dir"], config["use_directory_urls"])
            )
    files.append(
        File.generated(
            config,
            "trained-policies.md",  # its links to the documentation, as GitHub reads them, made the site's
            content=(ROOT / "training" / "checkpoints" / "README.md")
            .read_text()
            .replace("](../../docs/", "](")
            .replace("](../reports/", "](reports/"),
        )
    )
    files.append(File.generated(config, "cli.md", content=cli_reference()))
    files.append(File.generated(config, "env-reference.md", content=env_reference()))
    files.append(File.generated(config, "results-reference.md", content=results_reference()))
    return files


SUITE_REPORT = re.compile(r"^<!-- comocavs suite-report (.+?) -->$", re.MULTILINE)


REPORT_TABLE = re.compile(r"^<!-- comocavs report-table (\S+)(?: (\d+))? -->$", re.MULTILINE)
REPORT_SECTION = re.compile(r"^<!-- comocavs report-section (.+?) -->$", re.MULTILINE)
BENCH = re.compile(r"^<!-- comocavs bench (\S+)( parts)? -->$", re.MULTILINE)
POLICIES = re.compile(r"^<!-- comocavs policies (\S+) -->$", re.MULTILINE)
SEED_INTERVALS = re.compile(r"^<!-- comocavs seed-intervals (\S+)((?: \d+)+) -->$", re.MULTILINE)
VALUE = re.compile(r"<!-- comocavs value (.+?) -->")
MARKDOWN_TABLE = re.compile(r"^\|.*\|\n\|[-:| ]+\|\n(?:\|.*\|\n?)+", re.MULTILINE)


def on_page_markdown(markdown: str, page, config, files) -> str:
    markdown = SUITE_REPORT.sub(lambda match: suite_report_markdown(match.group(1)), markdown)
    markdown = REPORT_TABLE.sub(lambda match: report_table(match.group(1), int(match.group(2) or 1)), markdown)
    markdown = REPORT_SECTION.sub(lambda match: report_section(*shlex.split(match.group(1))), markdown)
    markdown = BENCH.sub(lambda match: bench_text(match.group(1), parts=bool(match.group(2))), markdown)
    markdown = POLICIES.sub(lambda match: policies_table(match.group(1)), markdown)
    markdown = fill_values(markdown)
    return SEED_INTERVALS.sub(
        lambda match: seed_intervals(match.group(1), [int(n) for n in match.group(2).split()]), markdown
    )


def bench_text(path: str, parts: bool = False) -> str:
    """A committed ``comocavs bench --json`` as the command prints it, or (``parts``) its cdgmp step's parts as a
    table."""
    import json

    from comocavs_sumo.evaluation.bench import bench_table
    from comocavs_sumo.evaluation.step_parts import cdgmp_step_table

    result = json.loads((ROOT / path).read_text())
    if parts:
        return cdgmp_step_table(result["cdgmp_step_ms"])
    return "```text\n" + bench_table(result) + "\n```"


def policies_table(folder: str) -> str:
    """One row per shipped policy, read from its ``model.json``: the policy, how it was made (PPO's transitions and
    the last iteration's mean episode return, or DAgger's rounds and samples), the seed, the wall time, the command."""
    import csv
    import json

    lines = [
        "| folder | policy | made by | seed | wall time | command |",
        "|---|---|---|---:|---:|---|",
    ]
    root = ROOT / folder
    for path in sorted(root.rglob("model.json")):
        meta = json.loads(path.read_text())
        kind = meta["kind"]
        policy = {
            "expert": f"expert, lane {meta.get('lane')}",
            "gate": f"gate, {meta.get('backbone')}, {meta.get('safety_threshold')} m",
            "monolithic": "monolithic",
        }[kind]
        if "imitation" in meta:
            taught = meta["imitation"]
            made = f"DAgger, {taught['round'] + 1} rounds, {taught['samples']:,} samples"
        else:
            made = f"PPO, {meta['num_timesteps']:,} transitions"
            curve = path.parent / "training_curve.csv"
            if curve.is_file():
                with curve.open() as rows:
                    last = list(csv.DictReader(rows))[-1]
                made += f", final return {float(last['ep_rew_mean']):.1f}"
        wall = f"{meta['wall_s']:,.0f} s" if meta.get("wall_s") is not None else "-"
        command = meta["command"].replace("|", "\\|")
        where = path.parent.relative_to(root).as_posix()
        lines.append(f"| `{where}/` | {policy} | {made} | {meta['seed']} | {wall} | `{command}` |")
    return "\n".join(lines)


def fill_values(markdown: str) -> str:
    """Every ``<!-- comocavs value ... -->`` of a page replaced by its value."""
    return VALUE.sub(lambda match: report_value(*shlex.split(match.group(1))), markdown)


def report_value(path: str, key: str, spec: str = "") -> str:
    """One value of a committed JSON report, formatted: a number in a sentence that is read, not copied. ``key`` is
    a dotted path (quoted where a key has a space); in a list, a part is a position (``3``) or ``field=value``, the
    item whose field has that value."""
    import json

    value = json.loads((ROOT / path).read_text())
    for part in key.split("."):
        try:
            if isinstance(value, list) and "=" in part:
                field, wanted = part.split("=", 1)
                value = next(item for item in value if str(item.get(field)) == wanted)
            else:
                value = value[int(part)] if isinstance(value, list) else value[part]
        except (KeyError, IndexError, ValueError, TypeError, StopIteration):
            raise ValueError(f"{path} has no value {key!r} (no {part!r})") from None
    return format(value, spec)


def report_table(path: str, number: int) -> str:
    """The ``number``-th Markdown table of a committed report (a page quotes it without copying a digit)."""
    tables = MARKDOWN_TABLE.findall((ROOT / path).read_text())
    if not 1 <= number <= len(tables):
        raise ValueError(f"{path} has {len(tables)} tables; table {number} asked for")
    return tables[number - 1].rstrip("\n")


def report_section(path: str, heading: str | None = None) -> str:
    """What a committed report says under ``## heading`` (tables and the statements computed with them), or all of
    it below its title; its own "Made by" line is left to the page, which names the command."""
    lines = (ROOT / path).read_text().splitlines()
    if heading is None:
        body = lines[1:] if lines and lines[0].startswith("# ") else lines
    else:
        if f"## {heading}" not in lines:
            raise ValueError(f"{path} has no section {heading!r}")
        start = lines.index(f"## {heading}") + 1
        end = next((i for i in range(start, len(lines)) if lines[i].startswith("## ")), len(lines))
        body = lines[start:end]
    return "\n".join(line for line in body if not line.startswith("Made by ")).strip("\n")


def seed_intervals(path: str, counts: list[int]) -> str:
    """How wide an evaluation's 95 % intervals are with its first N seeds, for each N: over the runs (a run is a
    (policy, seed) pair), and over the seeds (each seed's mean over the variant's policies: they drive the same
    traffic on a seed, so this counts the traffic's draws, not the runs)."""
    import json
    from statistics import mean

    from comocavs_sumo.evaluation.statistics import mean_interval

    runs = json.loads((ROOT / path).read_text())["per_seed"]
    seeds = sorted({run["seed"] for run in runs})
    lines = [
        "| seeds | runs | collisions avg [95 % CI] | width | mean speed (m/s) [95 % CI] | width | by seed: mean speed "
        "[95 % CI] | width |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for n in counts:
        if n > len(seeds):
            raise ValueError(f"{path} has {len(seeds)} seeds; {n} asked for")
        chosen = [run for run in runs if run["seed"] in set(seeds[:n])]
        collisions = mean_interval([run["collisions"] for run in chosen])
        speed = mean_interval([run["mean_speed"] for run in chosen])
        per_seed = mean_interval([mean(r["mean_speed"] for r in chosen if r["seed"] == s) for s in seeds[:n]])
        cells = [f"{collisions.text(2)} | {collisions.high - collisions.low:.2f}"]
        cells += [f"{i.text(3)} | {i.high - i.low:.3f}" for i in (speed, per_seed)]
        lines.append(f"| {n} | {len(chosen)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def suite_report_markdown(arguments: str) -> str:
    """What ``comocavs suite-report ARGUMENTS`` prints, its paths relative to the repository."""
    from comocavs_sumo.cli.main import build_parser
    from comocavs_sumo.cli.suite import load_suite_json, suite_report

    args = build_parser().parse_args(["suite-report", *shlex.split(arguments)])
    return "\n".join(suite_report(load_suite_json(ROOT / args.suite), args.against, args.intervals))


def cli_reference() -> str:
    """The ``--help`` of every command as Markdown: its description, then a table of its options."""
    from comocavs_sumo.base.paths import DATA_ROOT
    from comocavs_sumo.cli.main import build_parser

    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    helps = {choice.dest: choice.help for choice in sub._choices_actions}
    lines = [
        "# Command line",
        "",
        "Every command of `comocavs` and its options, generated from the parsers (`comocavs COMMAND --help` prints "
        "the same). Paths of the project's data are shown relative to the repository (or the installed package's "
        "`data/` folder).",
        "",
    ]
    for name, command in sub.choices.items():
        lines += [
            f"## `comocavs {name}`",
            "",
            (helps.get(name) or "").rstrip(".") + ".",
            "",
            "```text",
            command.format_usage().strip(),
            "```",
            "",
            "| option | help |",
            "|---|---|",
        ]
        formatter = command._get_formatter()
        for action in command._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            flags = ", ".join(f"`{s}`" for s in action.option_strings) or f"`{action.metavar or action.dest}`"
            text = formatter._expand_help(action) if action.help else ""
            text = text.replace(f"{DATA_ROOT}/", "").replace("|", "\\|").replace("\n", " ")
            lines.append(f"| {flags} | {text} |")
        lines.append("")
    return "\n".join(lines)


ACTIONS = {
    "expert": "`Box(-1, 1, (2,))`: speed, mapped linearly onto [`cav.v_min`, `cav.v_max`], and steering, onto "
    "[-`cav.steer_max`, `cav.steer_max`]; the bicycle model then applies the acceleration and steering-rate limits",
    "gate": "`Discrete(2)`: the CAV's target lane (0 left, 1 right); that lane's expert drives, behind the shield as "
    "the config says",
    "monolithic": "`Box(-1, 1, (2,))`: speed and steering as for an expert, behind the shield's speed caps",
}


def env_reference() -> str:
    """Observation, action, reward and episode tables of each environment kind."""
    import dataclasses

    import griffe

    from comocavs_sumo import ENV_IDS
    from comocavs_sumo.base.paths import TRAINING_CONFIG_DIR
    from comocavs_sumo.envs.monolithic_env import LANE_CHOICE_TERMS
    from comocavs_sumo.envs.observations import FIELD_MEANINGS, NEIGHBOUR_FIELD_MEANINGS
    from comocavs_sumo.learning.kinds import load_config, policy_kind

    rewards_module = griffe.load("comocavs_sumo.envs.rewards", search_paths=[str(ROOT)])
    ids = {kind: env_id for env_id, kind in ENV_IDS.items()}
    lines = [
        "# Environment reference",
        "",
        "Generated from the code and the training YAMLs' top level (the paper's settings; presets override them). "
        "Each kind is a multi-agent env (every CAV an agent of one shared policy), a PettingZoo `ParallelEnv` "
        "(`comocavs_sumo.parallel_env(kind)`) and a gymnasium id (CAV 0 follows the actions); see "
        "[Environments](environments.md).",
        "",
    ]
    for kind in ("expert", "gate", "monolithic"):
        cfg = load_config(kind, TRAINING_CONFIG_DIR / f"{kind}.yaml")
        schema = policy_kind(kind).schema(cfg)
        env = cfg.env
        lines += [f"## {kind}", "", f"`gym.make(\"{ids[kind]}\")`, `comocavs_sumo.parallel_env(\"{kind}\")`; "
                  f"config `training/configs/{kind}.yaml` (`env:`).", "",
                  f"**Observation**: `Box` of {sum(schema.values())} floats, in this order:", "",
                  "| field | size | meaning |", "|---|---:|---|"]  # fmt: skip
        for name, size in schema.items():
            base = name.split("_", 1)[1] if name.startswith(("lane0_", "lane1_", "gate_")) else name
            where = {"lane0": " (towards lane 0)", "lane1": " (towards lane 1)", "gate": " (the gate's)"}.get(
                name.split("_", 1)[0], ""
            )
            lines.append(f"| `{name}` | {size} | {FIELD_MEANINGS.get(base, '')}{where} |")
        lines += ["", "Per neighbour: " + "; ".join(f"`{k}`: {v}" for k, v in NEIGHBOUR_FIELD_MEANINGS.items())
                  + ".", "", f"**Action**: {ACTIONS[kind]}.", "", "**Reward**: the sum of these terms "
                  "(each one is also in the step's info as `reward_terms/<term>`):", "", "| term | weight | what |",
                  "|---|---:|---|"]  # fmt: skip
        tables = [("ExpertRewardWeights" if kind != "gate" else "GateRewardWeights", env.rewards, None)]
        if kind == "monolithic":
            tables.append(("GateRewardWeights", env.lane_rewards, LANE_CHOICE_TERMS))
        for class_name, weights, only in tables:
            members = rewards_module[class_name].members
            for f in dataclasses.fields(weights):
                if only is not None and f.name not in only:
                    continue
                doc = members[f.name].docstring.value.replace("\n", " ") if members[f.name].docstring else ""
                lines.append(f"| `{f.name}` | {getattr(weights, f.name)} | {doc} |")
        lines += ["", f"**Episode**: every agent is truncated after `max_steps` = {env.max_steps} steps; the "
                  f"scenario is re-drawn every `resample_every` = {env.resample_every} steps. A CAV that collides or "
                  "leaves the road earns the penalty and is re-spawned at a free place (info `respawned`), never "
                  "terminated.", ""]  # fmt: skip
    return "\n".join(lines)


SUMMARY_MEANINGS = {
    "collisions_avg": "collisions per run: the mean of the runs' `collisions`",
    "collisions_std": "the population standard deviation (numpy `ddof=0`) of the runs' `collisions`",
    "collisions_best": "the fewest `collisions` of a run",
    "min_gap": "the smallest `min_gap` of the runs (m; null if none was measurable)",
    "lane_changes_per_cav_per_min": "the runs' mean `lane_changes` per CAV and minute of simulated time",
    "regime_share": "where the CAV time goes, over all runs: the share of each regime (`changing_lanes`, "
    "`shield_capped`, `following`, `free_road`: per CAV and step the first that applies); the shares sum to 1",
    "regime_speed": "the mean CAV speed (m/s) in each regime over all runs, weighted by its time (null where it "
    "never occurred)",
    "runs": "the number of runs (seeds, or (policy, seed) pairs where a variant is several policies)",
    "collision_free_share": "the share of runs with no collision",
    "collisions_ci": "the 95 % stratified bootstrap interval [low, high] of `collisions_avg` over the runs "
    "(rliable's definition; [Evaluation](evaluation.md#intervals-probabilities-of-improvement-training-seeds))",
    "mean_speed_ci": "the same interval of `mean_speed`",
}
TOP_LEVEL_MEANINGS = {
    "version": "the package version that wrote it",
    "controller": "who drove the CAVs (`--controller`)",
    "backbone": "the gate's backbone, for CDGMP (null otherwise)",
    "steps": "simulation steps per seed",
    "seeds": "the scenario seeds",
    "scenario": "the whole scenario config the runs used (`training/configs/scenario.yaml`'s keys)",
    "lateral_resolution_used": "SUMO's sublane resolution (m) the run used, null where sublanes were off",
    "policies": "the policy files of a variant of several policies (one per training seed); each run's `policy` "
    "names one",
    "per_seed": "one object per run, below",
    "summary": "over all runs, below",
}


def _attribute_docs(module: str, class_name: str) -> dict[str, str]:
    """Each attribute's docstring as Markdown: Sphinx's roles and double backticks made plain code, and a module
    constant it names followed by its value."""
    import importlib

    import griffe

    values = vars(importlib.import_module(module))
    members = griffe.load(module, search_paths=[str(ROOT)])[class_name].members
    docs = {}
    for name, member in members.items():
        if member.docstring:
            text = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", " ".join(member.docstring.value.split())).replace("``", "`")
            docs[name] = re.sub(
                r"(?<!`)\b([A-Z][A-Z_]{3,})\b(?!`)",
                lambda m: f"`{m.group(1)}` ({values[m.group(1)]})" if m.group(1) in values else m.group(1),
                text,
            )
    return docs


def results_reference() -> str:
    """The fields of ``evaluate --json`` (and of every result inside ``compare``'s, ``suite``'s and ``tables``'s
    JSON): made from a result as the code writes it, each field with its docstring or meaning, so a field that the
    code adds and nobody documents fails the site's build."""
    import dataclasses

    from comocavs_sumo.base.config import ScenarioConfig
    from comocavs_sumo.evaluation.metrics import REGIMES, SeedResult
    from comocavs_sumo.evaluation.results import EvaluationResult

    run = SeedResult(
        seed=0, steps=10, regime_share=dict.fromkeys(REGIMES, 0.25), regime_speed=dict.fromkeys(REGIMES, 1.0)
    )
    marks = {"contract_mismatches": ["-"], "controller_overrides": ["-"], "rerun_seeds": [0], "failed_seeds": [1]}
    result = EvaluationResult("rule", None, 10, [0], ScenarioConfig(), None, per_seed=[run], stack="taught", **marks)
    data = result.to_dict()
    seed_docs = _attribute_docs("comocavs_sumo.evaluation.metrics", "SeedResult")
    result_docs = _attribute_docs("comocavs_sumo.evaluation.results", "EvaluationResult")
    result_docs["allowed_contract_mismatches"] = result_docs["contract_mismatches"]
    lines = [
        "# Result JSON reference",
        "",
        "Every field of `comocavs evaluate --json` (`compare`, `suite` and `tables` hold one such result per "
        "controller and scenario), generated from the code that writes it. Lab units: metres, seconds, m/s. How the "
        "protocol and the intervals are defined: [Evaluation](evaluation.md).",
        "",
        "## Top level",
        "",
        "| field | meaning |",
        "|---|---|",
    ]
    undocumented = []
    for key in data:
        meaning = TOP_LEVEL_MEANINGS.get(key) or result_docs.get(key)
        undocumented += [] if meaning else [key]
        lines.append(f"| `{key}` | {meaning} |")
    lines += ["", "## `per_seed[]`: one run", "", "| field | type | meaning |", "|---|---|---|"]
    for f in dataclasses.fields(SeedResult):
        meaning = seed_docs.get(f.name)
        undocumented += [] if meaning else [f"per_seed.{f.name}"]
        kind = str(f.type).replace(" | None", " or null").replace("|", "or")
        lines.append(f"| `{f.name}` | `{kind}` | {meaning} |")
    lines += ["", "## `summary`: over all runs", "", "| field | meaning |", "|---|---|"]
    for key in data["summary"]:
        base = key.removesuffix("_avg")
        if key in SUMMARY_MEANINGS:
            meaning = SUMMARY_MEANINGS[key]
        elif base in seed_docs:
            meaning = f"the mean over the runs of `per_seed[].{base}`"
        else:
            meaning = None
            undocumented.append(f"summary.{key}")
        lines.append(f"| `{key}` | {meaning} |")
    if undocumented:
        raise ValueError(f"result fields without a meaning: {', '.join(undocumented)}")
    return "\n".join(lines) + "\n"
