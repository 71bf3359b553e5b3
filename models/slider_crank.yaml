# An offset slider-crank (issue 13): crank A-B, coupler B-C, slider block at C on the ground's rail.
# Built print-in-place: a T-slot rail on the ground, the block captured under its lips (templates/slide.py).
name: slider_crank
units: mm
process:
  bed: [200, 200]
  tolerance: {box: [0.10, 0.025]}
joints:
  A: {}
  B: {}
  C: {type: prismatic, rail: ground, block: slider, axis: [[0, 5], [100, 5]], stroke: [30, 85]}
links:
  ground: {joints: [A]}
  crank: {joints: [A, B], length: 20}
  coupler: {joints: [B, C], length: 55}
  slider: {joints: [C]}
constraints:
  min_link_angle_deg: 20
  bed_margin: 5
  min_joint_spacing: 8
motion: {input: crank, range_deg: [0, 360]}
