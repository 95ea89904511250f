"""`dynshift demo`: the whole workflow on a small built-in default, in minutes on 2 cores.

make-env (the paper's big-head Hopper, verified) -> a SAC run in the stock Hopper and one in the
shifted Hopper -> target = medium data of the stock env, source = the shifted run's replay
buffer -> the filter (the default scorer) at xi = 0.25 -> curated dataset and report. The
budgets are far below the paper's (1e6 SAC steps): the point is a working pipeline with real
components, not scores.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from dynshift.core.errors import DynshiftError
from dynshift.core.ranges import SEED
from dynshift.data.collect import CollectConfig, collect
from dynshift.data.sac import ProgressHook, SACConfig
from dynshift.envs.base import BASE_ENVS
from dynshift.envs.presets import PRESETS
from dynshift.envs.variants import build_variant, write_variant
from dynshift.filtering.filter import FilterConfig, FilterOutcome, filter_datasets
from dynshift.filtering.report import write_report
from dynshift.scoring import DEFAULT_SCORER

TARGET_ID = "dynshift-demo/hopper/medium-v0"
SOURCE_ID = "dynshift-demo/hopper-morph/replay-v0"
CURATED_ID = "dynshift-demo/hopper-morph/replay-igdf-v0"


@dataclass(frozen=True)
class DemoConfig:
    """The demo's budgets.

    Attributes:
        workdir: Where the variant, SAC runs, scorer and report go.
        sac_steps: SAC steps of each of the two runs (at least 400).
        target_size: Transitions of the target (medium) dataset.
        xi: Fraction of source transitions the filter keeps.
        filter_updates: Adam updates of the scorer (the paper's 7000).
        seed: Seeds everything.
    """

    workdir: Path = Path("dynshift-demo")
    sac_steps: int = 8000
    target_size: int = 4000
    xi: float = 0.25
    filter_updates: int = 7000
    seed: int = field(default=0, metadata={"range": SEED})

    def __post_init__(self) -> None:
        if self.sac_steps < 400:
            raise DynshiftError(f"--sac-steps must be >= 400, got {self.sac_steps}")

    def sac(self) -> SACConfig:
        """Both runs' SAC settings: a quarter of the budget random, four evaluations."""
        return SACConfig(
            total_steps=self.sac_steps,
            learning_starts=self.sac_steps // 4,
            eval_every=self.sac_steps // 4,
            eval_episodes=3,
        )


def run_demo(
    config: DemoConfig,
    echo: Callable[[str], None] = print,
    progress: ProgressHook | None = None,
) -> FilterOutcome:
    """Runs every stage; demo datasets (ids under dynshift-demo/) are replaced each time."""
    preset = PRESETS["hopper-morph"]
    work = Path(config.workdir)
    variant = build_variant(BASE_ENVS["hopper"], preset.shift, preset=preset)
    write_variant(variant, work / "hopper-morph", force=True)
    echo(f"[1/4] {preset.name}: {preset.description}; {variant.verification.summary()}")
    sac = config.sac()
    target = CollectConfig(
        env="hopper", quality="medium", size=config.target_size, seed=config.seed, sac=sac
    )
    echo(f"[2/4] target: SAC {sac.total_steps} steps in Hopper-v5, then medium data")
    collect(target, TARGET_ID, work / "sac", force=True, progress=progress)
    source = CollectConfig(
        env="hopper-morph", quality="replay", seed=config.seed, sac=sac, label_target="hopper"
    )
    echo(
        f"[3/4] source: SAC {sac.total_steps} steps in {preset.gym_id}, its replay buffer, "
        "labelled with the true gap to Hopper-v5's dynamics"
    )
    collect(source, SOURCE_ID, work / "sac", force=True, progress=progress)
    echo(f"[4/4] filter with the default scorer ({DEFAULT_SCORER}), xi = {config.xi:g}")
    request = FilterConfig(
        source=SOURCE_ID,
        target=TARGET_ID,
        output=CURATED_ID,
        xi=config.xi,
        save_model=work / "scorer",
        seed=config.seed,
        settings={"updates": str(config.filter_updates)},
    )
    outcome = filter_datasets(request, force=True)
    write_report(outcome, work / "report")
    return outcome
