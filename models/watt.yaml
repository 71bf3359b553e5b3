# Watt II six-bar: a crank-rocker four-bar whose ternary bell-crank rocker (D, C, E) drives a
# second four-bar D-E-G-F. Ternary ground (A, D, F) printed as a base plate.
name: watt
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
  ground:  {joints: [A, D, F], shape: {A: [0, 0], D: [50, 0], F: [95, 10]}}
  crank:   {joints: [A, B], length: 20}
  coupler: {joints: [B, C], length: 55}
  rocker:  {joints: [D, C, E], shape: {D: [0, 0], C: [40, 0], E: [25, -20]}}
  link5:   {joints: [E, G], length: 50}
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
