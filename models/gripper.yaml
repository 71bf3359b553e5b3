# Gripper finger: a crank-rocker four-bar whose ternary coupler carries the fingertip T; the crank
# drives the finger through its closing stroke. Weighted objective: the coupler (it sets the tip
# path) counts double.
name: gripper
units: mm
process:
  bed: [200, 200]
  tolerance: {box: [0.08, 0.03]}
joints:
  A: {}
  B: {}
  C: {}
  D: {}
  T: {}
links:
  ground:  {joints: [A, D], length: 40}
  crank:   {joints: [A, B], length: 15}
  coupler: {joints: [B, C, T], shape: {B: [0, 0], C: [45, 0], T: [60, 18]}}
  rocker:  {joints: [D, C], length: 35}
constraints:
  min_link_angle_deg: 20
  bed_margin: 5
  min_joint_spacing: 8
objective: {kind: weighted, weights: {coupler: 2}}
motion: {input: crank, range_deg: [0, 360]}
accuracy: {point: {link: coupler, at: [60, 18]}}    # the fingertip T (issue 12)
fabrication:
  process: fdm
  link: {template: bar, width: 8, thickness: 3.5}
  joint: {kind: pin, pin_d: 4.0, radial_clearance: 0.3, axial_clearance: 0.3}
  layers: auto
