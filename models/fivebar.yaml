# Two-input five-bar (a planar parallel manipulator): cranks at A and E, couplers meeting at the
# end-effector joint C. Two degrees of freedom: both crank angles are pose variables.
name: fivebar
units: mm
process:
  bed: [200, 200]
  tolerance: {box: [0.10, 0.025]}
joints:
  A: {}
  B: {}
  C: {}
  D: {}
  E: {}
links:
  ground:        {joints: [A, E], length: 50}
  left:          {joints: [A, B], length: 20}
  left_coupler:  {joints: [B, C], length: 50}
  right_coupler: {joints: [C, D], length: 50}
  right:         {joints: [E, D], length: 20}
constraints:
  min_link_angle_deg: 20
  bed_margin: 5
  min_joint_spacing: 8
objective: {kind: sum}
motion: {input: left, range_deg: [0, 360]}
fabrication:
  process: fdm
  link: {template: bar, width: 9, thickness: 3.5}
  joint: {kind: pin, pin_d: 4.0, radial_clearance: 0.3, axial_clearance: 0.3}
  layers: auto
