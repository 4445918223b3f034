# The three spine models (SPEC 5) on the paper's layout: the linear column (19)-(22), the
# graph-form elastica (18) and the extensible Kirchhoff rod, at theta_s = 20 deg and t0 = 0.085 m
# from 5 to 75 deg of bend in steps of 5 deg. The elastica's failures at the config's nodes are
# reported; the bends it fails at are solved again with 48 nodes, reported apart.
problem: spines
description: Linear, elastica and rod spines compared on the paper's layout, 5-75 deg.
config: ../configs/gao2012.yaml
output: ../results/spines
settings:
  theta_s_deg: 20
  theta_p_max_deg: 75
  steps: 15
  t0: 0.085
  elastica_refine_nodes: 48
