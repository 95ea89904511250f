"""The bad-input contract: every case exits 2 with one line and leaves nothing new on disk.

`tests/test_bad_input.py` walks `CASES`; `docs/bad-input.md` is the same table with the messages
the commands really print (regenerate it with ``python -m tests.bad_inputs > docs/bad-input.md``,
a test keeps it in sync). A case's arguments may name the prepared files below by ``{name}``.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import torch
from click.testing import CliRunner

from dynshift.cli import main

REPO = Path(__file__).resolve().parents[1]
TARGET = "tt/hopper/random-v0"
SOURCE = "tt/hopper-morph/random-v0"
NEW = "tt/new/out-v0"
BROKEN = "tt/broken/meta-v0"
GROUPED = "tt/damaged/group-v0"  # a group where episode 0's rewards belong
TEXTUAL = "tt/damaged/text-v0"  # episode 0's rewards are text
LISTED = "tt/damaged/list-v0"  # its metadata.json is a JSON list


@dataclass(frozen=True)
class Case:
    """One bad input.

    Attributes:
        what: The input, in words, for the docs table.
        args: The command line; ``{dir}`` and the fixture names are filled in.
        message: A part of the one-line error the command must print.
    """

    what: str
    args: tuple[str, ...]
    message: str


def _c(what: str, line: str, message: str) -> Case:
    return Case(what, tuple(line.split()), message)


COLLECT = f"collect --env hopper --quality medium --workdir {{dir}}/work --dataset-id {NEW}"
FILTER = f"filter --source {SOURCE} --target {TARGET} --output {NEW} --set updates=5"
TRAIN_TO = f"train --target {TARGET} --source {SOURCE} --method mix --steps 5 --out"
TRAIN = f"train --target {TARGET} --source {SOURCE} --method mix --steps 5 --out {{dir}}/run"
UNIT = (
    "unit --seed 0 --size 600 --budget 20 --horizon 40 --eval-every 10 --work {dir}/work "
    "--results {dir}/results"
)
MAKE_ENV = "make-env hopper --preset hopper-morph --out"

CASES: tuple[Case, ...] = (
    _c(
        "mass multiplier too small to compile",
        "make-env hopper --shift mass:foot=1e-300x --out {dir}/m",
        "MuJoCo rejects",
    ),
    _c(
        "mass multiplier too large to compile",
        "make-env hopper --shift mass:foot=1e308x --out {dir}/m",
        "MuJoCo rejects",
    ),
    _c(
        "gravity multiplied past float64",
        "make-env hopper --shift gravity=1e308x --out {dir}/m",
        "non-finite opt.gravity",
    ),
    _c(
        "a finite damping too large to simulate",
        "make-env hopper --shift damping:thigh_joint=1e308x --out {dir}/m",
        "simulation is unstable",
    ),
    _c(
        "an unknown body",
        "make-env hopper --shift mass:nobody=2x --out {dir}/m",
        "unknown body 'nobody'",
    ),
    _c(
        "--force onto a folder dynshift did not write",
        f"{MAKE_ENV} {{foreign}} --force",
        "not a folder dynshift wrote",
    ),
    _c(
        "output name too long",
        f"{MAKE_ENV} {{dir}}/{'a' * 300}",
        "is 300 bytes; this file system allows 255 a name",
    ),
    _c("a negative seed", f"{MAKE_ENV} {{dir}}/v --seed -1", "-1 is not in the range 0<=x<="),
    _c(
        "a seed past NumPy's 2**32 - 1",
        f"{MAKE_ENV} {{dir}}/v --seed 1099511627776",
        "1099511627776 is not in the range 0<=x<=4294967295",
    ),
    _c(
        "output under an unwritable parent",
        f"{MAKE_ENV} /proc/dynshift-out",
        "cannot write /proc/dynshift-out",
    ),
    _c(
        "base XML that never ends (/dev/zero)",
        "make-env hopper --shift mass:foot=2x --base-xml /dev/zero --out {dir}/m",
        "larger than 16 MB",
    ),
    _c(
        "base XML that is not XML",
        "make-env hopper --shift mass:foot=2x --base-xml {nonutf8} --out {dir}/m",
        "not well-formed XML",
    ),
    _c("a negative seed", f"{COLLECT} --seed -1", "-1 is not in the range 0<=x<=4294967295"),
    _c("a NaN return band", f"{COLLECT} --medium-return nan", "--medium-return must be a finite"),
    _c(
        "a zero-width SAC network",
        f"{COLLECT} --sac net_arch=0",
        "SAC setting net_arch must be in [1, 8192]",
    ),
    _c(
        "a SAC network a billion wide",
        f"{COLLECT} --sac net_arch=1000000000,1000000000",
        "SAC setting net_arch must be in [1, 8192]",
    ),
    _c(
        "a SAC batch of 1e9",
        f"{COLLECT} --sac batch_size=1000000000",
        "SAC setting batch_size must be in [1, 65536]",
    ),
    _c(
        "a NaN SAC learning rate",
        f"{COLLECT} --sac learning_rate=nan",
        "SAC setting learning_rate must be in (0, 1]",
    ),
    _c("a non-UTF-8 config file", f"{COLLECT} --sac-config {{nonutf8}}", "is not valid JSON"),
    _c(
        "a config file of the wrong shape",
        f"{COLLECT} --sac-config {{listjson}}",
        "must hold a JSON object",
    ),
    _c(
        "an uppercase dataset id",
        "collect --env hopper --quality random --dataset-id tt/Hopper/random-v0",
        "use lowercase",
    ),
    _c("a dataset id with a path in it", "info ../../etc/passwd-v0", "cannot contain dots"),
    _c("an unknown dataset", "info tt/hopper/none-v0", "no local dataset 'tt/hopper/none-v0'"),
    _c(
        "a dataset folder with a broken metadata.json",
        "info tt/broken/meta-v0",
        "cannot read dataset 'tt/broken/meta-v0'",
    ),
    _c(
        "a negative scorer update count",
        f"filter --source {SOURCE} --target {TARGET} --output {NEW} --set updates=-5",
        "scorer setting updates must be in [1, 2147483647]",
    ),
    _c(
        "a NaN scorer learning rate",
        f"{FILTER} --set lr=nan",
        "scorer setting lr must be in (0, 1]",
    ),
    _c(
        "a hundred thousand scorer threads",
        f"{FILTER} --scorer model-domain --set train_threads=100000",
        "scorer setting train_threads must be in [1,",
    ),
    _c(
        "a scorer layer a billion wide",
        f"{FILTER} --set hidden=1000000000",
        "scorer setting hidden must be in [1, 8192]",
    ),
    _c(
        "filtering a dataset against itself",
        f"filter --source {TARGET} --target {TARGET} --output {NEW}",
        "the same dataset",
    ),
    _c("a negative filter seed", f"{FILTER} --seed -3", "-3 is not in the range 0<=x<="),
    _c(
        "a report under an unwritable parent",
        f"{FILTER} --report /proc/dynshift-report",
        "cannot write /proc/dynshift-report",
    ),
    _c(
        "a report --force onto a foreign folder",
        f"{FILTER} --report {{foreign}} --force",
        "not a folder dynshift wrote",
    ),
    _c("a corrupt scorer folder", f"{FILTER} --load-model {{badscorer}}", "cannot read a scorer"),
    _c("a NaN IQL learning rate", f"{TRAIN} --iql lr=nan", "IQL setting lr must be in (0, 1]"),
    _c("an IQL learning rate of 1e308", f"{TRAIN} --iql lr=1e308", "IQL setting lr must be in"),
    _c("an IQL batch of 0", f"{TRAIN} --iql batch=0", "IQL setting batch must be in [1, 65536]"),
    _c(
        "IQL layers a billion wide",
        f"{TRAIN} --iql hidden=1000000000,1000000000",
        "IQL setting hidden must be in [1, 8192]",
    ),
    _c(
        "an advantage-weight clip of 1e308",
        f"{TRAIN} --iql max_adv_weight=1e308",
        "IQL setting max_adv_weight must be in (0, 1000000]",
    ),
    _c(
        "an unknown reward scaling",
        f"{TRAIN} --iql reward_scaling=minmax",
        "unknown IQL reward_scaling 'minmax'; valid: none, returns",
    ),
    _c("a negative IQL seed", f"{TRAIN} --seed -1", "-1 is not in the range 0<=x<="),
    _c("a NaN alpha", f"{TRAIN} --alpha nan", "--alpha must be in [0, 1000000]"),
    _c("an alpha of 1e308", f"{TRAIN} --alpha 1e308", "--alpha must be in [0, 1000000]"),
    _c(
        "scorer settings for a method that trains no scorer",
        f"{TRAIN} --scorer-set updates=5",
        "no method of ['mix'] trains a scorer",
    ),
    _c(
        "another scorer for oracle, which ranks by the labels",
        f"{TRAIN} --method oracle --scorer igdf",
        "--scorer igdf: no method of ['mix', 'oracle'] takes it; valid: igdf",
    ),
    _c(
        "a saved scorer for methods that take none",
        f"{TRAIN} --method oracle --scorer-model {{badscorer}}",
        "--scorer-model: no method of ['mix', 'oracle'] takes a saved scorer; "
        "valid: igdf, igdf-shuffled, dara",
    ),
    _c(
        "an unknown setting of the scorer a run trains",
        f"{TRAIN} --method igdf --scorer-set nope=1",
        "unknown scorer setting 'nope'",
    ),
    _c(
        "a grid unit's budget off its evaluation steps",
        f"{UNIT} --budget 15",
        "--budget must be a multiple of --eval-every (10)",
    ),
    _c(
        "a grid unit's budget past its schedule",
        f"{UNIT} --budget 500",
        "--budget must be in 1..40 (the horizon), got 500",
    ),
    _c("a grid unit of an unknown policy", f"{UNIT} --policy-file nope", "nope"),
    _c(
        "a grid unit's candidate scorer of another kind than igdf's",
        f"{UNIT} --part scorers --candidate dara",
        "igdf needs a similarity one",
    ),
    _c(
        "a grid unit under an unwritable results folder",
        f"{UNIT} --results /proc/dynshift-grid",
        "/proc/dynshift-grid",
    ),
    _c(
        "a budget the recipe does not define",
        "pipeline run {quickstart} --budget huge",
        "has no budget 'huge'; valid: smoke",
    ),
    _c(
        "a source that is the target",
        f"train --target {TARGET} --source {TARGET} --method mix --steps 5 --out {{dir}}/run",
        "the same dataset",
    ),
    _c(
        "a run folder under an unwritable parent",
        f"{TRAIN_TO} /proc/dynshift-run",
        "/proc/dynshift-run",
    ),
    _c(
        "a run --force onto a foreign folder",
        f"{TRAIN_TO} {{foreign}} --force",
        "not a folder dynshift wrote",
    ),
    _c("export to a device", f"export {TARGET} /dev/null --force", "not a regular file"),
    _c(
        "export under a missing, unwritable parent",
        f"export {TARGET} /proc/dynshift/x.hdf5",
        "/proc/dynshift",
    ),
    _c(
        "compare by more evaluations than a run has",
        "compare {run} --last 3",
        "has 2 evaluation(s); --last must be 1..2",
    ),
    _c("compare against an unknown reference", "compare {run} --reference d5rl", "'d5rl'"),
    _c(
        "resume a checkpoint trained on data the datasets no longer hold",
        TRAIN_TO.replace("--steps 5", "--steps 6")
        + " {stale} --eval-every 3 --eval-episodes 1 --iql hidden=8,8",
        "trained on other data than target tt/hopper/random-v0 and source",
    ),
    _c(
        "import with a group where an array belongs",
        "import {groupfile} --env hopper --dataset-id tt/imp/x-v0",
        "rewards",
    ),
    _c(
        "import of a file that is not HDF5",
        "import {nonutf8} --env hopper --dataset-id tt/imp/x-v0",
        "cannot read",
    ),
    _c(
        "an ensemble discount that does not exist",
        f"{FILTER} --scorer model-ensemble --set discount=median",
        "unknown discount 'median'; valid: none, subtract, penalise",
    ),
    _c(
        "a disagreement discount without an ensemble",
        f"{FILTER} --scorer model-delta --set discount=subtract",
        "discount subtract needs members >= 2",
    ),
    _c(
        "a zero OTDF regularisation",
        f"filter --source {SOURCE} --target {TARGET} --output {NEW} --scorer otdf --set epsilon=0",
        "scorer setting epsilon must be > 0, got 0.0",
    ),
    _c(
        "collect with a policy file that does not exist",
        f"{COLLECT} --policy-file nowhere",
        "--policy-file nowhere: no such file or shipped policy",
    ),
    _c(
        "collect with a file that is not a policy file",
        f"{COLLECT} --policy-file {{nonutf8}}",
        "not a dynshift policy file",
    ),
    _c(
        "export-policy of a dataset no SAC run recorded",
        f"export-policy {TARGET} {{dir}}/p.safetensors --workdir {{dir}}/work",
        "it has no recorded policy",
    ),
    _c(
        "a leaderboard scorer that is not registered",
        "leaderboard --scorer bogus --out {dir}/board",
        "unknown scorer 'bogus'; valid: ",
    ),
    _c(
        "a leaderboard scorer module that cannot be imported",
        "leaderboard --scorer no_such_module:Scorer --out {dir}/board",
        "scorer no_such_module:Scorer: cannot import it",
    ),
    _c(
        "a leaderboard scorer spelled with a setting it does not have",
        "leaderboard --scorer model:width=3 --out {dir}/board",
        "scorer model:width=3: unknown scorer setting 'width'; valid: ",
    ),
    _c(
        "a leaderboard scorer spelled with a setting that is not key=value",
        "leaderboard --scorer model-shared-support:activation --out {dir}/board",
        "expects key=value, got 'activation'",
    ),
    _c(
        "a leaderboard scorer spelled with settings but no scorer of that name",
        "leaderboard --scorer modle:updates=10 --out {dir}/board",
        "scorer modle:updates=10: unknown scorer 'modle' to set 'updates=10' on; valid: ",
    ),
    _c(
        "a leaderboard scorer spelled with a colon and no settings",
        "leaderboard --scorer model: --out {dir}/board",
        "scorer model: expects key=value, got ''",
    ),
    _c(
        "a leaderboard case that is not in the suite",
        "leaderboard --case hopper/wings-paper --out {dir}/board",
        "unknown case hopper/wings-paper; valid: ",
    ),
    _c(
        "a recipe whose aliases expand to 1e8 values",
        "pipeline run {aliasbomb} --dry-run",
        "its aliases expand to more than 200000 values",
    ),
    _c(
        "a recipe nested 5000 levels deep",
        "pipeline run {deepyaml} --dry-run",
        "nests deeper than 32 levels",
    ),
    _c(
        "a recipe with an alias inside itself",
        "pipeline run {selfalias} --dry-run",
        "an alias refers to a value that contains it",
    ),
    _c(
        "a settings file nested 5000 levels deep",
        f"{FILTER} --scorer-config {{deepjson}}",
        "nests deeper than 32 levels",
    ),
    _c(
        "a dataset id longer than a file name may be",
        f"collect --env hopper --quality random --dataset-id tt/x/{'a' * 4000}-v0",
        "bytes; this file system allows 255 a name",
    ),
    _c(
        "an output folder whose path is longer than the file system allows",
        f"{MAKE_ENV} {{dir}}/{'/'.join(['d' * 200] * 25)}",
        "this file system allows 4096",
    ),
    _c(
        "a recipe step whose output id is longer than a file name may be",
        "pipeline run {longid} --dry-run",
        "step data: dataset id",
    ),
    _c(
        "a recipe step with a size its command refuses",
        "pipeline run {negsize} --dry-run",
        "step data: option size: Invalid value for '--size': -5 is not in the range",
    ),
    _c(
        "a recipe whose workdir is the file system's root",
        "pipeline run {rootwork} --dry-run --budget smoke",
        "workdir '/' names no folder of its own",
    ),
    _c(
        "import of complex observations",
        "import {complex} --env hopper --dataset-id tt/imp/x-v0",
        "observations holds complex64 values; valid: real floats, integers, bools",
    ),
    _c(
        "import of a soft link that points at itself",
        "import {softloop} --env hopper --dataset-id tt/imp/x-v0",
        "rewards is a soft link; dynshift reads only arrays stored in the file",
    ),
    _c(
        "import of a 3 KB file whose header declares 1e10 rows",
        "import {lying} --env hopper --dataset-id tt/imp/x-v0",
        "declares (10000000000, 11) (819.6 GiB) but stores 0 bytes",
    ),
    _c(
        "a dataset folder whose metadata.json is a list",
        f"info {LISTED}",
        "its metadata.json holds a list",
    ),
    _c(
        "a dataset id without a namespace",
        "info hopper-v0",
        "is malformed: use namespace/name-vN",
    ),
    _c(
        "collect with a policy file holding a NaN weight",
        f"{COLLECT} --policy-file {{nanpolicy}}",
        "layer0.weight holds float32 values that are not all finite floats",
    ),
    _c(
        "an action noise wider than the actions by 1e308",
        "make-env hopper --shift action-noise:0=1e308 --out {dir}/m",
        "a noise half-width must be in (0, 10]",
    ),
    _c("stacked seeds with an empty item", f"{TRAIN} --seeds 0,,1", "--seeds takes integers"),
    Case(
        "a grid unit with an empty shift",
        (*UNIT.split(), "--shift", ""),
        "--shift '' changes nothing",
    ),
    _c(
        "an outside scorer that is not module:attr",
        "leaderboard --scorer ..foo:bar --out {dir}/board",
        "an outside scorer is module:attr",
    ),
    _c(
        "an outside scorer that is a callable but no scorer",
        "leaderboard --scorer os:system --out {dir}/board",
        "scorer os:system: calling it with seed=0 failed",
    ),
    Case(
        "an empty license",
        ("publish", TARGET, "--out", "{dir}/bundle", "--license", ""),
        "is not an SPDX license id",
    ),
    Case(
        "a license with a newline (front matter of its own)",
        ("publish", TARGET, "--out", "{dir}/bundle", "--license", "mit\ntags: [x]"),
        "is not an SPDX license id",
    ),
    _c("an unknown top-level option", "--bogus info x", "No such option '--bogus'"),
)


def prepare(root: Path) -> dict[str, str]:
    """Writes the two datasets and the bad files the cases name; returns the name -> path map.

    Needs $MINARI_DATASETS_PATH set to a folder under `root`.
    """
    from tests.helpers import write_damaged_files, write_random

    write_random(TARGET, "hopper", n=300)
    write_random(SOURCE, "hopper-morph", n=300, seed=1)
    write_random(BROKEN, "hopper", n=50)
    broken = Path(os.environ["MINARI_DATASETS_PATH"]) / BROKEN / "data" / "metadata.json"
    broken.write_text("{not json")
    write_random(LISTED, "hopper", n=50)
    listed = Path(os.environ["MINARI_DATASETS_PATH"]) / LISTED / "data" / "metadata.json"
    listed.write_text("[1, 2]")
    for dataset_id, damage in ((GROUPED, "group"), (TEXTUAL, "text")):
        write_random(dataset_id, "hopper-morph", n=50)
        path = Path(os.environ["MINARI_DATASETS_PATH"]) / dataset_id / "data" / "main_data.hdf5"
        with h5py.File(path, "a") as f:
            n = len(f["episode_0/rewards"])
            del f["episode_0/rewards"]
            if damage == "group":
                f.create_group("episode_0/rewards")
            else:
                f["episode_0/rewards"] = np.array([b"x"] * n)
    files = root / "files"
    foreign = files / "foreign"
    foreign.mkdir(parents=True)
    (foreign / "thesis.tex").write_text("years of work")
    (files / "nonutf8").write_bytes(b"\xff\xfe{bad")
    (files / "list.json").write_text(json.dumps([1, 2]))
    _hostile_documents(files)
    scorer = files / "scorer"
    scorer.mkdir()
    (scorer / "config.json").write_text("{broken")
    with h5py.File(files / "group.hdf5", "w") as f:
        f["observations"] = np.zeros((10, 11))
        f["actions"] = np.zeros((10, 3), dtype=np.float32)
        f.create_group("rewards")
        f["terminals"] = np.zeros(10, dtype=bool)
        f["timeouts"] = np.zeros(10, dtype=bool)
    write_damaged_files(files)
    run = files / "run"  # a real run with two evaluations
    train = f"{TRAIN_TO} {run} --eval-every 3 --eval-episodes 1 --iql hidden=8,8"
    assert CliRunner().invoke(main, train.replace("--steps 5", "--steps 6").split()).exit_code == 0
    return {
        "run": str(run),
        "stale": str(stale_checkpoint(run, files / "stale")),
        "quickstart": str(REPO / "pipelines" / "quickstart.yaml"),
        "foreign": str(foreign),
        "nonutf8": str(files / "nonutf8"),
        "listjson": str(files / "list.json"),
        "badscorer": str(scorer),
        "groupfile": str(files / "group.hdf5"),
        **{name: str(files / f"{name}.{kind}") for name, kind in HOSTILE.items()},
    }


HOSTILE = {"aliasbomb": "yaml", "deepyaml": "yaml", "selfalias": "yaml", "deepjson": "json"}
HOSTILE["longid"] = "yaml"  # a recipe whose one step writes an id too long for a file name
HOSTILE |= {"negsize": "yaml", "rootwork": "yaml"}  # recipes with values their steps refuse
HOSTILE |= {"complex": "hdf5", "softloop": "hdf5", "lying": "hdf5", "nanpolicy": "safetensors"}


def _hostile_documents(files: Path) -> None:
    """Recipes and a settings file that would hang or crash a naive reader, and a recipe whose
    output id only fails at the file system."""
    levels = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    levels += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
    step = "steps:\n  - id: s\n    run: collect\n    with: {env: hopper, sac: *a8}\n"
    (files / "aliasbomb.yaml").write_text("\n".join(levels) + "\n" + step)
    (files / "deepyaml.yaml").write_text("steps: " + "[" * 5000 + "]" * 5000 + "\n")
    (files / "selfalias.yaml").write_text("loop: &a [*a]\nsteps: [1]\n")
    (files / "deepjson.json").write_text("[" * 5000 + "]" * 5000)
    long_id = f"tt/x/{'a' * 240}-v0"
    (files / "negsize.yaml").write_text(
        "steps:\n  - id: data\n    run: collect\n"
        "    with: {env: hopper, quality: random, dataset-id: tt/x/y-v0, size: -5}\n"
    )
    (files / "rootwork.yaml").write_text(
        "workdir: /\nbudgets: {smoke: {data: {size: 100}}}\nsteps:\n  - id: data\n"
        "    run: collect\n    with: {env: hopper, quality: random, dataset-id: tt/x/y-v0}\n"
    )
    (files / "longid.yaml").write_text(
        "steps:\n  - id: data\n    run: collect\n"
        f"    with: {{env: hopper, quality: random, dataset-id: {long_id}}}\n"
    )


def stale_checkpoint(run: Path, out: Path) -> Path:
    """A run of `run`'s config stopped at its last checkpoint, which names other data (as if
    the datasets had been written again since)."""
    from dynshift.offline.runner import CHECKPOINT, partial_folder, train_runs
    from dynshift.offline.train import config_of

    class Stop(Exception):
        pass

    def stop(done: int, total: int, score: float | None) -> None:
        raise Stop

    config = config_of(json.loads((run / "run.json").read_text())["config"])
    with contextlib.suppress(Stop):
        train_runs([config], [out], progress=stop)
    path = partial_folder(out) / CHECKPOINT
    state = torch.load(path, weights_only=True)
    torch.save({**state, "data": {"target": "0" * 64, "source": "1" * 64}}, path)
    return out


def snapshot(*roots: Path) -> set[str]:
    """Every path under `roots` (what "nothing new on disk" compares)."""
    return {str(p) for root in roots if root.exists() for p in root.rglob("*")}


def run(case: Case, names: dict[str, str], workdir: Path) -> tuple[int, str]:
    """Runs the case; returns its exit code and output."""
    args = [a.format(dir=workdir, **names) for a in case.args]
    result = CliRunner().invoke(main, args, prog_name="dynshift")
    return result.exit_code, result.output


def render(rows: list[tuple[Case, int, str]], placeholders: dict[str, str]) -> str:
    """The docs table: command, input, exit code, message (paths as placeholders)."""
    lines = [
        "# Bad input: the contract",
        "",
        "Every command checks its input before any work. Each row below is run by",
        "`tests/test_bad_input.py`: the command exits with code 2, prints exactly one line, and",
        "leaves nothing new on disk. Regenerate with `python -m tests.bad_inputs > "
        "docs/bad-input.md`.",
        "",
        "| command | input | exit | message |",
        "|---|---|---|---|",
    ]
    for case, code, output in rows:
        message = output.strip()
        for path, name in placeholders.items():
            message = message.replace(path, name)
        message = message.replace("|", "\\|")
        lines.append(f"| `{case.args[0]}` | {case.what} | {code} | `{message}` |")
    return "\n".join(lines) + "\n"


def table() -> str:
    """Runs every case in a fresh temp folder and renders the docs table."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        os.environ["MINARI_DATASETS_PATH"] = str(root / "minari")
        names = prepare(root)
        workdir = root / "work"
        rows = [(case, *run(case, names, workdir)) for case in CASES]
        placeholders = {
            str(workdir): "DIR",
            str(root / "files"): "FILES",
            str(root): "TMP",
            str(REPO): "REPO",
        }
        return render(rows, placeholders)


if __name__ == "__main__":
    sys.stdout.write(table())
