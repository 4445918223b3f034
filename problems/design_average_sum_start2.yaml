# Paper Table 2, measure T_sum, start point 2.
problem: design
description: average T_sum from the paper's start [0.06, 0.05]
config: ../configs/gao2012.yaml
output: ../results/design_average_sum_start2
model: linear
settings:
  objective: average
  measure: sum
  start: [0.06, 0.05]
