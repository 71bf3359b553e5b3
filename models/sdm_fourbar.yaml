# The paper's four-bar made by Shape Deposition Manufacturing: the machine inserts a prefabricated
# shaft and bushing at each joint, then builds the links around them; B was measured in process.
name: sdm_fourbar
units: mm
process:
  bed: [200, 200]
  tolerance: {box: [0.05, 0.0125]}
joints:
  A: {}
  B: {tolerance: {box: [0.02, 0.01]}}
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
  min_joint_spacing: 10
objective: {kind: sum}
motion: {input: crank, range_deg: [0, 360]}
fabrication:
  process: sdm
  link: {template: bar, width: 12, thickness: 6}
  joint: {kind: insert, shaft_d: 3.0, bushing_od: 6.0, bushing_len: 4.0}
  layers: auto
