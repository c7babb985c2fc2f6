"""mkdocs hook: the command-line page (`cli.md`), rendered at build time from the argparse parsers of
`slam_prior.cli`, so it shows exactly the options the program accepts."""

from __future__ import annotations

import argparse
import html

PAGE = "cli.md"
USAGE_WIDTH = 100
INTRO = """# Command line

Generated from the program's own argument parsers when the site is built (`docs/hooks/cli_reference.py`),
so it matches `slam-prior COMMAND --help` of this version. The options before the command (`-q`, `-v`)
apply to every command.
"""


def usage(parser: argparse.ArgumentParser) -> str:
    """The parser's usage line, wrapped at a fixed width (not the terminal's)."""
    formatter = argparse.HelpFormatter(parser.prog, width=USAGE_WIDTH)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    return formatter.format_help().strip()


def _term(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    formatter = argparse.HelpFormatter(parser.prog)
    if not action.option_strings:
        return formatter._format_args(action, action.dest) if action.metavar or action.nargs else action.dest
    if action.nargs == 0:
        return ", ".join(action.option_strings)
    args = formatter._format_args(action, action.dest.upper())
    return ", ".join(f"{option} {args}" for option in action.option_strings)


def escape(text: str) -> str:
    """Help text as literal Markdown: HTML-special characters and emphasis marks escaped."""
    text = html.escape(text, quote=False)
    for mark in ("\\", "*", "_", "[", "]"):
        text = text.replace(mark, "\\" + mark)
    return text


def _help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    if not action.help:
        return "(no description)"
    return escape(argparse.HelpFormatter(parser.prog)._expand_help(action))


def options_markdown(parser: argparse.ArgumentParser) -> list[str]:
    """Each argument group as a definition list: `--option ARG` then its help."""
    lines = []
    for group in parser._action_groups:
        actions = [a for a in group._group_actions
                   if a.help is not argparse.SUPPRESS and not isinstance(a, argparse._SubParsersAction)]
        if not actions:
            continue
        lines += [f"**{group.title}**", ""]
        for action in actions:
            lines += [f"`{_term(parser, action)}`", f":   {_help(parser, action)}", ""]
    return lines


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def cli_markdown(parser: argparse.ArgumentParser) -> str:
    """The whole page: the program's own options, then one section per subcommand."""
    lines = [INTRO, f"## `{parser.prog}`", "", escape(parser.description or ""), "", "```", usage(parser), "```", ""]
    lines += options_markdown(parser)
    for name, sub in subcommands(parser).items():
        lines += [f"## `{parser.prog} {name}`", "", escape(sub.description or ""), "", "```", usage(sub), "```", ""]
        lines += options_markdown(sub)
    return "\n".join(lines) + "\n"


def on_files(files, config):
    from mkdocs.structure.files import File

    from slam_prior.cli import build_parser

    files.append(File.generated(config, PAGE, content=cli_markdown(build_parser())))
    return files
