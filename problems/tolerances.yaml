# Monte Carlo of the paper's min-max T_sum optimum (results/design_minmax_sum_start1: a* = 0.03418 m,
# b* = 0.03 m) under manufacturing tolerances: anchor radii drilled off by a normal error of
# sd 0.5 mm, the spring rate within +-5 % (uniform, relative) and the assembled height t0 within
# +-0.5 mm (uniform). The cable limit of 28 N is an assumption of this study (about 3.5 % above
# the nominal design's largest tension, 27.05 N; the paper sets no upper limit). Case 0 is the
# nominal design. Every sample is new physics (rate, t0): README "Sweeps" on NECKOPT_JIT=0.
problem: sweep
description: tolerances of the min-max T_sum optimum (anchors, spring rate, t0)
config: ../configs/gao2012.yaml
output: ../results/tolerances
model: linear
set: {geometry.base_radius: 0.03418, geometry.platform_radius: 0.03, limits.tension_max: 28.0}
compute:
  solve: {poses: [[20, 20], [0, 10], [45, 20]]}
  workspace: {grid: 36x10}
vary:
  monte_carlo:
    samples: 200
    seed: 7
    tolerances:
      geometry.base_radius: {normal: 0.0005}
      geometry.platform_radius: {normal: 0.0005}
      spring.rate: {uniform: [-0.05, 0.05], relative: true}
      pose.t0: {uniform: [-0.0005, 0.0005]}
