"""The filter report: what the scorer saw and what it kept, for a person to inspect.

A folder with ``scores.png`` (source scores against held-out target scores, with the
threshold), ``kept_per_episode.png`` and ``kept_per_episode.csv`` (the kept fraction of every
source episode), for a labelled source ``score_vs_gap.png`` (every source row's score against
its true dynamics gap, kept rows marked: the picture to look at before trusting a curated
set), and ``summary.md``. Written to a temp folder and renamed into place.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dynshift.core.files import atomic_dir
from dynshift.filtering.filter import FilterOutcome


def kept_per_episode(outcome: FilterOutcome) -> np.ndarray:
    """The kept fraction of every source episode."""
    return np.array([outcome.keep[a:b].mean() for a, b in outcome.source.episode_bounds()])


def _plots(outcome: FilterOutcome, folder: Path, fractions: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    bins: list[float] = np.linspace(
        min(outcome.scores.min(), outcome.target_scores.min()),
        max(outcome.scores.max(), outcome.target_scores.max()),
        60,
    ).tolist()
    ax.hist(outcome.scores, bins=bins, density=True, alpha=0.6, label="source")
    ax.hist(
        outcome.target_scores,
        bins=bins,
        density=True,
        alpha=0.6,
        label=outcome.metadata["target_scores_on"],
    )
    ax.axvline(
        outcome.threshold,
        color="k",
        linestyle="--",
        label=f"threshold (xi={outcome.metadata['xi']:g})",
    )
    ax.set_xlabel(f"score ({outcome.metadata['scorer']['scorer']})")
    ax.set_ylabel("density")
    ax.legend()
    fig.tight_layout()
    fig.savefig(folder / "scores.png", dpi=110)
    plt.close(fig)
    if outcome.source.gaps is not None:
        _score_vs_gap(outcome, folder / "score_vs_gap.png")
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.bar(np.arange(len(fractions)), fractions, width=1.0)
    ax.set_xlabel("source episode")
    ax.set_ylabel("kept fraction")
    ax.set_ylim(0, 1)
    fig.tight_layout()
    fig.savefig(folder / "kept_per_episode.png", dpi=110)
    plt.close(fig)


def _score_vs_gap(outcome: FilterOutcome, path: Path) -> None:
    """Score against true gap (at most 20000 rows drawn evenly), kept rows in another colour."""
    import matplotlib.pyplot as plt

    assert outcome.source.gaps is not None
    rows = np.linspace(0, len(outcome.scores) - 1, min(len(outcome.scores), 20000)).astype(int)
    gaps, scores, keep = outcome.source.gaps[rows], outcome.scores[rows], outcome.keep[rows]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.scatter(gaps[~keep], scores[~keep], s=2, alpha=0.3, color="grey", label="dropped")
    ax.scatter(gaps[keep], scores[keep], s=2, alpha=0.5, color="tab:green", label="kept")
    ax.axhline(outcome.threshold, color="k", linestyle="--", linewidth=1)
    ax.set_xscale("symlog", linthresh=max(1e-4, float(np.quantile(gaps, 0.05)) or 1e-4))
    ax.set_xlabel("true dynamics gap (label)")
    ax.set_ylabel(f"score ({outcome.metadata['scorer']['scorer']})")
    ax.legend(markerscale=4)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


SATURATED = 0.01  # `dynshift.filtering.select.saturation` below this: the note is given


def saturation_note(metadata: dict[str, Any]) -> str | None:
    """A warning when the source scores are nearly all equal, else None.

    A scorer that separates the domains completely (often because the two datasets also come
    from different behaviour policies) pushes every source score to its floor; the top-xi cut
    is then decided by differences far smaller than the domain gap. The measure is the spread
    of the middle 90% of source scores relative to the gap between the target and source
    medians; below 1% the note is given.
    """
    src, tgt = metadata["scores"], metadata["target_scores"]
    gap = abs(tgt["median"] - src["median"])
    spread = src["q95"] - src["q05"]
    if gap == 0 or spread >= SATURATED * gap:
        return None
    return (
        f"- **saturated**: the middle 90% of source scores spans {spread:.3g}, "
        f"{spread / gap:.2%} of the target-source gap ({gap:.3g}); which source transitions "
        "are kept is decided by small differences, not by a graded match to the target. "
        "Check that both datasets come from similar behaviour policies."
    )


def separation_note(metadata: dict[str, Any]) -> str | None:
    """A warning when single transitions separate the datasets almost perfectly, else None.

    A dynamics shift alone rarely makes every transition tell its domain by how it moves;
    near-perfect separation means the datasets also differ in what they visit: a behaviour gap
    (different policies), or the states a shift makes one policy reach. The second survives
    behaviour matching: on a behaviour-matched Hopper foot-mass source the paper's scorer still
    separated at AUC 0.995 and kept transitions with larger true gaps (docs/results.md).
    """
    auc = metadata["separation_auc"]
    if auc < 0.99:
        return None
    return (
        f"- **near-perfect separation** (AUC {auc:.3f}): the datasets differ in what they visit, "
        "through a behaviour gap (different policies) or the states the shift makes a policy "
        "reach, and a scorer can rank by that instead of the dynamics. Check what was kept "
        "against labels (`--label-target`); a behaviour-matched source (`dynshift collect "
        "--behaviour-from TARGET_ID`) removes only the first cause."
    )


def label_lines(metadata: dict[str, Any]) -> list[str]:
    """The selection against the source's ground-truth labels (none without labels)."""
    labels = metadata.get("labels")
    if not labels:
        return []
    lines = [
        f"- against the ground-truth gap labels ({labels['label_target_id']}): precision "
        f"{labels['precision']:.3f} (random {labels['random_precision']:.3f}, oracle 1), "
        f"Spearman(score, -gap) {labels['spearman_score_vs_negative_gap']:.3f}, kept mean gap "
        f"{labels['kept_mean_gap']:.4g} vs source {labels['source_mean_gap']:.4g} "
        f"({labels['kept_over_source_gap']:.2f}x)"
    ]
    if not labels["label_target_is_target_env"]:
        lines.append(
            "- the labels were made against another env than the target dataset's: the "
            "precision above measures closeness to that env"
        )
    return lines


def composition_line(metadata: dict[str, Any]) -> str | None:
    """What the kept rows hold besides their dynamics: reward and terminal share against the
    source's and the target's (None for a record made before they were kept)."""
    held = metadata.get("composition")
    if not held:
        return None
    kept, source, target = held["kept"], held["source"], held["target"]
    return (
        f"- the kept rows besides their dynamics: mean reward {kept['reward']:.3g} (source "
        f"{source['reward']:.3g}, target {target['reward']:.3g}), terminal share "
        f"{kept['terminal']:.2%} (source {source['terminal']:.2%}, target {target['terminal']:.2%})"
    )


def notes(metadata: dict[str, Any]) -> list[str]:
    """Every warning and label line a filter run deserves, for the CLI and the report."""
    found = [saturation_note(metadata), separation_note(metadata)]
    held = composition_line(metadata)
    return [n for n in found if n] + label_lines(metadata) + ([held] if held else [])


def _summary(outcome: FilterOutcome, fractions: np.ndarray) -> str:
    m = outcome.metadata
    fit = m["fit"]
    lines = [
        f"# Filter report: {m['source']['id']} against {m['target']['id']}",
        "",
        f"- scorer: `{m['scorer']['scorer']}`; xi = {m['xi']:g}; mode: {m['mode']}",
        f"- kept {m['kept']} of {m['source_transitions']} source transitions "
        f"(score >= {m['threshold']:.6g})",
        f"- source scores: mean {m['scores']['mean']:.4g}, median {m['scores']['median']:.4g}; "
        f"{m['target_scores_on']} scores: mean {m['target_scores']['mean']:.4g}, "
        f"median {m['target_scores']['median']:.4g}",
        f"- separation (ROC AUC of target over source scores): {m['separation_auc']:.3f}. "
        "0.5 means the scorer cannot tell the domains apart from single transitions: either "
        "the shift is small there or the scorer did not learn it; 1.0 means fully separated.",
    ]
    lines += notes(m)
    if "I_NCE" in fit:
        lines.append(
            f"- I_NCE = log(K-1) - L_NCE on held-out target data: {fit['I_NCE']:.4f} "
            f"(L_NCE {fit['L_NCE']:.4f}), a lower bound on the MI gap"
        )
    if "fit_seconds" in fit:
        lines.append(f"- training: {fit['fit_seconds']:.1f} s")
    lines += [
        f"- source episodes: {len(fractions)}; kept fraction per episode: mean "
        f"{fractions.mean():.3f}, {np.mean(fractions == 0):.1%} dropped entirely, "
        f"{np.mean(fractions == 1):.1%} kept entirely",
        "",
        "![scores](scores.png)",
        "",
        "![kept per episode](kept_per_episode.png)",
        "",
    ]
    if outcome.source.gaps is not None:
        lines += ["![score against true gap](score_vs_gap.png)", ""]
    return "\n".join(lines)


def write_report(outcome: FilterOutcome, out: Path) -> Path:
    """Writes the report folder `out` (plots, per-episode CSV, summary.md), atomically."""
    fractions = kept_per_episode(outcome)

    def fill(folder: Path) -> None:
        folder.mkdir(parents=True)
        _plots(outcome, folder, fractions)
        rows = "\n".join(f"{i},{f:.6f}" for i, f in enumerate(fractions))
        (folder / "kept_per_episode.csv").write_text("episode,kept_fraction\n" + rows + "\n")
        (folder / "summary.md").write_text(_summary(outcome, fractions))

    atomic_dir(Path(out), fill, replace=True, kind="filter-report")
    return Path(out)
