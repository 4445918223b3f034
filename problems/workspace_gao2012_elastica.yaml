# The prototype's wrench-feasible workspace with the elastica spine (eq. 18), SPEC 4 grid convention.
problem: workspace
description: Wrench-feasible workspace of the paper's prototype, elastica spine model.
config: ../configs/gao2012.yaml
output: ../results/workspace_gao2012_elastica
model: elastica
settings:
  grid: 72x30
