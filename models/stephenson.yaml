# Stephenson six-bar: the crank-rocker four-bar with a ternary coupler (B, C, E) whose coupler
# point E drives the dyad E-G-F to a second ground pivot F; the two ternary links are not adjacent.
name: stephenson
units: mm
process:
  bed: [220, 220]
  tolerance: {box: [0.10, 0.025]}
joints:
  A: {}
  B: {}
  C: {}
  D: {}
  E: {}
  F: {}
  G: {}
links:
  ground:  {joints: [A, D, F], shape: {A: [0, 0], D: [50, 0], F: [10, 60]}}
  crank:   {joints: [A, B], length: 20}
  coupler: {joints: [B, C, E], shape: {B: [0, 0], C: [55, 0], E: [25, 20]}}
  rocker:  {joints: [D, C], length: 40}
  link5:   {joints: [E, G], length: 40}
  output:  {joints: [F, G], length: 35}
constraints:
  min_link_angle_deg: 15
  bed_margin: 10
  min_joint_spacing: 10
objective: {kind: sum}
motion: {input: crank, range_deg: [0, 360]}
fabrication:
  process: fdm
  link: {template: bar, width: 9, thickness: 3.5}
  joint: {kind: pin, pin_d: 4.0, radial_clearance: 0.3, axial_clearance: 0.3}
  layers: auto
