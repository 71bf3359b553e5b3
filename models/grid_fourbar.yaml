# The paper's four-bar on a measured machine: the placement error was mapped on a 3 x 3 grid over
# the bed (per-axis scale factors, bilinear between nodes): worse in X towards the far corner.
name: grid_fourbar
units: mm
process:
  bed: [200, 200]
  tolerance: {box: [0.10, 0.025]}
  field:
    grid:
      x: [0, 100, 200]
      y: [0, 100, 200]
      sx: [[0.8, 1.0, 1.3], [0.9, 1.05, 1.4], [1.0, 1.2, 1.6]]
      sy: [[1.0, 1.0, 1.1], [1.0, 1.1, 1.2], [1.1, 1.2, 1.3]]
joints:
  A: {}
  B: {}
  C: {}
  D: {}
links:
  ground:  {joints: [A, D], length: 50}
  crank:   {joints: [A, B], length: 20}
  coupler: {joints: [B, C], length: 55}
  rocker:  {joints: [D, C], length: 40}
constraints:
  min_link_angle_deg: 20
  bed_margin: 5
  min_joint_spacing: 8
objective: {kind: sum}
motion: {input: crank, range_deg: [0, 360]}
fabrication:
  process: fdm
  link: {template: bar, width: 10, thickness: 4}
  joint: {kind: pin, pin_d: 5.0, radial_clearance: 0.3, axial_clearance: 0.3}
  layers: auto
