# The paper's single link (Rajagopalan and Cutkosky, DETC99, Figures 8-9): one rigid link of length
# 50 between joints A and B whose placement regions differ, both elongated along the machine's X
# axis. A uses the process default; B was measured in process and is tighter. The least-variable
# orientations lie along the tighter (Y) axis, and there are two of them.
name: link
units: mm
process:
  bed: [200, 200]
  tolerance: {box: [0.10, 0.025]}    # default joint-placement region: +-0.10 in X, +-0.025 in Y
  field: {uniform: {}}               # the same region everywhere on the bed
joints:
  A: {}
  B: {tolerance: {box: [0.05, 0.02]}}   # a joint measured in process
links:
  bar: {joints: [A, B], length: 50}
objective: {kind: sum}
