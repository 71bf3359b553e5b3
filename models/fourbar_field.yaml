# The paper's four-bar on a non-homogeneous machine: placement error grows linearly with X
# (0.2 % per mm from the bed origin), so where on the bed it is built matters as well as the pose.
name: fourbar_field
units: mm
process:
  bed: [200, 200]
  tolerance: {box: [0.10, 0.025]}
  field: {linear: {gradient: [0.002, 0], origin: [0, 0]}}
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
