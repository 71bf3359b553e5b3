# The paper's four-bar (Rajagopalan and Cutkosky, DETC99, Figure 10): a Grashof crank-rocker
# (shortest 20 + longest 55 <= 50 + 40) with joint regions elongated along X. The regions alone
# would favour the fully folded pose; min_link_angle_deg rules it out.
name: fourbar
units: mm
process:
  bed: [200, 200]
  tolerance: {box: [0.10, 0.025]}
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
  max_link_angle_deg: 180
  bed_margin: 5
  min_joint_spacing: 8
objective: {kind: sum}
motion: {input: crank, range_deg: [0, 360]}
accuracy: {point: {link: coupler, at: [27.5, 0]}}   # the coupler midpoint (issue 12)
fabrication:
  process: fdm
  link: {template: bar, width: 10, thickness: 4}
  joint: {kind: pin, pin_d: 5.0, radial_clearance: 0.3, axial_clearance: 0.3}
  layers: auto
