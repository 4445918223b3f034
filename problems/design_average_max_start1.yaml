# Paper Table 2, measure T_max, start point 1.
problem: design
description: average T_max from the paper's start [0.05, 0.06]
config: ../configs/gao2012.yaml
output: ../results/design_average_max_start1
model: linear
settings:
  objective: average
  measure: max
  start: [0.05, 0.06]
