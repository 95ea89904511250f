"""Recipes: a workflow as named steps, each one `dynshift` command, validated before any work.

A recipe is plain YAML read into dataclasses (no schema library: the valid settings of a step
are the options of the command it runs, taken from the CLI itself, so the two cannot drift):

    name: quickstart
    workdir: workdir/quickstart          # relative paths in steps resolve here
    steps:
      - id: target
        run: collect                     # a dynshift command
        with: {env: hopper, quality: medium, size: 5000, sac-steps: 3000,
               dataset-id: quick/hopper/medium-v0}
      - id: curated
        run: filter
        with: {source: "@source", target: "@target", output: quick/curated-v0}

``with`` holds the command's options by their long name (lists for repeatable ones, true for
flags); ``args`` its positional arguments. A value ``@ID`` is the output of step ID (a dataset id
or a folder), which makes ID an input of the step; ``needs: [ID]`` adds an order without data.
`--force` is the runner's to decide, never a setting.

``budgets`` names smaller runs of the same workflow (``pipeline run FILE --budget smoke``): per
command, options that replace or add to those of every step running it, and per step id, those
of that step alone (applied last). A budget's run lives in
its own workdir (``<workdir>-<budget>``, Minari root included), so a smoke run never mixes with
or invalidates the full one:

    budgets:
      smoke:
        collect: {sac-steps: 600, size: 2000}
        train: {steps: 100, seeds: "0"}
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click

from dynshift.core.documents import load_yaml
from dynshift.core.errors import DynshiftError, choices
from dynshift.core.files import check_path_fits, clipped

# command -> the option (or positional index) that names its output, and the output's kind
OUTPUTS: dict[str, tuple[str | int, str]] = {
    "make-env": ("out", "folder"),
    "collect": ("dataset-id", "dataset"),
    "label": ("output", "dataset"),  # in place (its argument) when --output is not given
    "subset": ("dataset-id", "dataset"),
    "import": ("dataset-id", "dataset"),
    "filter": ("output", "dataset"),
    "train": ("out", "folder"),
    "publish": ("out", "folder"),
    "leaderboard": ("out", "folder"),
    "compare": ("", "file"),  # its table, written by the runner from the command's output
}
TOP_KEYS = ("name", "description", "workdir", "minari-root", "budgets", "steps")
STEP_KEYS = ("id", "run", "args", "with", "needs")
MAX_RECIPE_BYTES = 2**20


@dataclass(frozen=True)
class Step:
    """One command of a recipe.

    Attributes:
        id: Its name, unique in the recipe (letters, digits, '-', '_').
        run: The dynshift command.
        args: Positional arguments.
        options: Options by long name (without the dashes).
        needs: Steps that must finish first: the ``@ID`` references plus ``needs``.
    """

    id: str
    run: str
    args: tuple[Any, ...] = ()
    options: dict[str, Any] = field(default_factory=dict)
    needs: tuple[str, ...] = ()


@dataclass(frozen=True)
class Recipe:
    """A validated recipe.

    Attributes:
        name: What it makes.
        description: One paragraph for `pipeline status`.
        workdir: Where relative step paths, logs and the run state live.
        minari_root: The Minari datasets folder its commands read and write.
        steps: In an order where every step comes after its inputs.
    """

    name: str
    description: str
    workdir: Path
    minari_root: Path
    steps: tuple[Step, ...]

    def step(self, step_id: str) -> Step:
        return next(s for s in self.steps if s.id == step_id)


def _command(name: str) -> click.Command:
    from dynshift.cli import COMMANDS, main

    if name not in OUTPUTS:
        raise DynshiftError(f"unknown step command {name!r}; valid: {choices(OUTPUTS)}")
    assert name in COMMANDS
    command = main.get_command(click.Context(main), name)
    assert command is not None
    return command


def option_names(command: str) -> dict[str, click.Option]:
    """A command's options by long name, without the runner's --force."""
    out = {}
    for param in _command(command).params:
        if isinstance(param, click.Option):
            long = max(param.opts, key=len).lstrip("-")
            if long not in ("force", "help"):
                out[long] = param
    return out


def _references(value: Any) -> Iterator[str]:
    if isinstance(value, str) and value.startswith("@"):
        yield value[1:]
    elif isinstance(value, list | tuple):
        for item in value:
            yield from _references(item)


def _parse_step(raw: Any, index: int) -> Step:
    if not isinstance(raw, dict):
        raise DynshiftError(f"step {index + 1} must be a mapping with id and run")
    unknown = sorted(set(raw) - set(STEP_KEYS))
    if unknown:
        where = raw.get("id", index + 1)
        raise DynshiftError(
            f"step {where}: unknown key {unknown[0]!r}; valid: {choices(STEP_KEYS)}"
        )
    step_id, command = raw.get("id"), raw.get("run")
    if not isinstance(step_id, str) or not step_id.replace("-", "").replace("_", "").isalnum():
        raise DynshiftError(
            f"step {index + 1}: id must be a name (letters, digits, '-', '_'), got {step_id!r}"
        )
    if not isinstance(command, str):
        raise DynshiftError(
            f"step {step_id}: run must name a dynshift command; valid: {choices(OUTPUTS)}"
        )
    options = raw.get("with") or {}
    args = raw.get("args") or []
    if not isinstance(options, dict) or not isinstance(args, list):
        raise DynshiftError(f"step {step_id}: with must be a mapping and args a list")
    _check_options(f"step {step_id}", command, options)
    needs = raw.get("needs") or []
    refs = [*_references(args), *_references(list(options.values()))]
    return Step(step_id, command, tuple(args), dict(options), tuple(dict.fromkeys([*refs, *needs])))


def _check_options(where: str, command: str, options: dict[str, Any]) -> None:
    """Every key an option of `command` (never --force), lists only for repeatable ones."""
    valid = option_names(command)
    for key, value in options.items():
        if key == "force":
            raise DynshiftError(
                f"{where}: force is not a setting; the runner replaces the outputs it "
                "made when a step's settings change"
            )
        if key not in valid:
            raise DynshiftError(
                f"{where}: {command} has no option {key!r}; valid: {choices(valid)}"
            )
        if isinstance(value, list) and not valid[key].multiple:
            raise DynshiftError(f"{where}: option {key} takes one value, got a list")


def _parse_budgets(raw: Any, steps: list[Step]) -> dict[str, dict[str, dict[str, Any]]]:
    """``budgets``: name -> command or step id -> options, each checked as a step's are."""
    if raw is None:
        return {}
    if not isinstance(raw, dict) or not all(isinstance(v, dict) for v in raw.values()):
        raise DynshiftError("budgets must map a name to {command: {option: value}}")
    by_id = {s.id: s for s in steps}
    for name, entries in raw.items():
        for key, options in entries.items():
            if key not in OUTPUTS and key not in by_id:
                raise DynshiftError(
                    f"budget {name}: {key!r} is no command or step; commands: "
                    f"{choices(OUTPUTS)}; steps: {choices(by_id)}"
                )
            if not isinstance(options, dict):
                raise DynshiftError(f"budget {name}: {key} must map options to values")
            command = key if key in OUTPUTS else by_id[key].run
            _check_options(f"budget {name}", command, options)
    return raw


def _with_budget(steps: list[Step], budget: dict[str, dict[str, Any]]) -> list[Step]:
    """Each step's options, then its command's budget entry, then its own (by id)."""
    out = []
    for s in steps:
        options = {**s.options, **budget.get(s.run, {}), **budget.get(s.id, {})}
        out.append(Step(s.id, s.run, s.args, options, s.needs))
    return out


def _ordered(steps: list[Step]) -> tuple[Step, ...]:
    """The steps with every input first; an unknown input or a cycle is one error."""
    by_id = {s.id: s for s in steps}
    for s in steps:
        for need in s.needs:
            if need not in by_id:
                raise DynshiftError(
                    f"step {s.id} uses @{need}, which is no step; steps: {choices(by_id)}"
                )
    done: list[Step] = []
    visiting: list[str] = []

    def visit(step: Step) -> None:
        if step in done:
            return
        if step.id in visiting:
            cycle = " -> ".join([*visiting[visiting.index(step.id) :], step.id])
            raise DynshiftError(f"the recipe's steps form a cycle: {cycle}")
        visiting.append(step.id)
        for need in step.needs:
            visit(by_id[need])
        visiting.pop()
        done.append(step)

    for s in steps:
        visit(s)
    return tuple(done)


def load_recipe(path: Path, budget: str | None = None) -> Recipe:
    """Reads and validates a recipe file (before anything runs), at one of its budgets."""
    raw = load_yaml(Path(path), "recipe", MAX_RECIPE_BYTES)
    if not isinstance(raw, dict) or not isinstance(raw.get("steps"), list) or not raw["steps"]:
        raise DynshiftError(f"recipe {path} needs a name and a non-empty list of steps")
    unknown = sorted(set(raw) - set(TOP_KEYS))
    if unknown:
        raise DynshiftError(
            f"recipe {path}: unknown key {unknown[0]!r}; valid: {choices(TOP_KEYS)}"
        )
    steps = [_parse_step(s, i) for i, s in enumerate(raw["steps"])]
    budgets = _parse_budgets(raw.get("budgets"), steps)
    if budget is not None:
        if budget not in budgets:
            raise DynshiftError(
                f"recipe {path} has no budget {budget!r}; valid: {choices(budgets) or 'none'}"
            )
        steps = _with_budget(steps, budgets[budget])
    ids = [s.id for s in steps]
    duplicate = next((i for i in ids if ids.count(i) > 1), None)
    if duplicate:
        raise DynshiftError(f"recipe {path}: two steps are called {duplicate!r}")
    name = str(raw.get("name") or Path(path).stem)
    from dynshift.recipes.checks import check_values, check_workdir

    # absolute from where the recipe is run: every worker (a Ray node too) sees the same paths
    workdir = check_workdir(raw.get("workdir"), f"recipe {path}") or Path(f"workdir/{name}")
    workdir = workdir.absolute()
    minari_root = Path(raw.get("minari-root") or workdir / "minari").absolute()
    if budget is not None:
        workdir = workdir.with_name(f"{workdir.name}-{budget}")
        minari_root = workdir / "minari"
    recipe = Recipe(name, str(raw.get("description") or ""), workdir, minari_root, _ordered(steps))
    _check_output_paths(recipe)
    check_values(recipe)
    return recipe


def _check_output_paths(recipe: Recipe) -> None:
    """Every output is one step's and fits the file system's limits, checked before any step
    runs (a long id or path otherwise fails at the end of that step's work; a second step
    writing the same dataset or folder would replace the first's output in silence)."""
    check_path_fits(recipe.workdir, "the recipe's workdir", "/.pipeline")
    writers: dict[str, str] = {}
    for step in recipe.steps:
        out = output_of(recipe, step)
        in_place = step.run == "label" and "output" not in step.options  # adds to its input
        if out in writers and not in_place:
            raise DynshiftError(
                f"steps {writers[out]} and {step.id} both write {clipped(out)}: the second "
                "would replace the first's output; give each step its own"
            )
        writers.setdefault(out, step.id)
        if OUTPUTS[step.run][1] == "dataset":
            from dynshift.data.minari_io import check_dataset_path

            check_dataset_path(
                recipe.minari_root, out, f"step {step.id}: dataset id {clipped(out)}"
            )
        else:
            check_path_fits(Path(out), f"step {step.id}: its output {clipped(out)}")


def output_of(recipe: Recipe, step: Step) -> str:
    """What a step makes: a dataset id, or a path (relative ones resolved in the workdir)."""
    key, kind = OUTPUTS[step.run]
    if step.run == "compare":
        return str(recipe.workdir / f"{step.id}.md")
    value = step.options.get(str(key))
    if step.run == "label" and value is None:
        value = step.args[0] if step.args else None
    if value is None:
        raise DynshiftError(f"step {step.id}: {step.run} needs --{key} (its output)")
    value = resolve_refs(recipe, value)
    return value if kind == "dataset" else str(recipe.workdir / value)


def resolve_refs(recipe: Recipe, value: Any) -> Any:
    """``@ID`` replaced by that step's output (recursively through lists)."""
    if isinstance(value, str) and value.startswith("@"):
        return output_of(recipe, recipe.step(value[1:]))
    if isinstance(value, list | tuple):
        return [resolve_refs(recipe, v) for v in value]
    return value


def step_hash(recipe: Recipe, step: Step, hashes: dict[str, str]) -> str:
    """The step's settings and its inputs' hashes: a change anywhere upstream changes it."""
    record = {
        "run": step.run,
        "args": [str(a) for a in step.args],
        "with": {k: step.options[k] for k in sorted(step.options)},
        "inputs": {need: hashes[need] for need in step.needs},
    }
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode()).hexdigest()[:16]
