"""The command-line reference, generated from the argparse parsers themselves.

The docs site's docs/cli.md is this module's output, made at every build by the mkdocs hook
(scripts/mkdocs_hooks.py), so the reference cannot drift from the code; `python -m mission.cli.reference`
prints it.
"""
from __future__ import annotations

import argparse


def parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    """(command, parser) for plan-and-fly and each subcommand, in the order `plan-and-fly --help` lists them."""
    from sitl.install import _parser as sitl_parser

    from .analyze import analyze_parser
    from .fetchlog import fetch_log_parser
    from .main import main_parser
    from .scenario import import_parser
    from .verify import verify_parser
    from .view import view_parser

    sitl = sitl_parser()
    sitl_actions = next(a for a in sitl._actions if isinstance(a, argparse._SubParsersAction))  # noqa: SLF001
    return [("plan-and-fly", main_parser()), ("plan-and-fly verify", verify_parser()), ("plan-and-fly analyze", analyze_parser()),
            ("plan-and-fly view", view_parser()), ("plan-and-fly fetch-log", fetch_log_parser()),
            ("plan-and-fly scenario import", import_parser()),
            *((f"plan-and-fly sitl {name}", sub) for name, sub in sitl_actions.choices.items())]


def _invocation(action: argparse.Action, formatter: argparse.HelpFormatter) -> str:
    if not action.option_strings:
        return formatter._metavar_formatter(action, action.dest)(1)[0]  # noqa: SLF001
    if action.nargs == 0:
        return ", ".join(action.option_strings)
    metavar = formatter._format_args(action, action.dest.upper())  # noqa: SLF001
    return ", ".join(f"{o} {metavar}" for o in action.option_strings)


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _code(text: str) -> str:
    return "`" + " ".join(text.split()) + "`"  # a pipe inside a code span does not split the table's row


def parser_markdown(command: str, parser: argparse.ArgumentParser) -> str:
    formatter = parser._get_formatter()  # noqa: SLF001 - argparse's own expansion of %(default)s and metavars
    out = [f"## `{command}`", "", "```text", parser.format_usage().strip(), "```", ""]
    if parser.description:
        out += [_cell(parser.description), ""]
    for group in parser._action_groups:  # noqa: SLF001
        rows = [a for a in group._group_actions if a.help is not argparse.SUPPRESS  # noqa: SLF001
                and not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))]  # noqa: SLF001
        if not rows:
            continue
        out += [f"**{group.title}**", "", "| option | what it does |", "|---|---|"]
        for a in rows:
            help_text = formatter._expand_help(a) if a.help else ""  # noqa: SLF001
            out.append(f"| {_code(_invocation(a, formatter))} | {_cell(help_text)} |")
        out.append("")
    if parser.epilog:
        out += ["```text", parser.epilog.strip(), "```", ""]
    return "\n".join(out)


def markdown() -> str:
    return "\n".join(parser_markdown(command, parser) for command, parser in parsers())


if __name__ == "__main__":
    print(markdown())
