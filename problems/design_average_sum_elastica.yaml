# average T_sum with the elastica spine (eq. 18), from the paper's two starts.
problem: design
description: average T_sum, elastica spine, the paper's two starts and a coarse-scan start.
config: ../configs/gao2012.yaml
output: ../results/design_average_sum_elastica
model: elastica
settings:
  objective: average
  measure: sum
