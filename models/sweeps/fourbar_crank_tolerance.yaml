# The paper's four-bar (models/fourbar.yaml) over its crank length and the machine's tolerance class:
# which crank, on which machine, gives the least variable linkage (and is it still buildable)?
name: fourbar_crank_tolerance
base: ../fourbar.yaml
grid:
  links.crank.length: [16, 18, 20, 22, 24]
  process.tolerance.box: [[0.10, 0.025], [0.05, 0.05], [0.20, 0.05]]   # the paper's, isotropic, coarse
pareto: {objective: min, constraint.min_link_angle: max}   # least variable vs widest link angle in the pose
best: {k: 3, by: objective}
