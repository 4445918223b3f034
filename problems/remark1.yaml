# The paper's Remark 1: what would three cables do? Three cables 120 deg apart (the James and iCub
# heads) against the paper's four, on the prototype spring, payload and t0; under the linear spine
# and the rod; workspace verdicts under two sets of tension limits, parasitic twist and offset,
# and each layout's min-max T_max design. Also the paper's layout under the existence criterion.
problem: layouts
description: Three cables (120 deg) against the paper's four (Remark 1).
config: ../configs/gao2012.yaml
output: ../results/remark1
settings:
  configs: [../configs/tri120.yaml]
  models: [linear, rod]
  limits: [[0, 20], [2, 25]]
  grid: 72x30
  designs: true
