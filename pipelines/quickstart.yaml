# The demo as a recipe: a SAC-trained Hopper target, a big-head Hopper replay source labelled
# with its true dynamics gap, the IGDF filter judged against the labels, a few IQL steps, and
# the curated dataset published. Minutes on 2 cores.
#   dynshift pipeline run pipelines/quickstart.yaml
name: quickstart
description: target and labelled big-head source, the filter at xi = 0.25, IQL, a bundle
workdir: workdir/quickstart
budgets:  # `--budget smoke`: the same steps on even less data (the shipped recipes' CI test)
  smoke:
    collect: {size: 1000, sac-steps: 600, sac: [learning_starts=200, eval_every=200, eval_episodes=1]}
    filter: {set: [updates=200]}
    train: {steps: 40, eval-every: 40, eval-episodes: 1, scorer-set: [updates=200]}
steps:
  - id: target
    run: collect
    with: {env: hopper, quality: medium, size: 5000, sac-steps: 4000, workdir: sac,
           sac: [learning_starts=1000, eval_every=1000], dataset-id: quick/hopper/medium-v0}
  - id: source
    run: collect
    with: {env: hopper-morph, quality: replay, sac-steps: 4000, workdir: sac,
           sac: [learning_starts=1000, eval_every=1000], label-target: hopper,
           dataset-id: quick/hopper-morph/replay-v0}
  - id: curated
    run: filter
    with: {source: "@source", target: "@target", xi: 0.25, set: [updates=2000],
           output: quick/hopper-morph/replay-igdf-v0, report: filter-report, save-model: scorer}
  - id: iql
    run: train
    with: {target: "@target", source: "@source", method: [mix, igdf], seeds: "0", steps: 500,
           eval-every: 250, eval-episodes: 3, out: runs}
  - id: bundle
    run: publish
    args: ["@curated"]
    with: {out: bundle}
