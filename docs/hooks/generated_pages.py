"""mkdocs hook: pages generated from the code at build time, so they cannot drift from it:
``reference/cli.md`` from the ``cobl`` argparse parser (every subcommand and option) and
``reference/scenario.schema.json``, the scenario files' JSON Schema that the validator's limits
build (:func:`cobl.scenarios.io.scenario_schema`)."""

from __future__ import annotations

import argparse

from mkdocs.structure.files import File

PAGE = "reference/cli.md"
SCHEMA = "reference/scenario.schema.json"


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _option_rows(parser: argparse.ArgumentParser) -> list[str]:
    rows = ["| option | value | default | what it does |", "|---|---|---|---|"]
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)) or action.help == argparse.SUPPRESS:
            continue
        names = ", ".join(f"`{s}`" for s in action.option_strings) or f"`{action.dest}`"
        if action.choices is not None:
            value = " \\| ".join(f"`{c}`" for c in action.choices)
        elif action.nargs == 0:
            value = "(flag)"
        else:
            value = f"`{action.metavar or action.dest.upper()}`"
        default = action.default
        empty = default is None or default is False or default == [] or default is argparse.SUPPRESS
        shown = "–" if empty or action.nargs == 0 else f"`{default}`"
        required = " (required)" if action.required else ""
        rows.append(f"| {names} | {value} | {_cell(shown)} | {_cell(action.help or '')}{required} |")
    return rows


def _sections(parser: argparse.ArgumentParser, name: str, level: int) -> list[str]:
    lines = [f"{'#' * level} `{name}`", ""]
    if parser.description:
        lines += [parser.description, ""]
    lines += ["```", parser.format_usage().strip().removeprefix("usage: "), "```", ""]
    lines += _option_rows(parser) + [""]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help for choice in action._choices_actions}
            for sub, subparser in action.choices.items():
                if helps.get(sub):
                    subparser.description = subparser.description or helps[sub]
                lines += _sections(subparser, f"{name} {sub}", level + 1)
    return lines


def cli_reference() -> str:
    """The page's Markdown: the global options, then each subcommand with its usage and options."""
    from cobl.cli import build_parser

    parser = build_parser()
    text = ["# Command-line reference", "",
            "Generated from the `cobl` argument parser when the site is built; `cobl COMMAND --help` prints the same.",
            ""]
    return "\n".join(text + _sections(parser, "cobl", 2)) + "\n"


def on_files(files, config):
    from cobl.scenarios.io import schema_text

    files.append(File.generated(config, PAGE, content=cli_reference()))
    files.append(File.generated(config, SCHEMA, content=schema_text()))
    return files
