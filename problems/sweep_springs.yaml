# Every spring of the catalogue configs/springs.csv on the prototype: the min-max T_max anchor
# design for each, and the workspace summary of that design (neckopt sweep, README "Sweeps").
problem: sweep
description: spring catalogue against the min-max T_max design and its workspace
config: ../configs/gao2012.yaml
output: ../results/sweep_springs
model: linear
compute:
  design: {objective: minmax, measure: max}
  workspace: {grid: 36x10, at: design}
vary:
  catalogue: {file: ../configs/springs.csv, info: [part, active_coils]}
