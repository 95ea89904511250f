"""Where a residual model's error comes from on a mass shift, and what moves precision.

On a board's mass case the residual r = |s' - f(s, a)| of a source row is its true gap plus
the model's own error there, and a lighter foot moves s' by less than the models' held-out
error (docs/results.md), so the ranking is mostly the error. The labels make both parts
visible row by row: s'_T (the target's next state for the same simulator state and action)
splits s' - f into the gap s' - s'_T and the model's error s'_T - f. This script fits the
residual model (`model-delta`'s network, its scaling and loss) on target sets of several sizes
and network widths, evaluates it along its training, and writes per state dimension:

- the model's error on held-out target rows and on the source's rows (the states the
  scorer ranks), against the gap on the source's rows, all in the label's units (sigma = the
  std of the target's s');
- precision at xi and Spearman against the labels of the scorer's score (-r), and of scores
  that use the model differently: residuals in units of each dimension's held-out error
  (a whitened residual; label-free), and the mean of an ensemble's predictions.

Data: the board's case (`dynshift leaderboard`'s recording: the shipped medium policy in the
stock and the shifted env, labelled), with a target of the largest size drawn once; smaller
targets are its first rows, and its last `--held-out` rows are held out for every fit.

    python pipelines/mass_error.py --out docs/results/mass-error               # Hopper foot 0.5x
    python pipelines/mass_error.py --env walker2d --shift mass:foot_left=0.5x --out ...
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dynshift.core.nets import Normaliser, as_tensor
from dynshift.core.provenance import machine
from dynshift.core.transitions import Transitions
from dynshift.data.labels import TARGET_NEXT_KEY
from dynshift.data.minari_io import load, provenance, read_step_info, read_transitions, versions
from dynshift.filtering.select import label_agreement, select_top
from dynshift.leaderboard.suite import PAPER, Case, SuiteConfig, record_case
from dynshift.scoring.residual import EnsembleMLP, LabelScale, rms


def record(env: str, shift: str, target_size: int, source_size: int, seed: int) -> dict[str, str]:
    """The case's target (`target_size` rows) and labelled source, recorded as the board
    records them (the same ids for the paper's shift) unless they exist."""
    cfg = SuiteConfig(size=source_size, target_fraction=target_size / source_size)
    level = "paper" if shift == PAPER[env]["mass"] else shift.split(":", 1)[-1]
    target, source = record_case(Case(env, "mass", level, shift), cfg, seed)
    return {"target": target, "source": source}


class Fit:
    """One residual model (or ensemble) of the target, evaluated at checkpoints.

    ``shared`` trains it as two parts: f_S(s, a) on the source's rows and a head h(s, a) on the
    target's (target = f_S + h), half of each batch from each, so the source's many rows train
    what both dynamics share and the target's few only the difference.
    """

    def __init__(
        self, train: Transitions, source: Transitions, hidden: tuple[int, ...], members: int,
        seed: int, shared: tuple[int, ...] | None = None, lr: float = 1e-3,
        cosine_over: int | None = None, batch: int = 256,
    ) -> None:  # fmt: skip
        torch.manual_seed(seed)
        self.gen = torch.Generator().manual_seed(seed)
        self.scale = LabelScale.fit(train)
        norm = Normaliser.fit(train.observations, source.observations)
        self.mean, self.std = as_tensor(norm.mean), as_tensor(norm.std)
        self.x, self.y = self.rows(train)
        dims = train.observations.shape[1]
        self.model = EnsembleMLP(members, self.x.shape[1], hidden, dims)
        params = list(self.model.parameters())
        self.head = None
        if shared is not None:  # self.model is f_S, the head the target's difference
            self.xs, self.ys = self.rows(source)
            self.head = EnsembleMLP(members, self.x.shape[1], shared, dims)
            params += list(self.head.parameters())
        self.opt = torch.optim.Adam(params, lr=lr)
        self.sched = None
        if cosine_over is not None:  # lr decays to 0 over the run's `cosine_over` updates
            self.sched = torch.optim.lr_scheduler.CosineAnnealingLR(self.opt, cosine_over)
        self.members, self.batch, self.done = members, batch, 0

    def rows(self, data: Transitions) -> tuple[torch.Tensor, torch.Tensor]:
        s, s_next = as_tensor(data.observations), as_tensor(data.next_observations)
        return self.inputs(s, as_tensor(data.actions)), self.scale.standard_delta(s, s_next)

    def inputs(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return torch.cat([(s - self.mean) / self.std, a], dim=1)

    def train_to(self, updates: int) -> None:
        while self.done < updates:
            rows = torch.randint(len(self.x), (self.members, self.batch), generator=self.gen)
            x, y = self.x[rows], self.y[rows]
            if self.head is None:
                loss = (self.model(x) - y).pow(2).mean()
            else:
                other = torch.randint(len(self.xs), (self.members, self.batch), generator=self.gen)
                loss = (self.model(x) + self.head(x) - y).pow(2).mean()
                loss = loss + (self.model(self.xs[other]) - self.ys[other]).pow(2).mean()
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            if self.sched is not None:
                self.sched.step()
            self.done += 1

    @torch.inference_mode()
    def predict(self, data: Transitions, domain: str = "target") -> torch.Tensor:
        """(members, rows, dims) predicted s' in sigma units, under `domain`'s dynamics."""
        s = as_tensor(data.observations)
        x = self.inputs(s, as_tensor(data.actions))
        out = self.model(x)
        if self.head is not None and domain == "target":
            out = out + self.head(x)
        return self.scale.next_state(s, out) / self.scale.sigma


def per_dim(x: torch.Tensor) -> list[float]:
    """RMS over rows of each dimension."""
    return [float(v) for v in x.pow(2).mean(dim=0).sqrt()]


def judged(scores: torch.Tensor, gaps: np.ndarray, xi: float) -> dict[str, float]:
    values = scores.double().numpy()
    keep, _ = select_top(values, xi)
    agree = label_agreement(values, gaps, keep)
    return {"precision": agree["precision"], "spearman": agree["spearman_score_vs_negative_gap"]}


def evaluate(fit: Fit, held: Transitions, source: Transitions, s_t: torch.Tensor, xi: float):
    """The row of one checkpoint: errors and gaps by dimension, and how each score ranks."""
    gaps = np.asarray(source.gaps)
    sigma = fit.scale.sigma
    held_pred = fit.predict(held)
    held_err = as_tensor(held.next_observations) / sigma - held_pred.mean(dim=0)
    pred = fit.predict(source)
    mean = pred.mean(dim=0)
    s_next = as_tensor(source.next_observations) / sigma
    scale = torch.tensor(per_dim(held_err)).clamp(min=1e-6)  # label-free: target rows only
    scores = {"residual": -rms(s_next - mean), "whitened": -rms((s_next - mean) / scale)}
    if fit.members > 1:
        scores["first_member"] = -rms(s_next - pred[0])
    if fit.head is not None:
        own = fit.predict(source, "source").mean(dim=0)
        scores["predicted_gap"] = -rms(mean - own)
        r_t, r_s = rms(s_next - mean), rms(s_next - own)
        scores["contrast"] = -(r_t.pow(2) - r_s.pow(2)).clamp(min=0).sqrt()
    return {
        "updates": fit.done,
        "held_out_error": float(rms(held_err).mean()),
        "held_out_error_by_dim": per_dim(held_err),
        "source_error_by_dim": per_dim(s_t / sigma - mean),
        "source_gap_by_dim": per_dim(s_next - s_t / sigma),
        "source_error": float(rms(s_t / sigma - mean).mean()),
        "source_gap": float(rms(s_next - s_t / sigma).mean()),
        **{f"{name}_{k}": v for name, s in scores.items() for k, v in judged(s, gaps, xi).items()},
    }


def widths(text: str) -> tuple[int, ...]:
    return tuple(int(w) for w in text.split(","))


def key(row: dict[str, Any]) -> tuple[Any, ...]:
    """What one row measured: the setting and the checkpoint."""
    shared = row.get("shared")
    rate = (row.get("lr", 1e-3), row.get("schedule", "constant"))
    return (row["size"], tuple(row["hidden"]), row["members"], row["updates"], row["seed"],
            shared and tuple(shared), *rate)  # fmt: skip


DIMS = {  # observation dimensions by name (Gymnasium's v5 docs)
    "hopper": "z,torso,thigh,leg,foot,vx,vz,v_torso,v_thigh,v_leg,v_foot",
}


def setting_name(row: dict[str, Any]) -> str:
    shared = row.get("shared")
    model = f"f_S + head {'x'.join(map(str, shared))}" if shared else "target model"
    width = "x".join(map(str, row["hidden"]))
    members = f", {row['members']} members" if row["members"] > 1 else ""
    rate = row.get("lr", 1e-3), row.get("schedule", "constant")
    lr = "" if rate == (1e-3, "constant") else f", lr {rate[0]:g} {rate[1]}"
    return f"{model}, {width}{members}{lr}"


JUDGED_BLOCK = ("<!-- mass-judged: {} -->", "<!-- end mass-judged -->")


def precision(row: dict[str, Any]) -> float:
    return row["residual_precision"]


def judged_rows(where: Path) -> list[dict[str, Any]]:
    """`mass_judge.py`'s rows, in the order judged: a rows file, or a study's judged.jsonl."""
    path = where if where.suffix == ".jsonl" else where / "judged.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()]


def judged_table(folder: Path, case: str = "") -> str:
    """The registered scorers judged on the study's data, or on a board `case`: precision
    per seed and the mean fit-and-score time, in the order first judged."""
    by: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in (r for r in judged_rows(folder) if r.get("case", "") == case):
        text = ", ".join(f"{k}={v}" for k, v in r["settings"].items())
        by.setdefault((r["scorer"], text), []).append(r)
    lines = ["| scorer (settings) | precision, seeds 0 / 1 | fit + score (s) |", "|---|---|---|"]
    for (name, text), rs in by.items():
        label = f"`{name}`" + (f" ({text})" if text else "")
        seeds = " / ".join(f"{r['precision']:.3f}" for r in sorted(rs, key=lambda r: r["seed"]))
        lines.append(f"| {label} | {seeds} | {np.mean([r['seconds'] for r in rs]):.0f} |")
    return "\n".join(lines) + "\n"


CASES_BLOCK = ("<!-- mass-judged-cases: {} -->", "<!-- end mass-judged-cases -->")


def cases_table(where: Path) -> str:
    """The scorers judged on board cases (`mass_judge.py --case`; a study's rows or those of
    one `--out` file): precision per seed."""
    by: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in (r for r in judged_rows(where) if r.get("case")):
        by.setdefault((r["case"], r["scorer"]), []).append(r)
    lines = ["| case | scorer | precision (seeds) | fit + score (s) |", "|---|---|---|---|"]
    for (case, name), rs in by.items():
        seeds = ", ".join(f"{r['precision']:.3f} ({r['seed']})" for r in rs)
        seconds = np.mean([r["seconds"] for r in rs])
        lines.append(f"| {case} | `{name}` | {seeds} | {seconds:.0f} |")
    return "\n".join(lines) + "\n"


def report(folder: Path) -> str:
    """The study's markdown: every checkpoint's errors and precisions, then the errors and
    gaps by dimension of the most precise checkpoint."""
    rows = [json.loads(line) for line in (folder / "rows.jsonl").read_text().splitlines()]
    meta = json.loads((folder / "study.json").read_text())
    scores = ["residual", "whitened", "predicted_gap", "contrast"]
    lines = [
        f"Study: {meta['env']}, source `{meta['shift']}`, precision at xi = {meta['xi']}; "
        "errors and gaps are RMS over dimensions in the label's units, averaged over rows. "
        + "; ".join(
            f"seed {seed}'s {k}: `{v['id']}` ({v['content_sha256'][:8]})"
            for seed, data in meta.get("data_by_seed", {"0": meta["data"]}).items()
            for k, v in data.items()
        )
        + ". A row's seed drew its data and seeded its fit.\n",
        "| model | target rows | updates | seed | held-out error | error on source rows "
        "| mean gap | precision: residual | whitened | predicted gap | contrast | seconds |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: (setting_name(r), r["size"], r["updates"], r["seed"])):
        cells = [f"{r[f'{s}_precision']:.3f}" if f"{s}_precision" in r else "" for s in scores]
        lines.append(
            f"| {setting_name(r)} | {r['size']} | {r['updates']} | {r['seed']} "
            f"| {r['held_out_error']:.4f} "
            f"| {r['source_error']:.4f} | {r['source_gap']:.4f} | {' | '.join(cells)} "
            f"| {r['seconds']:.0f} |"
        )
    names = DIMS.get(meta["env"], "").split(",")
    plain = [r for r in rows if not r.get("shared") and r["members"] == 1]
    board = [r for r in plain if r["size"] == 10_000]
    picks = []
    if board:
        last = max(board, key=lambda r: (r["updates"], r["residual_precision"]))
        picks.append(("the board's target size (1e4 rows), most updates", last))
    if plain:
        picks.append(("the most precise checkpoint", max(plain, key=precision)))
    for title, best in picks:
        dims = names if len(names) == len(best["source_gap_by_dim"]) else [
            str(d) for d in range(len(best["source_gap_by_dim"]))
        ]  # fmt: skip
        lines += [
            "",
            f"By dimension, {title} ({setting_name(best)}, {best['size']} rows, "
            f"{best['updates']} updates):",
            "",
            "| | " + " | ".join(dims) + " |",
            "|---|" + "---|" * len(dims),
        ]
        for label, k in (
            ("held-out error", "held_out_error_by_dim"),
            ("error on source rows", "source_error_by_dim"),
            ("gap", "source_gap_by_dim"),
        ):
            lines.append(f"| {label} | " + " | ".join(f"{v:.4f}" for v in best[k]) + " |")
        ratio = [
            g / e
            for g, e in zip(best["source_gap_by_dim"], best["source_error_by_dim"], strict=True)
        ]
        lines.append("| gap / error | " + " | ".join(f"{v:.2f}" for v in ratio) + " |")
    if (folder / "judged.jsonl").exists():
        lines += [
            "",
            "The registered scorers on this data (`mass_judge.py`):",
            "",
            judged_table(folder),
        ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--shift", default="mass:foot=0.5x")
    parser.add_argument("--source-size", type=int, default=100_000)
    parser.add_argument("--sizes", default="5000,10000,20000,50000,90000")
    parser.add_argument("--held-out", type=int, default=10_000)
    parser.add_argument("--hidden", action="append", help="widths, e.g. 256,256 (repeatable)")
    parser.add_argument("--members", default="1")
    parser.add_argument(
        "--shared", help="head widths: train f_S on the source and a head on the target"
    )
    parser.add_argument("--checkpoints", default="2000,7000,20000,50000")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument(
        "--schedule", choices=("constant", "cosine"), default="constant",
        help="cosine: one fit per checkpoint, its lr decaying to 0 at that checkpoint",
    )  # fmt: skip
    parser.add_argument("--xi", type=float, default=0.25)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--report-only", action="store_true", help="rewrite study.md only")
    args = parser.parse_args()
    if args.report_only:
        (args.out / "study.md").write_text(report(args.out))
        return
    torch.set_num_threads(1)
    sizes = [int(v) for v in args.sizes.split(",")]
    checkpoints = [int(v) for v in args.checkpoints.split(",")]
    hiddens = [widths(h) for h in (args.hidden or ["256,256"])]
    shared = widths(args.shared) if args.shared else None
    ids = record(args.env, args.shift, max(sizes) + args.held_out, args.source_size, args.seed)
    target = read_transitions(load(ids["target"]))
    source_ds = load(ids["source"])
    source = read_transitions(source_ds)
    s_t = as_tensor(read_step_info(source_ds, TARGET_NEXT_KEY))
    held = target.take(np.arange(len(target) - args.held_out, len(target)))
    args.out.mkdir(parents=True, exist_ok=True)
    rows_path = args.out / "rows.jsonl"
    done = set()
    if rows_path.exists():
        done = {key(r) for r in map(json.loads, rows_path.read_text().splitlines())}
    data = {k: {"id": i, "content_sha256": provenance(load(i))["content_sha256"]}
            for k, i in ids.items()}  # fmt: skip
    study = args.out / "study.json"
    before = json.loads(study.read_text()) if study.exists() else {}
    meta = {
        "env": args.env, "shift": args.shift, "xi": args.xi,
        "data": before.get("data", data),  # the first seed's: what mass_judge.py judges on
        "data_by_seed": {**before.get("data_by_seed", {}), str(args.seed): data},
        "versions": versions(), "machine": machine(),
    }  # fmt: skip
    study.write_text(json.dumps(meta, indent=2) + "\n")
    cosine = args.schedule == "cosine"
    for members in [int(m) for m in args.members.split(",")]:
        for hidden in hiddens:
            for size in sizes:
                setting = {"size": size, "hidden": list(hidden), "members": members,
                           "seed": args.seed, "shared": shared and list(shared),
                           "lr": args.lr, "schedule": args.schedule}  # fmt: skip
                left = [c for c in checkpoints if key({**setting, "updates": c}) not in done]
                for stops in [[c] for c in left] if cosine else [left] if left else []:
                    fit = Fit(
                        target.take(np.arange(size)), source, hidden, members, args.seed,
                        shared, args.lr, stops[-1] if cosine else None,
                    )  # fmt: skip
                    start = time.perf_counter()
                    for c in stops:
                        fit.train_to(c)
                        row = evaluate(fit, held, source, s_t, args.xi)
                        row |= {**setting, "seconds": time.perf_counter() - start}
                        with rows_path.open("a") as f:
                            f.write(json.dumps(row) + "\n")
                        print(f"{setting_name(row)}, {size} rows, {c} updates: held-out "
                              f"{row['held_out_error']:.4f}, source error "
                              f"{row['source_error']:.4f}, precision "
                              f"{row['residual_precision']:.3f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
