# minmax T_max with the elastica spine (eq. 18), from the paper's two starts.
problem: design
description: minmax T_max, elastica spine, the paper's two starts and a coarse-scan start.
config: ../configs/gao2012.yaml
output: ../results/design_minmax_max_elastica
model: elastica
settings:
  objective: minmax
  measure: max
