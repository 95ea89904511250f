"""The `dynshift` command line: a thin layer over the library.

Every command calls one library function; its options come from that function's config
dataclass (`dynshift.cli.options`) and its choices from the registries. This package only
parses, prints and maps `DynshiftError` (and an OS error on a path) to a one-line message with
exit code 2. One module per
stage: `envs`, `data`, `filtering`, `offline`.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

import click

from dynshift.core.errors import DynshiftError

# Command -> where it lives. A command's module is imported only when the command is used (or
# listed by `dynshift --help`), so `dynshift envs` never pays for importing torch.
COMMANDS = {
    "envs": "envs:envs",
    "make-env": "envs:make_env",
    "collect": "data:collect",
    "label": "data:label",
    "subset": "data:subset",
    "import": "data:import_",
    "export": "data:export",
    "info": "data:info",
    "export-policy": "data:export_policy",
    "expert-unit": "data:expert_unit",
    "filter": "filtering:filter_",
    "leaderboard": "leaderboard:leaderboard",
    "demo": "filtering:demo",
    "train": "offline:train",
    "compare": "offline:compare",
    "unit": "offline:unit",
    "publish": "publishing:publish",
    "pipeline": "recipes:pipeline",
}


class _Group(click.Group):
    """Loads commands on demand; turns bad input into ``error: <one line>`` and exit code 2."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context | None, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module, attr = COMMANDS[name].split(":")
        command: click.Command = getattr(importlib.import_module(f"{__name__}.{module}"), attr)
        return command

    def make_context(
        self,
        info_name: str | None,
        args: list[str],
        parent: click.Context | None = None,
        **extra: Any,
    ) -> click.Context:
        """The top-level options' errors as one line too (click prints its usage for them)."""
        try:
            return super().make_context(info_name, args, parent, **extra)
        except click.UsageError as exc:
            click.echo(f"error: {exc.format_message()} (see dynshift --help)", err=True)
            sys.exit(2)

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except DynshiftError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)
        except click.UsageError as exc:  # click's own checks (a choice, a range, a path)
            where = f" (see {exc.ctx.command_path} --help)" if exc.ctx is not None else ""
            click.echo(f"error: {exc.format_message()}{where}", err=True)
            sys.exit(2)
        except OSError as exc:
            if exc.filename is None:
                raise  # not about a path: a bug, so its traceback is wanted
            # a user-given path the OS refused (read-only, missing parent, name too long)
            click.echo(f"error: {exc.filename}: {exc.strerror}", err=True)
            sys.exit(2)


def quiet_settotalmass_warning() -> None:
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
@click.option(
    "--threads",
    type=click.IntRange(1, 1024),
    default=None,
    help="Torch threads of every stage (default: OMP_NUM_THREADS, else the cores other "
    "processes leave free, measured while it runs).",
)
def main(threads: int | None) -> None:
    """Cross-domain offline RL data: shifted MuJoCo envs, datasets, IGDF filtering."""
    from dynshift.core.threads import GOVERNOR

    GOVERNOR.request(threads)
    quiet_settotalmass_warning()


if __name__ == "__main__":
    main()
