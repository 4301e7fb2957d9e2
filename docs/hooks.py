"""MkDocs hooks: pages made from the project's own files at build time, so they never go stale.

- ``reports/*``: every file of ``training/reports/`` (the committed report tables and their pictures);
- ``trained-policies.md``: ``training/checkpoints/README.md``;
- ``cli.md``: every command and option of ``comocavs``, with its help, from the argparse parsers.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]


def on_files(files: Files, config) -> Files:
    for path in sorted((ROOT / "training" / "reports").glob("*")):
        if path.is_file():
            files.append(
                File(f"reports/{path.name}", str(ROOT / "training"), config["site_dir"], config["use_directory_urls"])
            )
    files.append(
        File.generated(
            config, "trained-policies.md", content=(ROOT / "training" / "checkpoints" / "README.md").read_text()
        )
    )
    files.append(File.generated(config, "cli.md", content=cli_reference()))
    return files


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
