"""The paper's reduced target data: the first N transitions of a dataset (or first and last N)."""

from __future__ import annotations

import minari

from dynshift.core.errors import DynshiftError
from dynshift.core.transitions import Transitions, concatenate
from dynshift.data.minari_io import (
    check_new_dataset,
    derived_info,
    load,
    provenance,
    read_transitions,
    write_dataset,
)


def head(data: Transitions, n: int) -> Transitions:
    """The first `n` transitions; a cut episode ends as a timeout, never a terminal."""
    part = data.take(slice(0, n))
    if n < len(data) and not part.terminals[-1]:
        part.timeouts[-1] = True
    return part


def subset(data: Transitions, n: int, head_tail: bool = False) -> Transitions:
    """The paper's reduced target data: the first `n` transitions, or first and last `n`.

    For medium-expert (medium data first, expert last) `head_tail` keeps both halves' start.
    """
    if n <= 0:
        raise DynshiftError(f"a subset needs at least 1 transition, got {n}")
    if n >= len(data) or (head_tail and 2 * n >= len(data)):
        raise DynshiftError(f"the dataset has only {len(data)} transitions, asked for more")
    if not head_tail:
        return head(data, n)
    tail = data.take(slice(len(data) - n, len(data)))
    return concatenate([head(data, n), tail])


def subset_dataset(
    dataset_id: str,
    new_id: str,
    transitions: int | None = None,
    fraction: float | None = None,
    head_tail: bool = False,
    force: bool = False,
) -> minari.MinariDataset:
    """Writes `subset` of a dataset as `new_id`, with the source's metadata and provenance."""
    if (fraction is None) == (transitions is None):
        raise DynshiftError("give exactly one of --fraction F or --transitions N")
    if fraction is not None and not 0 < fraction < 1:
        raise DynshiftError(f"--fraction must be in (0, 1), got {fraction}")
    check_new_dataset(new_id, force)
    source = load(dataset_id)
    data = read_transitions(source)
    n = transitions if transitions is not None else round((fraction or 0.0) * len(data))
    part = subset(data, n, head_tail=head_tail)
    info = derived_info(
        source,
        description=f"{'First and last' if head_tail else 'First'} {n} transitions of "
        f"{dataset_id}.",
        provenance={
            **provenance(source),
            "subset_of": dataset_id,
            "source_content_sha256": data.content_hash(),
            "transitions": n,
            "head_tail": head_tail,
        },
    )
    return write_dataset(new_id, part, info, force=force)
