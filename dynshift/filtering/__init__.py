"""Filtering: source transitions scored, the top xi kept, written as a curated dataset.

- `select`: selection by score and its statistics.
- `layouts`: the registry of curated-dataset layouts (segments, annotate).
- `filter`: `dynshift filter` as named steps.
- `report`: plots and a summary for a person to inspect.
- `d3rlpy_io`: any dataset, curated ones included, as d3rlpy's `MDPDataset` (every transition).
"""
