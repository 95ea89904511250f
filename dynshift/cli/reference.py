"""The CLI reference page of the docs site, written from the click commands themselves.

Generated at `mkdocs build` (docs/_hooks/generate.py), so the reference cannot drift from
the options the commands really take.
"""

from __future__ import annotations

import click

from dynshift.cli import COMMANDS, main


def _help(command: click.Command, path: list[str]) -> str:
    ctx = click.Context(main, info_name="dynshift")
    for name in path[:-1]:  # a subcommand's usage line names its group
        ctx = click.Context(main.get_command(ctx, name) or main, info_name=name, parent=ctx)
    return command.get_help(click.Context(command, info_name=path[-1], parent=ctx))


def _sections(command: click.Command, path: list[str]) -> list[str]:
    out = [f"## dynshift {' '.join(path)}", "", "```text", _help(command, path), "```", ""]
    if isinstance(command, click.Group):
        for name in command.list_commands(click.Context(command)):
            sub = command.get_command(click.Context(command), name)
            if sub is not None:
                out += _sections(sub, [*path, name])
    return out


def markdown() -> str:
    """Every command's `--help`, in the order `dynshift --help` lists them."""
    lines = [
        "# CLI reference",
        "",
        "Every command's `--help`, generated from the commands when the site is built. Bad input",
        "exits with code 2 and one line ([the contract](bad-input.md)).",
        "",
    ]
    ctx = click.Context(main, info_name="dynshift")
    for name in sorted(COMMANDS):
        command = main.get_command(ctx, name)
        assert command is not None
        lines += _sections(command, [name])
    return "\n".join(lines)
