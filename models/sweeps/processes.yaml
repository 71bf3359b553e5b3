# The paper's four-bar (models/fourbar.yaml) made by each process of the gallery, at each of three crank
# lengths. processes.csv gives one row per process: its joint-placement region and joint, as the gallery's
# models of that process have them (fdm: models/fourbar.yaml, sla: models/crank_rocker.yaml, sdm:
# models/sdm_fourbar.yaml); the grid crosses them with the crank length.
name: fourbar_processes
base: ../fourbar.yaml
csv: processes.csv
grid:
  links.crank.length: [18, 20, 22]
pareto: {objective: min, constraint.min_link_angle: max}
best: {k: 3, by: objective}
