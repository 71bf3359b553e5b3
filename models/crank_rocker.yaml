# A compact crank-rocker four-bar printed in resin (SLA): a fully rotating 15 mm crank swings a
# 35 mm rocker; joint placement regions are ellipses tilted with the resin machine's error.
name: crank_rocker
units: mm
process:
  bed: [120, 70]
  tolerance: {ellipse: {a: 0.06, b: 0.03, angle_deg: 20}}
joints:
  A: {}
  B: {}
  C: {}
  D: {}
links:
  ground:  {joints: [A, D], length: 45}
  crank:   {joints: [A, B], length: 15}
  coupler: {joints: [B, C], length: 40}
  rocker:  {joints: [D, C], length: 35}
constraints:
  min_link_angle_deg: 25
  bed_margin: 4
  min_joint_spacing: 6
objective: {kind: sum}
motion: {input: crank, range_deg: [0, 360]}
# the pose as a designer would draw it (ground along X, crank upright); the report compares it
pose: {A: [0, 0], B: [0, 15], C: [35.384413, 33.653239], D: [45, 0]}
fabrication:
  process: sla
  link: {template: bar, width: 7, thickness: 3}
  joint: {kind: pin, pin_d: 3.0, radial_clearance: 0.2, axial_clearance: 0.2}
  layers: auto
