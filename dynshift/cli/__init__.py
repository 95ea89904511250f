"""The `dynshift` command line: a thin layer over the library.

Every command calls one library function; its options come from that function's config
dataclass (`dynshift.cli.options`) and its choices from the registries. This package only
parses, prints and maps `DynshiftError` to a one-line message with exit code 2. One module per
stage: `envs`, `data`, `filtering`, `offline`.
"""

from __future__ import annotations

import sys
from typing import Any

import click

from dynshift.core.errors import DynshiftError


class _Group(click.Group):
    """Turns bad input into ``error: <one line>`` and exit code 2, never a traceback."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except DynshiftError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)


def _quiet_settotalmass_warning() -> None:
    """Drops MuJoCo 4's deprecation warning for settotalmass, passing every other warning on.

    Gymnasium's stock HalfCheetah XML uses the attribute, so every load of the target env
    prints it; the models dynshift writes have it baked into densities and never trigger it.
    """
    import mujoco

    def warn(message: str) -> None:
        if "settotalmass" not in message:
            click.echo(f"MuJoCo warning: {message}", err=True)

    mujoco.set_mju_user_warning(warn)


@click.group(cls=_Group)
@click.version_option(package_name="dynshift")
def main() -> None:
    """Cross-domain offline RL data: shifted MuJoCo envs, datasets, IGDF filtering."""
    _quiet_settotalmass_warning()


def _add_commands() -> None:
    from dynshift.cli import data, envs, filtering, offline

    for module in (envs, data, filtering, offline):
        for command in module.COMMANDS:
            main.add_command(command)


_add_commands()

if __name__ == "__main__":
    main()
