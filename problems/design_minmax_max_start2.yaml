# Paper Table 3, measure T_max, start point 2.
problem: design
description: minmax T_max from the paper's start [0.06, 0.05]
config: ../configs/gao2012.yaml
output: ../results/design_minmax_max_start2
model: linear
settings:
  objective: minmax
  measure: max
  start: [0.06, 0.05]
