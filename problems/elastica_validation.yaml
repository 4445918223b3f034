# Validation of the elastica spine model (eq. 18): mesh convergence against an independent
# shooting solution, the approach to the linear model as theta_p -> 0, the linear model's error
# over the workspace, and the four design optima and the workspace verdicts under both models.
problem: validation
description: Elastica (eq. 18) against shooting and the linear model; designs and verdicts under both.
config: ../configs/gao2012.yaml
output: ../results/elastica
settings:
  designs: true
