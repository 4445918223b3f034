# The prototype's wrench-feasible workspace (linear model), SPEC 4 grid convention.
problem: workspace
description: Wrench-feasible workspace of the paper's prototype, nominal payload and a head payload set.
config: ../configs/gao2012.yaml
output: ../results/workspace_gao2012
model: linear
settings:
  grid: 72x30
