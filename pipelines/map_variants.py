"""The velocity map's feature sets, on one board case: why `model-shared-map` maps what it maps.

One fit of the shared model (`model-shared-gap`'s defaults, the scorer seed `--seed`) on a
full-board case (seed 0's draw, as `mass_judge.py --case` records it). On every source row:
its change dv = (s' - s) / sigma, the predicted gap h and the residual r under f_S + h, all in
the label's units. Each variant maps a feature set to r (or to h) by least squares over the
source rows and scores minus the RMS of the fitted value; the rows are judged at xi = 0.25
against the labels, as the board judges a scorer. One row per variant is appended to `--out`.

With `--kind ceilings` nothing is fitted: each ceiling maps a feature set to the true gap vector
(s' - s'_T, from the labels' s'_T, in the labels' units) by least squares on a random half of
the source rows and is judged on the other half. It bounds what a map of that form could keep
if its response carried no model error: how much of the gap is a function of those features.
With `--kind network-ceilings` each ceiling is instead a network of f_S's size (2 x 256, f_S's
step size and schedule) fitted to the true gap vector on the first 1e4 or 5e4 rows of that
half: what a learned model of the gap could keep if it were given the gap itself as its label,
which no scorer is (a scorer sees the target's s', and reads the gap as the difference of two
fits, each with its own error). With `--kind splits` the fit's residual r = h + e_S (the
predicted gap h and f_S's own error e_S) is judged with the head's error h - d taken out by
the labels' true gap d.

    python pipelines/map_variants.py --case hopper/mixture-morph \\
        --out docs/results/mass-error-v2/map-variants.jsonl
    python pipelines/map_variants.py --kind ceilings --case hopper/mass-paper \\
        --out docs/results/mass-error-v2/map-ceilings.jsonl
    python pipelines/map_variants.py --kind network-ceilings --case hopper/mass-paper \\
        --out docs/results/mass-error-v2/map-ceilings.jsonl
    python pipelines/map_variants.py --kind splits --case hopper/mass-paper \\
        --out docs/results/mass-error-v2/map-splits.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).parent))
from mass_judge import append_row, case_data

from dynshift.core.nets import as_tensor, mlp
from dynshift.data.labels import TARGET_NEXT_KEY, label_scale
from dynshift.data.minari_io import load, read_step_info
from dynshift.filtering.select import label_agreement, select_top
from dynshift.scoring import make_scorer

Parts = dict[str, np.ndarray]


def rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt((x**2).mean(axis=1))


def mapped(features: np.ndarray, response: np.ndarray) -> np.ndarray:
    """Minus the RMS of the least-squares fit of `response` from `features`."""
    coef, *_ = np.linalg.lstsq(features, response, rcond=None)
    return -rms(features @ coef)


def size(p: Parts) -> np.ndarray:
    """|h| of each row relative to its mean over the source (a column)."""
    return (rms(p["h"]) / rms(p["h"]).mean())[:, None]


VARIANTS: dict[str, Callable[[Parts], np.ndarray]] = {
    "h (model-shared-gap)": lambda p: -rms(p["h"]),
    "r (model-shared)": lambda p: -rms(p["r"]),
    "dv -> r": lambda p: mapped(p["dv"], p["r"]),
    "dv -> h": lambda p: mapped(p["dv"], p["h"]),
    "[dv, h] -> r": lambda p: mapped(np.c_[p["dv"], p["h"]], p["r"]),
    "[dv * |h|, h] -> r": lambda p: mapped(np.c_[p["dv"] * size(p), p["h"]], p["r"]),
    "[dv, h, dv * |h|] -> r (model-shared-map)": lambda p: mapped(
        np.c_[p["dv"], p["h"], p["dv"] * size(p)], p["r"]
    ),
}


def state_linear(p: Parts) -> np.ndarray:
    """[1, s, dv, s * dv] with s standardised over the source: a map whose matrix is linear in
    the state, as the inertia matrix is smooth in the pose."""
    s = (p["s"] - p["s"].mean(axis=0)) / (p["s"].std(axis=0) + 1e-8)
    outer = (s[:, :, None] * p["dv"][:, None, :]).reshape(len(s), -1)
    return np.c_[np.ones((len(s), 1)), s, p["dv"], outer]


CEILINGS: dict[str, Callable[[Parts], np.ndarray]] = {
    "dv -> gap (one matrix)": lambda p: p["dv"],
    "[1, s, dv, s * dv] -> gap (a matrix linear in s)": state_linear,
}
# a network's inputs (each standardised over the source) and the labelled rows it fits
NETWORK_CEILINGS: dict[str, tuple[Callable[[Parts], np.ndarray], int]] = {
    f"network, ({inputs}) -> gap, {rows} labelled rows": (features, rows)
    for inputs, features in (
        ("s, a", lambda p: np.c_[p["s"], p["a"]]),
        ("s, a, dv", lambda p: np.c_[p["s"], p["a"], p["dv"]]),
    )
    for rows in (10_000, 50_000)
}
HALF_SEED = 0  # the random half of the source rows a ceiling is fitted on
NETWORK = {"hidden": (256, 256), "updates": 15_000, "lr": 3e-3, "batch": 256}  # f_S's recipe


def fitted_half(rows: int) -> np.ndarray:
    """The random half of the rows a ceiling is fitted on (a mask)."""
    return np.random.default_rng(HALF_SEED).random(rows) < 0.5


def ceiling_scores(features: np.ndarray, gap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minus the RMS of a least-squares map to the true gap, fitted on a random half of the
    rows; the scores of the other half and which rows those are."""
    fit = fitted_half(len(gap))
    coef, *_ = np.linalg.lstsq(features[fit], gap[fit], rcond=None)
    return -rms(features[~fit] @ coef), ~fit


def network_ceiling_scores(
    features: np.ndarray, gap: np.ndarray, rows: int
) -> tuple[np.ndarray, np.ndarray]:
    """Minus the RMS of a network's prediction of the true gap, fitted on the first `rows` of
    the random half (seeded); the scores of the other half and which rows those are."""
    fit = fitted_half(len(gap))
    x = torch.as_tensor((features - features.mean(axis=0)) / (features.std(axis=0) + 1e-8))
    x, y = x.float(), torch.as_tensor(gap).float()
    train = torch.as_tensor(np.flatnonzero(fit)[:rows])
    gen = torch.Generator().manual_seed(HALF_SEED)
    torch.manual_seed(HALF_SEED)
    net: nn.Module = mlp(x.shape[1], NETWORK["hidden"], y.shape[1], "relu")
    opt = torch.optim.Adam(net.parameters(), lr=NETWORK["lr"])
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, NETWORK["updates"])
    for _ in range(NETWORK["updates"]):
        batch = train[torch.randint(len(train), (NETWORK["batch"],), generator=gen)]
        loss = (net(x[batch]) - y[batch]).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        schedule.step()
    with torch.inference_mode():
        return -rms(net(x[~fit]).double().numpy()), ~fit


# r = h + e_S: the predicted gap h = d + (h - d) and f_S's own error e_S = s' / sigma - f_S.
# With the labels' d, each part of the residual's error can be taken out on its own.
SPLITS: dict[str, Callable[[Parts], np.ndarray]] = {
    "h = d + (h - d), the predicted gap": lambda p: -rms(p["h"]),
    "r = h + e_S, the residual": lambda p: -rms(p["r"]),
    "d + e_S: the head's error taken out": lambda p: -rms(p["d"] + p["r"] - p["h"]),
    "[1, s, dv, s * dv] -> d + e_S": lambda p: mapped(state_linear(p), p["d"] + p["r"] - p["h"]),
}

VARIANTS_BLOCK = ("<!-- map-variants: {} -->", "<!-- end map-variants -->")
CEILINGS_BLOCK = ("<!-- map-ceilings: {} -->", "<!-- end map-ceilings -->")
SPLITS_BLOCK = ("<!-- map-splits: {} -->", "<!-- end map-splits -->")


def variants_table(path: Path) -> str:
    """The variants' precision, one column per case judged (in the order judged)."""
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    cases = list(dict.fromkeys(f"{r['case']} (seed {r['seed']})" for r in rows))
    by = {(r["variant"], f"{r['case']} (seed {r['seed']})"): r["precision"] for r in rows}
    lines = ["| features -> response | " + " | ".join(cases) + " |", "|---|" + "---|" * len(cases)]
    for name in dict.fromkeys(r["variant"] for r in rows):
        cells = [f"{by[name, c]:.3f}" if (name, c) in by else "" for c in cases]
        label = name.replace("|", r"\|")  # a bar inside a cell would end it
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def target_next(ids: dict[str, Any]) -> np.ndarray:
    """The labels' s'_T of every source row, in the source's order."""
    return np.concatenate([read_step_info(load(i), TARGET_NEXT_KEY) for i in ids["source"]["ids"]])


def parts(case: str, seed: int, labels: bool = False) -> tuple[Parts, np.ndarray, dict[str, Any]]:
    """The fit's s, dv, h and r on every source row of the case (with `labels`, also the true
    gap d = (s' - s'_T) / sigma in the same units), its gap labels and data ids."""
    ids, target, source = case_data(case)
    scorer = make_scorer("model-shared-gap", seed)
    scorer.fit(target, source)
    s, a, s_next = (
        as_tensor(x) for x in (source.observations, source.actions, source.next_observations)
    )
    with torch.inference_mode():
        dv, h, r = scorer._map_parts(s, a, s_next)
    fitted = {"dv": dv.double().numpy(), "h": h.double().numpy(), "r": r.double().numpy()}
    fitted["s"] = source.observations.astype(np.float64)
    if labels:
        sigma = scorer.scale.sigma.double().numpy()
        fitted["d"] = (source.next_observations - target_next(ids)) / sigma
    return fitted, source.gaps, ids


def label_parts(case: str) -> tuple[Parts, np.ndarray, dict[str, Any]]:
    """The source rows' state s, change dv and true gap vector, in the labels' units (the
    target next observations' spread, as the labels measure the gap), with their gap labels."""
    ids, _, source = case_data(case)
    s_target = target_next(ids)
    sigma = label_scale(s_target.std(axis=0))
    s, s_next = source.observations.astype(np.float64), source.next_observations
    fitted = {"s": s, "a": source.actions.astype(np.float64), "dv": (s_next - s) / sigma,
              "gap": (s_next - s_target) / sigma}  # fmt: skip
    return fitted, source.gaps, ids


def judged(scores: np.ndarray, gaps: np.ndarray) -> float:
    """The precision at xi = 0.25 against the labels, as the board judges a scorer."""
    keep, _ = select_top(scores, 0.25)
    return float(label_agreement(scores, gaps, keep)["precision"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--case", required=True, help="a full-board case, e.g. hopper/mass-paper")
    parser.add_argument("--seed", type=int, default=0, help="the scorer's seed")
    parser.add_argument("--out", type=Path, required=True, help="rows file (appended)")
    parser.add_argument(
        "--kind", choices=("variants", "ceilings", "network-ceilings", "splits"),
        default="variants",
        help="the maps of r (VARIANTS), the maps fitted to the labels (CEILINGS, no model "
        "fitted), networks fitted to the labels (NETWORK_CEILINGS), or the residual with each "
        "part of its error taken out (SPLITS)",
    )  # fmt: skip
    args = parser.parse_args()
    if args.kind in ("ceilings", "network-ceilings"):
        fitted, gaps, ids = label_parts(args.case)
        torch.set_num_threads(1)
        if args.kind == "ceilings":
            rows = {n: ceiling_scores(f(fitted), fitted["gap"]) for n, f in CEILINGS.items()}
        else:
            rows = {
                n: network_ceiling_scores(f(fitted), fitted["gap"], size)
                for n, (f, size) in NETWORK_CEILINGS.items()
            }
        precisions = {n: judged(scores, gaps[half]) for n, (scores, half) in rows.items()}
    else:
        fitted, gaps, ids = parts(args.case, args.seed, labels=args.kind == "splits")
        chosen = SPLITS if args.kind == "splits" else VARIANTS
        precisions = {n: judged(v(fitted), gaps) for n, v in chosen.items()}
    for name, precision in precisions.items():
        row = {"case": args.case, "seed": args.seed, "variant": name, "precision": precision,
               "target": ids["target"], "source": ids["source"]}  # fmt: skip
        append_row(args.out, row)
        print(f"{args.case} seed {args.seed} {name}: precision {precision:.3f}", flush=True)


if __name__ == "__main__":
    main()
