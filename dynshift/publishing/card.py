"""The dataset card: what a stranger needs to trust and reuse a dataset, as Markdown.

The front matter follows Hugging Face's dataset-card metadata (license, tags, size category,
task), so the bundle's README.md renders as a card on the Hub; the body is written from the
dataset's own metadata and provenance, never typed by hand: the shift with what it compiles to
and the measured one-step effect, the data's size and returns (raw and normalised with the
references), the filter's settings and results for curated data, and the full provenance.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from dynshift.envs.variants import Variant

SIZE_CATEGORIES = ((1e3, "n<1K"), (1e4, "1K<n<10K"), (1e5, "10K<n<100K"), (1e6, "100K<n<1M"))


@dataclass(frozen=True)
class CardInputs:
    """Everything the card is written from.

    Attributes:
        summary: `dynshift.data.minari_io.summary` of the dataset.
        variant: The dataset's env rebuilt and verified (None for stock dynamics).
        license: SPDX-style license id for the front matter.
        histogram: File name of the kept-score histogram in the bundle, if written.
        scorer_file: File name of the scorer's weights in the bundle, if included.
    """

    summary: dict[str, Any]
    variant: Variant | None
    license: str
    histogram: str | None
    scorer_file: str | None


def size_category(steps: int) -> str:
    """Hugging Face's size bucket for `steps` rows."""
    return next((name for bound, name in SIZE_CATEGORIES if steps < bound), "1M<n<10M")


def front_matter(inputs: CardInputs) -> list[str]:
    s = inputs.summary
    tags = ["reinforcement-learning", "offline-reinforcement-learning", "mujoco", "minari"]
    tags += ["dynshift", "cross-domain"] + (["curated"] if "filter" in s["provenance"] else [])
    return [
        "---",
        f"license: {inputs.license}",
        f"pretty_name: {json.dumps(s['dataset_id'])}",
        "task_categories:",
        "- reinforcement-learning",
        "tags:",
        *(f"- {t}" for t in tags),
        "size_categories:",
        f"- {size_category(s['total_steps'])}",
        "---",
    ]


def usage(dataset_id: str) -> list[str]:
    return [
        "## Use it",
        "",
        "```python",
        "import os",
        'os.environ["MINARI_DATASETS_PATH"] = "datasets"  # this folder\'s datasets/',
        "import minari",
        "",
        f'dataset = minari.load_dataset("{dataset_id}")',
        "env = dataset.recover_environment()  # the shifted env; needs `pip install dynshift`",
        "eval_env = dataset.recover_environment(eval_env=True)  # the target env, stock v5",
        "```",
        "",
        "Check the files first: `dynshift publish --verify .` or `sha256sum -c SHA256SUMS`.",
    ]


def dynamics(inputs: CardInputs) -> list[str]:
    s = inputs.summary
    lines = ["## Dynamics", "", f"- env: `{s['env']}`, evaluated in `{s['eval_env']}`"]
    v = inputs.variant
    if v is None:
        return [*lines, "- shift: none (the stock model)"]
    lines.append(f"- shift: `{s['shift']}`")
    lines += [f"- XML: {change}" for change in v.xml.changes]
    lines += [f"- compiled: {change}" for change in v.compiled]
    r = v.verification
    lines.append(
        f"- verified: over {r.n_states} target states the shifted model's next state differs by "
        f"{r.mean_diff:.4g} std on average (max {r.max_diff:.4g}); a no-op shift gives 0"
    )
    return lines


def data(summary: dict[str, Any]) -> list[str]:
    s, r = summary, summary["return"]
    prov = s["provenance"]
    quality = prov.get("quality") or prov.get("source_provenance", {}).get("quality", "unknown")
    lines = [
        "## Data",
        "",
        f"- {s['total_steps']} transitions in {s['total_episodes']} episodes; quality `{quality}`",
        f"- episode return: mean {r['mean']:.2f}, std {r['std']:.2f}, min {r['min']:.2f}, "
        f"max {r['max']:.2f}",
    ]
    if prov.get("filter", {}).get("mode") == "segments":
        lines.append(
            "- the `segments` layout makes each maximal run of kept transitions an episode, so "
            "these returns are of fragments, not of whole episodes"
        )
    if "d4rl_score" in s:
        d = s["d4rl_score"]
        lines.append(
            f"- D4RL score (100 * (R - random) / (expert - random), {d['reference']}: "
            f"{d['ref_min_score']:.6g} and {d['ref_max_score']:.6g}): {d['mean']:.2f} +- "
            f"{d['std']:.2f}, the scale of the field's tables"
        )
    if "normalised_return" in s:
        n = s["normalised_return"]
        lines.append(
            f"- normalised by the dataset's own references (ref_min {s['ref_min_score']:.6g}, "
            f"ref_max {s['ref_max_score']:.6g}; {n['reference']}): {n['mean']:.2f} +- "
            f"{n['std']:.2f}"
        )
    return lines


def curation(inputs: CardInputs) -> list[str]:
    f = inputs.summary["provenance"].get("filter")
    if not f:
        return []
    settings = ", ".join(f"{k}={v}" for k, v in f["scorer"].items() if k != "scorer")
    q = f["scores"]
    lines = [
        "## Curation",
        "",
        f"Kept {f['kept']} of {f['source_transitions']} source transitions (xi = {f['xi']:g}, "
        f"layout `{f['mode']}`) from `{f['source']['id']}`, scored against the target "
        f"`{f['target']['id']}` by `{f['scorer']['scorer']}` ({settings}).",
        "",
        f"- threshold (lowest kept score): {f['threshold']:.6g}",
        f"- source scores: median {q['median']:.4g}, 5-95% {q['q05']:.4g} .. {q['q95']:.4g}; "
        f"target separation AUC {f['separation_auc']:.3f}",
    ]
    if inputs.histogram:
        alt = "the scores of the kept set (and of the whole source in the annotate layout)"
        lines += ["", f"![{alt}]({inputs.histogram})"]
    labels = f.get("labels")
    if labels:
        lines += [
            "",
            "Judged against ground-truth dynamics-gap labels (the true next state in "
            f"`{labels['label_target_id']}` from the same simulator state):",
            "",
            f"- precision {labels['precision']:.3f} (random {labels['random_precision']:.3f}): "
            "the share of the kept set among the xi fraction with the smallest gaps",
            f"- Spearman(score, -gap) {labels['spearman_score_vs_negative_gap']:.3f}; kept mean "
            f"gap / source mean gap {labels['kept_over_source_gap']:.3f}",
        ]
    if inputs.scorer_file:
        lines += ["", f"The scorer's weights: `{inputs.scorer_file}` (safetensors, no pickle)."]
    return lines


def provenance(summary: dict[str, Any]) -> list[str]:
    prov = summary["provenance"]
    versions = ", ".join(f"{k} {v}" for k, v in prov.get("versions", {}).items())
    f = prov.get("filter") or {}
    lines = ["## Provenance", "", f"- made with {versions}"]
    if m := prov.get("machine"):
        lines.append(
            f"- on {m['cpu']} ({m['arch']}, {m['cores']} cores, {m['torch_threads']} torch "
            "threads): the same seed gives the same numbers with these versions on such a CPU"
        )
    lines.append(f"- content SHA-256 (transitions): `{prov.get('content_sha256')}`")
    for role in ("source", "target"):
        if role in f:
            lines.append(f"- {role}: `{f[role]['id']}`, content `{f[role]['content_sha256']}`")
    lines += [
        "",
        "<details><summary>Full provenance (the dataset's metadata)</summary>",
        "",
        "```json",
        json.dumps(prov, indent=2, default=str),
        "```",
        "",
        "</details>",
    ]
    return lines


def render(inputs: CardInputs, description: str) -> str:
    """The card, README.md of the bundle."""
    s = inputs.summary
    body = [
        *front_matter(inputs),
        "",
        f"# {s['dataset_id']}",
        "",
        description,
        "",
        *usage(s["dataset_id"]),
        "",
        *dynamics(inputs),
        "",
        *data(s),
    ]
    if curated := curation(inputs):
        body += ["", *curated]
    body += ["", *provenance(s), ""]
    return "\n".join(body)
