"""The paper's two result tables (collisions by gate backbone, and by safety threshold), re-measured.

Every row runs the paper's protocol (``evaluate``: the same seeds, 2,000 steps each, the default
scenario). Each table also gets the baselines (the rule driver, SUMO's LC2013 and SL2015, the
monolithic policy), columns for speed and lane-change rate, and the paper's own numbers beside
ours. Three families of gates have rows: the paper's setting (as the paper trained them, beside its numbers), this
project's (the taught stack CDGMP runs by default) and v1 (the PPO gates of earlier releases, ``--stack v1``). Each
distinct controller runs once; a family's Transformer gate at its backbone threshold appears in both tables.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from comocavs_sumo.base.config import ScenarioConfig
from comocavs_sumo.base.errors import ComocavsError
from comocavs_sumo.base.paths import MAP_PATH, SUMO_NET_DIR
from comocavs_sumo.control.base import ControllerOptions
from comocavs_sumo.evaluation.results import EvaluationResult
from comocavs_sumo.evaluation.runner import EvaluationBatch
from comocavs_sumo.evaluation.statistics import Interval, improvement_probability, improvement_statement
from comocavs_sumo.learning.checkpoints import CHECKPOINT_DIR, monolithic_checkpoint
from comocavs_sumo.learning.seeds import (
    GATE_FAMILY,
    MODEL_FILE,
    PAPER_GATE_FAMILY,
    gate_dir,
    policy_files,
    seed_children,
    seed_folders,
)
from comocavs_sumo.learning.stacks import DEFAULT_THRESHOLD, TAUGHT_DIR, TAUGHT_NO_SHIELD_DIR

PAPER_BY_BACKBONE: dict[str, tuple[float, float, int]] = {
    "transformer": (6.67, 1.64, 2),
    "lstm": (7.17, 2.32, 5),
    "mlp": (8.17, 2.32, 6),
}
"""The paper's Table "Collisions over backbone networks": (avg, std, best) per 2,000 steps, 6 seeds."""
PAPER_BY_THRESHOLD: dict[float, tuple[float, float, int]] = {
    2.0: (6.67, 1.64, 2),
    1.5: (5.83, 3.31, 1),
    1.0: (2.67, 3.20, 0),
    0.5: (5.5, 1.52, 3),
}
"""The paper's Table "Collisions over safety thresholds" (Transformer gate)."""
PAPER_BACKBONE_THRESHOLD = 2.0
"""The paper's backbone table repeats the Transformer numbers of its 2.0 m row: it compared the backbones at 2.0 m."""
TRAINING_SEEDS = "0-2"
"""The training seeds (as ``--seeds`` takes them) of every gate the tables read as a folder of seeds."""
BASELINES = (
    "rule",
    "rule-shield",
    "rule-teacher",
    "rule-lc2013",
    "sumo-lc2013",
    "sumo-lc2013-tuned",
    "sumo-sl2015",
    "monolithic",
)


@dataclass(frozen=True)
class GateSetting:
    """One family of shipped gates, all trained the same way; each table shows the rows of every family."""

    name: str
    family: str
    """Checkpoint folder prefix (``<family>_<backbone>_t<threshold>/``)."""
    preset: str
    """The ``train-gate --preset`` (or ``imitate --preset``) that makes them."""
    backbone_threshold: float
    """The safety threshold at which this family's backbones are compared."""
    key: str
    """Prefix of its keys in :attr:`Tables.results`."""
    with_paper_numbers: bool
    """Whether the paper's own numbers stand beside its rows where the paper has a row of that backbone and
    threshold (any threshold for a taught family's backbone rows); they belong to the shield-off families only: the
    paper ran without a shield."""
    required: bool
    """Whether ``tables`` refuses to run without every gate of the family; an optional family's missing gates
    are rows that name the command that trains them (the paper setting's take about 30 min each)."""
    thresholds: tuple[float, ...] = tuple(PAPER_BY_THRESHOLD)
    """The rows of the threshold table (the Transformer gate at each)."""
    seeds_dir: str | None = None
    """For a taught family: the folder whose ``seed<S>/`` folders hold its gates, each beside its experts (what
    ``imitate --seeds`` writes); None: ``<family>_<backbone>_t<threshold>/`` itself (a run or a folder of seeds)."""
    backbone_seeds: str | None = None
    """For a PPO family whose backbone rows are trained with several seeds: their ``train-gate --seeds`` (each such
    gate a folder of ``seed<S>/`` folders); None: one run each."""

    @property
    def taught(self) -> bool:
        """A taught gate imitates the teacher's lanes: the safety threshold, a term of the PPO reward only, does not
        shape it, so the paper's row of its backbone at any threshold is a fair neighbour for its backbone rows."""
        return self.seeds_dir is not None

    def folder(self, root: Path, backbone: str, threshold: float) -> Path:
        """Where the gate's files are (named in the errors and in the command that trains it)."""
        name = gate_dir(backbone, threshold, self.family)
        return Path(root) / (name if self.seeds_dir is None else f"{self.seeds_dir}/seed<S>/{name}")

    def gate_files(self, root: Path, backbone: str, threshold: float) -> list[Path]:
        """The gate's policy files, one per training seed; empty when it is not trained."""
        name = gate_dir(backbone, threshold, self.family)
        if self.seeds_dir is not None:
            seeds = seed_children(Path(root) / self.seeds_dir)
            return [seed / name / MODEL_FILE for seed in seeds if (seed / name / MODEL_FILE).is_file()]
        folder = self.folder(root, backbone, threshold)
        return policy_files([folder]) if (folder / MODEL_FILE).is_file() or seed_folders(folder) else []

    def train_command(self, root: Path, backbone: str, threshold: float) -> str:
        """The command that trains the gate into ``root``, the checkpoints folder the tables read (shown as
        ``training/checkpoints``, as typed in the project's folder, when it is the default)."""
        shown = Path("training/checkpoints") if Path(root) == CHECKPOINT_DIR else Path(root)
        out = self.folder(shown, backbone, threshold)
        if self.seeds_dir is None:
            several = self.backbone_seeds is not None and threshold == self.backbone_threshold
            seeds = f" --seeds {self.backbone_seeds}" if several else ""
            return (
                f"comocavs train-gate --backbone {backbone} --safety-threshold {threshold:g} --preset {self.preset}"
                f"{seeds} --out {out}"
            )
        out = shown / self.seeds_dir
        if backbone == "transformer":  # the run that teaches the experts too
            return f"comocavs imitate --preset {self.preset} --seeds {TRAINING_SEEDS} --out {out}"
        return (
            f"comocavs imitate --preset {self.preset} --backbone {backbone} --experts {out} --seeds {TRAINING_SEEDS} "
            f"--out {out}"
        )


PAPER_SETTING = GateSetting(
    "paper setting",
    PAPER_GATE_FAMILY,
    "paper",
    PAPER_BACKBONE_THRESHOLD,
    "cdgmp-paper",
    True,
    required=False,
    backbone_seeds=TRAINING_SEEDS,
)
"""The paper's hyper-parameters and reward table, shield off, backbones at 2.0 m (as the paper ran them), three
training seeds each (``paper_<backbone>_t2/seed<S>/``); the other thresholds one seed each."""
THIS_PROJECT = GateSetting(
    "this project",
    GATE_FAMILY,
    "preview_teacher",
    DEFAULT_THRESHOLD,
    "cdgmp",
    False,
    required=True,
    thresholds=(DEFAULT_THRESHOLD,),
    seeds_dir=TAUGHT_DIR,
)
"""The gates CDGMP runs by default (the taught stack), three training seeds each beside that seed's experts, shield
on. A taught gate imitates the teacher's lanes: the safety threshold is a term of the PPO reward only, so the family
has one threshold."""
THIS_PROJECT_NO_SHIELD = GateSetting(
    "this project, shield off",
    GATE_FAMILY,
    "no_shield",
    DEFAULT_THRESHOLD,
    "cdgmp-no-shield",
    True,
    required=False,
    thresholds=(DEFAULT_THRESHOLD,),
    seeds_dir=TAUGHT_NO_SHIELD_DIR,
)
"""The taught stack made to drive without its shield, as the paper's CDGMP does (``imitate --preset no_shield``):
the paper's number stands beside its threshold row, which is at one of the paper's thresholds."""
V1 = GateSetting("v1", GATE_FAMILY, "fast", DEFAULT_THRESHOLD, "cdgmp-v1", False, required=True)
"""The PPO-trained gates of earlier releases (``--stack v1``): shield on, the ``fast`` preset."""
SETTINGS = (PAPER_SETTING, THIS_PROJECT, THIS_PROJECT_NO_SHIELD, V1)


@dataclass(frozen=True)
class TableRow:
    label: str
    """What the row shows (a backbone, a threshold or a baseline's name)."""
    key: str
    """Which evaluation it shows (a key of :attr:`Tables.results`)."""
    setting: str
    """The :class:`GateSetting` name of a gate's row, "baseline" otherwise."""
    paper: tuple[float, float, int] | None = None
    paper_row: str | None = None
    """Which of the paper's rows :attr:`paper` is (its backbone and threshold)."""
    missing: str | None = None
    """For a gate not trained yet (of an optional family): the command that trains it; the row has no results."""


@dataclass
class Tables:
    seeds: list[int]
    steps: int
    results: dict[str, EvaluationResult]
    by_backbone: list[TableRow]
    by_threshold: list[TableRow]

    def to_dict(self) -> dict[str, Any]:
        def rows(table: list[TableRow]) -> list[dict[str, Any]]:
            return [
                {
                    "label": r.label,
                    "key": r.key,
                    "setting": r.setting,
                    "paper": list(r.paper) if r.paper else None,
                    "paper_row": r.paper_row,
                    "summary": None if r.missing else self.results[r.key].summary(),
                    **({"missing": r.missing} if r.missing else {}),
                }
                for r in table
            ]

        ranking = {}
        for setting in SETTINGS:
            pairs = backbone_ranking(self, setting)
            if pairs is not None:
                ranking[setting.name] = [
                    {"x": x, "y": y, "p_more_collisions": p.to_dict(), "supports_x_fewer": p.high < 0.5}
                    for x, y, p in pairs
                ]
        return {
            "seeds": self.seeds,
            "steps": self.steps,
            "by_backbone": rows(self.by_backbone),
            "by_threshold": rows(self.by_threshold),
            "paper_backbone_ranking": ranking,
            "against_paper": [c.to_dict() for c in against_paper(self)],
            "results": {k: r.to_dict() for k, r in self.results.items()},
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Tables:
        """Rebuild the tables from their JSON (to re-draw or re-write them without re-running)."""

        def rows(table: list[dict[str, Any]]) -> list[TableRow]:
            return [
                TableRow(
                    r["label"],
                    r["key"],
                    r["setting"],
                    tuple(r["paper"]) if r["paper"] else None,  # type: ignore[arg-type]
                    r["paper_row"],
                    r.get("missing"),
                )
                for r in table
            ]

        return cls(
            list(data["seeds"]),
            data["steps"],
            {k: EvaluationResult.from_dict(r) for k, r in data["results"].items()},
            rows(data["by_backbone"]),
            rows(data["by_threshold"]),
        )


def gate_key(setting: GateSetting, backbone: str, threshold: float) -> str:
    return f"{setting.key}/{backbone}/t{threshold:g}"


def _rows_of(setting: GateSetting) -> tuple[list[tuple[str, float]], list[tuple[str, float]]]:
    """(backbone, threshold) of a setting's rows in the backbone table and in the threshold table."""
    return [(b, setting.backbone_threshold) for b in PAPER_BY_BACKBONE], [
        ("transformer", t) for t in setting.thresholds
    ]


@dataclass(frozen=True)
class TableGate:
    """One gate of the tables: its family, backbone and threshold, and its policy files (none: not trained)."""

    setting: GateSetting
    backbone: str
    threshold: float
    files: list[Path]


def table_gates(checkpoints_dir: Path | None) -> dict[str, TableGate]:
    """Every gate the two tables need, each once, by key."""
    out = {}
    for setting in SETTINGS:
        by_backbone, by_threshold = _rows_of(setting)
        for backbone, threshold in by_backbone + by_threshold:
            files = setting.gate_files(_root(checkpoints_dir), backbone, threshold)
            out[gate_key(setting, backbone, threshold)] = TableGate(setting, backbone, threshold, files)
    return out


def training_runs(checkpoints_dir: Path | None = None) -> dict[str, dict[str, Path]]:
    """The PPO-trained gates' folders (with their TensorBoard logs), grouped as in the tables, a group per setting
    (a taught gate has no reward curve), a line per training seed of a gate trained with several."""
    gates = table_gates(checkpoints_dir)

    def runs(label: str, key: str) -> dict[str, Path]:
        files = gates[key].files
        if len(files) == 1:
            return {label: files[0].parent}
        return {f"{label}, {file.parent.name}": file.parent for file in files}

    groups = {}
    for setting in (s for s in SETTINGS if s.seeds_dir is None):
        by_backbone, by_threshold = _rows_of(setting)
        groups[f"{setting.name}: by gate backbone ({setting.backbone_threshold:g} m)"] = {
            name: folder for b, t in by_backbone for name, folder in runs(b, gate_key(setting, b, t)).items()
        }
        groups[f"{setting.name}: by safety threshold (Transformer gate)"] = {
            name: folder for b, t in by_threshold for name, folder in runs(f"{t:g} m", gate_key(setting, b, t)).items()
        }
    return groups


def check_table_checkpoints(checkpoints_dir: Path | None = None) -> None:
    """Fail before any run when a gate or the monolithic policy is missing, naming the commands that make them."""
    missing = [
        f"{g.setting.folder(_root(checkpoints_dir), g.backbone, g.threshold)} "
        f"({g.setting.train_command(_root(checkpoints_dir), g.backbone, g.threshold)})"
        for g in table_gates(checkpoints_dir).values()
        if g.setting.required and not g.files
    ]
    mono = monolithic_checkpoint(_root(checkpoints_dir))
    if not mono.is_file():
        missing.append(f"{mono} (comocavs train-monolithic)")
    if missing:
        raise ComocavsError("the tables need checkpoints that are missing: " + "; ".join(missing))


def _root(checkpoints_dir: Path | None) -> Path:
    """The folder the policies are read from: ``training/checkpoints`` unless ``--checkpoints`` names another."""
    return CHECKPOINT_DIR if checkpoints_dir is None else Path(checkpoints_dir)


def _paper_row(
    setting: GateSetting, by_threshold: bool, backbone: str, threshold: float
) -> tuple[tuple[float, float, int], str] | None:
    """The paper's row beside a gate's row, and which row it is ("backbone, T m"), if the setting shows the paper's
    numbers and the paper has one: its backbone table is at 2 m, which stands beside a taught gate's backbone row at
    any threshold (it has no threshold term)."""
    if not setting.with_paper_numbers:
        return None
    if by_threshold:
        numbers = PAPER_BY_THRESHOLD.get(threshold)
        return (numbers, f"{backbone}, {threshold:g} m") if numbers else None
    if threshold == PAPER_BACKBONE_THRESHOLD or setting.taught:
        return PAPER_BY_BACKBONE[backbone], f"{backbone}, {PAPER_BACKBONE_THRESHOLD:g} m"
    return None


def _table_rows(by_threshold: bool, gates: dict[str, TableGate], root: Path) -> list[TableRow]:
    """One table's rows: each setting's gates (the paper's numbers beside the shield-off families' rows at its
    thresholds), then the baselines."""
    rows = []
    for setting in SETTINGS:
        for backbone, threshold in _rows_of(setting)[by_threshold]:
            paper = _paper_row(setting, by_threshold, backbone, threshold)
            label = f"CDGMP, threshold {threshold:g} m" if by_threshold else f"CDGMP, {backbone} gate, {threshold:g} m"
            key = gate_key(setting, backbone, threshold)
            rows.append(
                TableRow(
                    label,
                    key,
                    setting.name,
                    paper[0] if paper else None,
                    paper[1] if paper else None,
                    None if gates[key].files else setting.train_command(root, backbone, threshold),
                )
            )
    return rows + [TableRow(name, name, "baseline") for name in BASELINES]


def make_tables(
    cfg: ScenarioConfig,
    seeds: Sequence[int],
    steps: int,
    workers: int = 1,
    checkpoints_dir: Path | None = None,
    net_dir: Path = SUMO_NET_DIR,
    map_path: Path = MAP_PATH,
    progress: bool = True,
    announce: Callable[[str], None] | None = None,
    ray: bool = False,
) -> Tables:
    """Evaluate every gate of the two tables and the baselines on the same seeds (all at once with ``ray``, see
    :class:`~comocavs_sumo.evaluation.runner.EvaluationBatch`)."""
    check_table_checkpoints(checkpoints_dir)
    gates = table_gates(checkpoints_dir)
    runs: dict[str, tuple[str, list[ControllerOptions]]] = {
        key: ("cdgmp", [ControllerOptions(checkpoint=file) for file in gate.files])
        for key, gate in gates.items()
        if gate.files
    }  # a gate trained with several seeds is one variant: a run per (training seed, seed)
    for name in BASELINES:
        options = (
            ControllerOptions(checkpoint=str(monolithic_checkpoint(_root(checkpoints_dir))))
            if name == "monolithic"
            else ControllerOptions()
        )
        runs[name] = (name, [options])
    batch = EvaluationBatch(workers, ray, progress)
    for key, (name, variants) in runs.items():
        if announce is not None:
            announce(key)
        batch.add_policies(key, name, cfg, seeds, steps, variants, net_dir, map_path)
    results = batch.complete_results("the tables")
    root = _root(checkpoints_dir)
    return Tables(
        [int(s) for s in seeds], steps, results, _table_rows(False, gates, root), _table_rows(True, gates, root)
    )


TABLE_COLUMNS = (
    "",
    "setting",
    "collisions avg [95 % CI]",
    "std",
    "best",
    "paper avg / std / best",
    "runs without collision",
    "CAV-CAV",
    "CAV-slow",
    "road dep.",
    "mean speed (m/s) [95 % CI]",
    "lane changes /CAV/min",
    "decide (ms/step)",
)


def _markdown_table(tables: Tables, rows: list[TableRow]) -> list[str]:
    lines = [
        "| " + " | ".join(TABLE_COLUMNS) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(TABLE_COLUMNS))) + "|",
    ]
    for row in rows:
        paper = f"{row.paper[0]:.2f} / {row.paper[1]:.2f} / {row.paper[2]}" if row.paper else "-"
        if row.missing:
            cells = [row.label, row.setting, f"not trained yet: `{row.missing}`", "", "", paper]
            lines.append("| " + " | ".join(cells + [""] * (len(TABLE_COLUMNS) - len(cells))) + " |")
            continue
        result = tables.results[row.key]
        s = result.summary()
        seeds = f" ({len(result.policies)} training seeds)" if result.policies else ""
        lines.append(
            "| "
            + " | ".join(
                (
                    row.label + seeds,
                    row.setting,
                    result.collisions_interval().text(2),
                    f"{s['collisions_std']:.2f}",
                    str(s["collisions_best"]),
                    paper,
                    f"{100 * s['collision_free_share']:.0f} %",
                    f"{s['cav_cav_avg']:.2f}",
                    f"{s['cav_slow_avg']:.2f}",
                    f"{s['road_departures_avg']:.2f}",
                    result.speed_interval().text(3),
                    f"{s['lane_changes_per_cav_per_min']:.2f}",
                    f"{s['decide_ms']:.2f}",
                )
            )
            + " |"
        )
    return lines


PAPER_BACKBONE_RANKING = ("transformer", "lstm", "mlp")
"""The paper's backbones from the fewest collisions to the most."""


def ranking_probabilities(results: Sequence[EvaluationResult]) -> list[tuple[str, str, Interval]]:
    """For each neighbouring pair (X, Y) of the paper's ranking, P(a run of X's gate has more collisions than a run
    of Y's), from the results of the Transformer, LSTM and MLP gates (in that order)."""
    collisions = dict(
        zip(PAPER_BACKBONE_RANKING, ([r.collisions for r in result.per_seed] for result in results), strict=True)
    )
    return [
        (x, y, improvement_probability(collisions[x], collisions[y]))
        for x, y in itertools.pairwise(PAPER_BACKBONE_RANKING)
    ]


def ranking_statement(pairs: list[tuple[str, str, Interval]]) -> str:
    """Whether the pairs support the paper's ranking (every interval below 0.5), and each pair's statement."""
    verdict = "supported" if all(p.high < 0.5 for _, _, p in pairs) else "not supported"
    return f"{verdict}. " + "; ".join(improvement_statement(x, y, "collisions", p) for x, y, p in pairs) + "."


RANKING_INTRO = (
    f"The paper's ranking by collisions ({' < '.join(PAPER_BACKBONE_RANKING)}), tested on these runs (P(X > Y): "
    "the chance that a run of X has more collisions than a run of Y, with its 95 % interval; it supports "
    "X < Y where the interval lies below 0.5):"
)


def backbone_ranking(tables: Tables, setting: GateSetting) -> list[tuple[str, str, Interval]] | None:
    """:func:`ranking_probabilities` of a setting's backbone rows; None where a gate of the setting is not trained."""
    keys = [gate_key(setting, b, setting.backbone_threshold) for b in PAPER_BACKBONE_RANKING]
    if any(key not in tables.results for key in keys):
        return None
    return ranking_probabilities([tables.results[key] for key in keys])


def _ranking_lines(tables: Tables) -> list[str]:
    """Whether each setting's runs support the paper's ranking of the backbones by collisions."""
    lines = [RANKING_INTRO, ""]
    for setting in SETTINGS:
        pairs = backbone_ranking(tables, setting)
        where = f"{setting.name}, {setting.backbone_threshold:g} m"
        lines.append(
            f"- {where}: " + ("not every backbone's gate is trained" if pairs is None else ranking_statement(pairs))
        )
    return lines


@dataclass(frozen=True)
class PaperComparison:
    """A trained shield-off gate against the paper's row beside it: ``fewer`` or ``more`` collisions per run where
    the 95 % interval lies wholly below or above the paper's average, else ``not distinguishable``."""

    row: TableRow
    paper_avg: float
    collisions: Interval

    @property
    def verdict(self) -> str:
        if self.collisions.high < self.paper_avg:
            return "fewer"
        return "more" if self.collisions.low > self.paper_avg else "not distinguishable"

    def to_dict(self) -> dict[str, Any]:
        r = self.row
        return {
            "key": r.key,
            "setting": r.setting,
            "label": r.label,
            "paper_row": r.paper_row,
            "paper_avg": self.paper_avg,
            "collisions": self.collisions.to_dict(),
            "verdict": self.verdict,
        }


def against_paper(tables: Tables) -> list[PaperComparison]:
    """Each (trained gate, paper row beside it) pair, once (shield off; a taught Transformer gate stands beside two:
    its backbone's and its threshold's)."""
    out, seen = [], set()
    for row in tables.by_backbone + tables.by_threshold:
        if row.paper is None or row.missing or (row.key, row.paper) in seen:
            continue
        seen.add((row.key, row.paper))
        out.append(PaperComparison(row, row.paper[0], tables.results[row.key].collisions_interval()))
    return out


def _against_paper_lines(tables: Tables) -> list[str]:
    lines = [
        "The shield-off gates against the paper's own rows (its simulator, the same protocol), computed from the 95 % "
        "interval of collisions per run (fewer or more where it lies wholly below or above the paper's average):",
        "",
    ]
    for c in against_paper(tables):
        relation = {"fewer": "fewer than", "more": "more than"}.get(c.verdict, "not distinguishable from")
        lines.append(
            f"- {c.row.setting}, {c.row.label}: {c.collisions.text(2)} collisions per run over "
            f"{c.collisions.n_runs} runs, {relation} the paper's {c.paper_avg:.2f} ({c.row.paper_row})"
        )
    return lines


def tables_markdown(tables: Tables, command: str = "") -> str:
    """Both tables as Markdown, with the protocol and the command that made them."""
    any_result = next(iter(tables.results.values()))
    sc = any_result.scenario
    head = [
        "# The paper's result tables, re-measured",
        "",
        f"Seeds {', '.join(map(str, tables.seeds))}; {tables.steps} steps of {sc.dt} s per seed; {sc.n_cavs} CAVs and "
        f"{sc.n_slow} slow "
        "vehicles (the default scenario). Collisions are onsets per run (CAV-CAV + CAV-slow + road departures), "
        "averaged over "
        "the seeds; std is the population standard deviation; best is the fewest in one seed. The paper's column is "
        "its own "
        "result (same protocol, its simulator). decide = wall time of the controller's decision for all CAVs per step.",
        "",
        f"Four families of gates. *{PAPER_SETTING.name}*: trained as the paper ran them (`train-gate --preset "
        f"{PAPER_SETTING.preset}`: its hyper-parameters and reward table, safety shield off), backbones compared at "
        f"{PAPER_SETTING.backbone_threshold:g} m as the paper's backbone table was (its Transformer row repeats the "
        f"{PAPER_BACKBONE_THRESHOLD:g} m row of its threshold table); the paper's numbers stand beside these rows. "
        f"*{THIS_PROJECT.name}*: the gates the `cdgmp` controller runs by default, the taught stack (`imitate "
        f"--preset {THIS_PROJECT.preset}`, shield on, three training seeds each beside that seed's experts), "
        f"backbones at {THIS_PROJECT.backbone_threshold:g} m; a taught gate imitates the teacher's lanes and the "
        "safety threshold is a term of the PPO reward only, so this family has one threshold row. "
        f"*{THIS_PROJECT_NO_SHIELD.name}*: the taught stack made to drive without its shield, as the paper's CDGMP "
        f"does (`imitate --preset {THIS_PROJECT_NO_SHIELD.preset}`, three training seeds each), one threshold row "
        "like the taught family's; the paper's numbers stand beside its rows too, its backbone table's (2 m) beside "
        "the backbone rows, as a taught gate has no threshold term. "
        f"*{V1.name}*: the PPO-trained gates of earlier releases (`train-gate --preset {V1.preset}`, shield on, "
        f"`--stack v1`), backbones at {V1.backbone_threshold:g} m.",
        "",
    ]
    if command:
        head += [f"Made by `{command}`.", ""]
    body = [
        "## Collisions by gate backbone",
        "",
        *_markdown_table(tables, tables.by_backbone),
        "",
        *_ranking_lines(tables),
        "",
        "## Collisions by safety threshold (Transformer gate)",
        "",
        *_markdown_table(tables, tables.by_threshold),
        "",
        *_against_paper_lines(tables),
        "",
    ]
    return "\n".join(head + body)
