"""The hostile-value probe: every command fed values of each class a careless or hostile user
gives, with the contract checked after each run.

A probe is a tiny valid command line (`BASES`, cheap enough to succeed in a second or two) with
one value replaced by one of its class's hostile values (`PROBES`). Whatever happens, the run
must keep the contract (`check`): exit 0 or 2 and never a traceback; a refusal is one line and
leaves nothing new on disk; a success writes nothing non-finite; a user's file is never
removed. `tests/test_hostile_values.py` draws probes with hypothesis; `benchmarks/
bench_hardening.py` runs every one of them and counts the outcomes per class.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from dynshift import data as D
from dynshift.cli import main

TARGET = "hv/hopper/random-v0"
SOURCE = "hv/hopper-morph/random-v0"

# one tiny valid command line per command; {dir} is a fresh folder, {x} the probed value
BASES: dict[str, str] = {
    "make-env": "make-env hopper --shift {x} --out {dir}/env",
    "collect": "collect --env hopper --quality random --size 60 --dataset-id {id} --seed {x}",
    "collect-sac": "collect --env hopper --quality random --size 60 --dataset-id {id} --sac {x}",
    "collect-size": "collect --env hopper --quality random --dataset-id {id} --size {x}",
    "collect-id": "collect --env hopper --quality random --size 60 --dataset-id {x}",
    "filter-set": f"filter --source {SOURCE} --target {TARGET} --output {{id}} --set "
    "updates=5 --set {x}",
    "filter-xi": f"filter --source {SOURCE} --target {TARGET} --output {{id}} --set updates=5 "
    "--xi {x}",
    "train-iql": f"train --target {TARGET} --method target-only --steps 4 --eval-every 2 "
    "--eval-episodes 1 --iql hidden=8,8 --out {dir}/run --iql {x}",
    "train-alpha": f"train --target {TARGET} --source {SOURCE} --method mix --steps 4 "
    "--eval-every 2 --eval-episodes 1 --iql hidden=8,8 --out {dir}/run --alpha {x}",
    "train-seeds": f"train --target {TARGET} --method target-only --steps 4 --eval-every 2 "
    "--eval-episodes 1 --iql hidden=8,8 --out {dir}/run --seeds {x}",
    "leaderboard": "leaderboard --scorer {x} --case hopper/nope --out {dir}/board",
    "publish": f"publish {TARGET} --out {{dir}}/bundle --license {{x}}",
    "info": "info {x}",
    "unit": "unit --seed 0 --size 600 --budget 20 --horizon 40 --eval-every 10 --work {dir}/w "
    "--results {dir}/r --shift {x}",
    "subset-fraction": f"subset {TARGET} --dataset-id {{id}} --fraction {{x}}",
    "subset-transitions": f"subset {TARGET} --dataset-id {{id}} --transitions {{x}}",
    "label": f"label {SOURCE} --output {{id}} --target-env {{x}}",
    "export": f"export {TARGET} {{x}}",
    "import": "import {x} --env hopper --dataset-id {id}",
    "collect-policy": "collect --env hopper --quality medium --size 60 --dataset-id {id} "
    "--policy-file {x}",
    "pipeline": "pipeline run {x} --dry-run",
    "compare": "compare {x}",
    "export-policy": f"export-policy {TARGET} {{dir}}/p.safetensors --workdir {{x}}",
    "envs": "envs --env {x}",
    "demo": "demo --workdir {dir}/demo --sac-steps 300 --target-size 200 --xi {x}",
    "expert-unit": "expert-unit --env hopper --sac total_steps=300 --sac learning_starts=100 "
    "--sac eval_every=150 --sac eval_episodes=1 --workdir {dir}/w --results {dir}/r "
    "--milestone {x}",
}

NUMBERS = ["-1", "0", "nan", "inf", "-inf", "1e308", "1e20", "2147483648", "x", ""]
SAC = "net_arch=1000000000 batch_size=1e23 learning_rate=1e308 learning_rate=nan total_steps=-1"
SAC += " gamma=2 tau=nan"
SCORER = "train_threads=100000 hidden=1000000000 lr=nan lr=1e308 updates=1e20 batch=0"
IQL = "hidden=1000000000 max_adv_weight=1e308 batch=1e20 lr=1e308 beta=nan expectile=2"
IQL += " reward_multiplier=inf"
SHIFTS = "gravity=1e308x mass:foot=1e308x mass:foot=1e-300x damping:thigh_joint=1e308x"
SHIFTS += " body-pos:foot=1e30,0,0 action-noise:0=1e308 gravity=nanx ; mass:foot=0.5x"
IDS = ["../../etc/x-v0", "hopper-v0", "A/B-v0", "", f"x/{'a' * 300}-v0", "x/y", "x/y-v"]
IDS += ["x/y-v0\n"]
SCORERS = "..foo:bar : :x os:system builtins:print json:loads no_module:X bogus"
LICENSES = ["", "mit\ntags: [x]", "bogus-1.0", "MIT OR Apache-2.0", "cc-by-4.0"]
IMPORTS = "{files}/complex.hdf5 {files}/softloop.hdf5 {files}/lying.hdf5 {files}/extlink.hdf5"
IMPORTS += " /dev/zero /etc/hostname {files}/ok.hdf5"
POLICIES = "{files}/nanpolicy.safetensors {files}/deep.safetensors {files}/noenv.safetensors"
POLICIES += " /dev/zero hopper-medium"
RECIPES = {  # hostile recipes: a step value its command refuses, a root workdir, an alias bomb
    "negsize": "steps:\n  - id: d\n    run: collect\n    with: {env: hopper, quality: random, "
    "dataset-id: x/y-v0, size: -5}\n",
    "rootwork": "workdir: /\nsteps:\n  - id: d\n    run: collect\n    with: {env: hopper, "
    "quality: random, dataset-id: x/y-v0}\n",
    "deep": "steps: " + "[" * 5000 + "]" * 5000 + "\n",
    "bomb": "\n".join(
        ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
        + [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
    )
    + "\nsteps: [1]\n",
}
NUMERIC = ("train-alpha", "filter-xi", "collect-size", "collect", "subset-fraction")

# class -> (base, values); every value is one argument (spaces and newlines included)
PROBES: dict[str, tuple[tuple[str, list[str]], ...]] = {
    "unbounded settings": (
        ("collect-sac", SAC.split()),
        ("filter-set", SCORER.split()),
        ("train-iql", IQL.split()),
        ("expert-unit", ["-1", "0", "7", "1e20", "nan", "300"]),
    ),
    "non-finite numbers": (
        *((base, NUMBERS) for base in NUMERIC),
        ("demo", ["nan", "inf", "0", "2", "-1", "1e308"]),  # each refused: no demo runs
    ),
    "shifts past physics": (("make-env", ["", *SHIFTS.split()]), ("unit", ["", ";", " "])),
    "names and ids": (
        ("collect-id", IDS),
        ("info", ["../../etc/passwd-v0", "hopper-v0", "", "x/none-v0"]),
        ("train-seeds", ["0,,1", ",", "0,0", "x", "-1", "0 1"]),
        ("envs", ["", "nope", "../hopper", "hopper"]),
        ("subset-transitions", ["-1", "0", "1e20", "x", "999999999"]),
        ("label", ["", "nope", "../x", "hopper-morph"]),
        ("export", ["/dev/null", "/proc/dynshift/x.hdf5", "", "/"]),
    ),
    "outside scorers and licenses": (("leaderboard", SCORERS.split()), ("publish", LICENSES)),
    "damaged files": (
        ("import", IMPORTS.split()),
        ("collect-policy", POLICIES.split()),
        ("pipeline", [f"{{files}}/{name}.yaml" for name in RECIPES] + ["/dev/zero", ""]),
        ("compare", ["/", "/dev/null", "{files}", ""]),
        ("export-policy", ["/dev/null", "/", "", "{files}"]),
    ),
}


@dataclass(frozen=True)
class Probe:
    """One command line with one hostile value."""

    kind: str
    base: str
    value: str

    def args(self, folder: Path, dataset_id: str, files: Path) -> list[str]:
        parts = BASES[self.base].split()
        filled = [p.replace("{dir}", str(folder)).replace("{id}", dataset_id) for p in parts]
        value = self.value.replace("{files}", str(files))
        return [value if p == "{x}" else p for p in filled]


def every_probe() -> Iterator[Probe]:
    for kind, groups in PROBES.items():
        for base, values in groups:
            for value in values:
                yield Probe(kind, base, value)


def prepare(root: Path) -> Path:
    """The two datasets the bases read and a folder of the user's own; returns that folder."""
    from tests.helpers import write_random

    os.environ["MINARI_DATASETS_PATH"] = str(root / "minari")
    write_random(TARGET, "hopper", n=200)
    write_random(SOURCE, "hopper-morph", n=200, seed=1)
    mine = root / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    _damaged_files(root / "files")
    return mine


def _damaged_files(files: Path) -> None:
    """The damaged imports and policy files (`tests.helpers`), and hostile recipes."""
    from tests.helpers import write_damaged_files

    write_damaged_files(files)
    for name, text in RECIPES.items():
        (files / f"{name}.yaml").write_text(text)


def _files(root: Path) -> set[str]:
    return {str(p) for p in root.rglob("*")}


def run(probe: Probe, root: Path, mine: Path, n: int) -> str:
    """Runs the probe under `root` (prepared); returns its outcome ("ok" or "refused"), or
    raises AssertionError naming what broke the contract."""
    folder = root / f"p{n}"
    dataset_id = f"hv/out/p{n}-v0"
    before = _files(root)
    args = probe.args(folder, dataset_id, root / "files")
    result = CliRunner().invoke(main, args, prog_name="dynshift")
    output = result.output
    where = f"{probe.base} {probe.value!r}: exit {result.exit_code}\n{output}"
    assert result.exit_code in (0, 2), where
    assert "Traceback" not in output, where
    assert (mine / "thesis.tex").read_text() == "years of work", where
    if result.exit_code == 2:
        assert output.count("\n") == 1 and output.startswith("error: "), where
        assert _files(root) == before, f"{where}\nwrote {sorted(_files(root) - before)}"
        return "refused"
    _check_finite(folder, dataset_id, where)
    return "ok"


def _check_finite(folder: Path, dataset_id: str, where: str) -> None:
    """What a successful probe wrote holds no NaN or infinity."""
    if D.dataset_exists(dataset_id):
        assert not D.read_transitions(D.load(dataset_id)).non_finite(), where
    for run_json in folder.rglob("run.json"):
        record = json.loads(run_json.read_text())
        score = record.get("final_normalised_score")
        assert score is None or math.isfinite(score), where
    for metrics in folder.rglob("metrics.csv"):
        rows = np.genfromtxt(metrics, delimiter=",", names=True)
        assert all(np.isfinite(rows[name]).all() for name in rows.dtype.names or ()), where
