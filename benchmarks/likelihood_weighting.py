"""Why `model` is below random on Walker2d's broken joints (docs/leaderboard.md).

On the leaderboard's walker2d/broken-paper data (seed 0, recorded if missing, as `dynshift
leaderboard` does), one `model` fit: precision at xi = 0.25 of its full log likelihood, of its
quadratic term alone and of its log-std term alone; then, per observation dimension, the
model's mean predicted spread on the source rows against that dimension's share of the
squared gap label.

    MINARI_DATASETS_PATH=... python benchmarks/likelihood_weighting.py
"""

from __future__ import annotations

import numpy as np
import torch

from dynshift.data.minari_io import load, read_step_info
from dynshift.filtering.select import label_agreement, select_top
from dynshift.leaderboard.suite import SUITES, env_cases, read_case, record_case
from dynshift.scoring import make_scorer


def main() -> None:
    torch.set_num_threads(1)
    case = next(c for c in env_cases("walker2d") if c.name == "walker2d/broken-paper")
    ids = record_case(case, SUITES["full"][1], 0)
    target, source = read_case(ids)
    assert source.gaps is not None
    model = make_scorer("model", seed=0)
    model.fit(target, source)
    s, a, s_next = (
        torch.as_tensor(x, dtype=torch.float32)
        for x in (source.observations, source.actions, source.next_observations)
    )
    with torch.no_grad():
        mean, log_std = model._gaussian(s, a)
        z = (model.normalise(s_next) - mean) * torch.exp(-log_std)
    parts = {
        "full log likelihood": np.asarray(model.score(source)),
        "quadratic term alone": (-0.5 * z**2).sum(1).numpy(),
        "log-std term alone": (-log_std).sum(1).numpy(),
    }
    for name, scores in parts.items():
        agreement = label_agreement(scores, source.gaps, select_top(scores, 0.25)[0])
        print(
            f"{name}: precision {agreement['precision']:.3f}, "
            f"Spearman {agreement['spearman_score_vs_negative_gap']:+.3f}"
        )
    target_next = read_step_info(load(ids[1]), "target_next_observation")
    scale = target.next_observations.std(axis=0) + 1e-8
    share = (((source.next_observations - target_next) / scale) ** 2).mean(axis=0)
    share /= share.sum()
    spread = log_std.exp().mean(dim=0).numpy()
    ranks = [np.argsort(np.argsort(v)) for v in (spread, share)]
    top = int(np.argmax(share))
    print(
        f"dimension {top} holds {share[top]:.0%} of the squared gap; its predicted spread "
        f"{spread[top]:.2f}, median over dimensions {np.median(spread):.2f}; Spearman over "
        f"dimensions (spread, share of the gap) {np.corrcoef(*ranks)[0, 1]:+.2f}"
    )


if __name__ == "__main__":
    main()
