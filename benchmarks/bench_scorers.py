"""Which scorer follows dynamics rather than behaviour: every scorer against ground-truth labels.

Every source transition carries its true dynamics gap to stock Hopper-v5 (`--label-target`
labels: the same state and action replayed in the target model). Three kinds of data:

* demo: the `dynshift demo` datasets (medium target of one SAC run, the replay buffer of
  another SAC run in hopper-morph), xi = 0.25. Target and source differ in behaviour.
* same behaviour: one SAC policy records the target and a source of half stock and half
  shifted transitions (big head, broken joints, foot mass), xi = 0.5
  (the mixtures of the former bench_filter_quality.py, now with labels).
* different behaviour: the same target; the half stock / half broken-joints source is
  recorded by the policy of a second SAC run (another seed), xi = 0.5.

Reported per scorer: precision of the kept set against the xi fraction with the smallest gaps
(random ~ xi, oracle 1), Spearman(score, -gap), ROC AUC of held-out target over source scores,
the saturation statistic of the filter report (spread of the middle 90% of source scores over
the target-source median gap; < 0.01 is flagged) and the kept set's mean gap over the source's.

    python benchmarks/bench_scorers.py --demo-minari DIR --sac-dir DIR [--n 20000]
        [--only demo,same-morph,...] [--results FILE.json] [--write docs/benchmarks.md]

Results are appended to the JSON file row by row, so a killed run resumes where it stopped.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_envs import write_section

import dynshift
from dynshift.core.transitions import Transitions, concatenate
from dynshift.data.labels import Labeller, target_env
from dynshift.data.rollouts import recorded_rollout
from dynshift.data.sac import SACConfig, SACRun, sampling
from dynshift.filtering.select import label_agreement, roc_auc, saturation, select_top
from dynshift.scoring import make_scorer
from dynshift.scoring.registry import SCORERS as REGISTERED

SECTION = "## Scorers against ground-truth dynamics labels (bench_scorers.py)"
CONTROLS = ("random", "oracle")
# Every registered scorer, the controls last (its table's row order).
SCORERS = tuple(n for n in REGISTERED if n not in CONTROLS) + CONTROLS
SAME = {"same-morph": "hopper-morph", "same-broken": "hopper-broken", "same-mass": "hopper-mass"}


def labelled(env_name: str, actor, n: int, seed: int) -> Transitions:
    """`n` transitions of `actor` (sampled) in an env, with gap labels against stock Hopper."""
    env = dynshift.make_env(env_name)
    labeller = Labeller(env, target_env("hopper"))
    data, _ = recorded_rollout(env, sampling(actor, seed), n, seed, labeller)
    return data.with_gaps(labeller.labels(data.next_observations).gaps)


def sac_actor(sac_dir: Path, seed: int, steps: int):
    sac = SACConfig(
        total_steps=steps, learning_starts=steps // 4, eval_every=steps // 4, eval_episodes=3
    )
    run = SACRun(sac_dir, "hopper", "", seed, sac)
    state = run.train()
    return run.load_policy(state.steps), state.evals[-1]["return"]


def datasets(args: argparse.Namespace) -> dict[str, tuple[Transitions, Transitions, float]]:
    """name -> (target, labelled source, xi)."""
    wanted = set(args.only.split(",")) if args.only else None
    out: dict[str, tuple[Transitions, Transitions, float]] = {}
    if wanted is None or "demo" in wanted:
        os.environ["MINARI_DATASETS_PATH"] = str(args.demo_minari)
        from dynshift.data.minari_io import load, read_transitions

        target = read_transitions(load("dynshift-demo/hopper/medium-v0"))
        source = read_transitions(load("dynshift-demo/hopper-morph/replay-v0"))
        assert source.gaps is not None, "collect the demo with this dynshift (labelled source)"
        out["demo"] = (target, source, 0.25)
    names = [*SAME, "different-broken"]
    if wanted is not None:
        names = [n for n in names if n in wanted]
    if not names:
        return out
    actor, _ = sac_actor(args.sac_dir, 0, args.sac_steps)
    target = labelled("hopper", actor, args.n, seed=1).with_gaps(None)
    for name in names:
        if name in SAME:
            parts = [labelled("hopper", actor, args.n, 2), labelled(SAME[name], actor, args.n, 3)]
        else:
            other, _ = sac_actor(args.sac_dir, 1, args.sac_steps)
            parts = [
                labelled("hopper", other, args.n, 4),
                labelled("hopper-broken", other, args.n, 5),
            ]
        out[name] = (target, concatenate(parts), 0.5)
    return out


def measure(name: str, target: Transitions, source: Transitions, xi: float, seed: int) -> dict:
    scorer = make_scorer(name, seed=seed)
    start = time.perf_counter()
    scorer.fit(target, source)
    scores = scorer.score(source)
    held = scorer.held_out if scorer.held_out is not None else target
    target_scores = scorer.score(held)
    keep, _ = select_top(scores, xi)
    assert source.gaps is not None
    agreement = label_agreement(scores, source.gaps, keep)
    return {
        "scorer": name,
        "precision": agreement["precision"],
        "random_precision": agreement["random_precision"],
        "spearman": agreement["spearman_score_vs_negative_gap"],
        "auc": roc_auc(target_scores, scores),
        "saturation": saturation(scores, target_scores),
        "kept_over_source_gap": agreement["kept_over_source_gap"],
        "mean_source_score": float(scores.mean()),
        "seed": seed,
        "seconds": time.perf_counter() - start,
    }


def render(rows: list[dict], args: argparse.Namespace) -> str:
    lines = [
        SECTION,
        "",
        f"{date.today()}, {platform.machine()}, {os.cpu_count()} cores. Command: "
        f"`python benchmarks/bench_scorers.py` (SAC {args.sac_steps} steps per behaviour policy, "
        f"{args.n} transitions per part; demo: `dynshift demo` defaults). Default settings "
        "of every scorer, seed 0. Precision: share of the kept set among the xi fraction with "
        "the smallest true gaps (random about xi). Saturation < 0.01 is what the filter "
        "report flags.",
        "",
        "| data | xi | scorer | precision | Spearman(score, -gap) | AUC | saturation "
        "| kept / source gap | fit + score (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['data']} | {r['xi']:g} | {r['scorer']} | {r['precision']:.3f} | "
            f"{r['spearman']:.3f} | {r['auc']:.3f} | {r['saturation']:.3g} | "
            f"{r['kept_over_source_gap']:.2f} | {r['seconds']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def render_seeds(rows: list[dict]) -> str:
    """Scorers measured over several seeds: the spread, and the sign of DARA's correction."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["data"], r["scorer"]), []).append(r)
    multi = {k: v for k, v in groups.items() if len(v) > 1}
    if not multi:
        return ""
    lines = [
        "",
        "Over seeds (one scorer per seed; for `dara` the mean source score is its mean reward "
        "correction delta):",
        "",
        "| data | scorer | seeds | precision | Spearman | mean source score per seed |",
        "|---|---|---|---|---|---|",
    ]
    for (data, name), group in multi.items():
        prec = [g["precision"] for g in group]
        rho = [g["spearman"] for g in group]
        means = ", ".join(f"{g['mean_source_score']:+.3g}" for g in group)
        lines.append(
            f"| {data} | {name} | {len(group)} | {np.mean(prec):.3f} +- {np.std(prec):.3f} | "
            f"{np.mean(rho):.3f} +- {np.std(rho):.3f} | {means} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--demo-minari", type=Path, default=Path("bench-work/minari"))
    parser.add_argument("--sac-dir", type=Path, default=Path("bench-work/sac"))
    parser.add_argument("--sac-steps", type=int, default=20000)
    parser.add_argument("--n", type=int, default=20000, help="transitions per part")
    parser.add_argument("--only", default="", help="comma list of data names")
    parser.add_argument("--scorers", default=",".join(SCORERS))
    parser.add_argument("--seeds", type=int, default=1, help="seeds per scorer (0, 1, ...)")
    parser.add_argument("--results", type=Path, default=Path("bench-work/scorers.json"))
    parser.add_argument("--write", type=Path, default=None)
    parser.add_argument("--render-only", action="store_true")
    args = parser.parse_args()
    done = json.loads(args.results.read_text()) if args.results.exists() else []
    if not args.render_only:
        for data_name, (target, source, xi) in datasets(args).items():
            for name, seed in itertools.product(args.scorers.split(","), range(args.seeds)):
                if any(
                    (r["data"], r["scorer"], r.get("seed", 0)) == (data_name, name, seed)
                    for r in done
                ):
                    continue
                row = {"data": data_name, "xi": xi, **measure(name, target, source, xi, seed)}
                print(row, file=sys.stderr)
                done = json.loads(args.results.read_text()) if args.results.exists() else []
                done.append(row)
                args.results.write_text(json.dumps(done, indent=1))
    order = ["demo", *SAME, "different-broken"]
    done.sort(key=lambda r: (order.index(r["data"]), SCORERS.index(r["scorer"]), r.get("seed", 0)))
    text = render([r for r in done if r.get("seed", 0) == 0], args) + render_seeds(done)
    print(text)
    if args.write:
        write_section(args.write, text)


if __name__ == "__main__":
    main()
