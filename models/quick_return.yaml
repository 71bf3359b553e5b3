# A crank-shaper quick-return (issue 13): the slider block at B, on the crank, slides on the rocker's rail
# (an RPR dyad: the rocker turns until its line passes through B). Built print-in-place: a T-slot rail
# along the rocker, the block captured under its lips (templates/slide.py).
name: quick_return
units: mm
process:
  bed: [200, 200]
  tolerance: {box: [0.10, 0.025]}
joints:
  O: {}
  Q: {}
  B: {type: prismatic, rail: rocker, block: slider, axis: [[0, 2], [80, 2]], stroke: [12, 75]}
  T: {}
links:
  ground: {joints: [O, Q], length: 30}
  crank: {joints: [O, B], length: 15}
  rocker: {joints: [Q, T], length: 80}
  slider: {joints: [B]}
constraints: {bed_margin: 5, min_joint_spacing: 4}
motion: {input: crank, range_deg: [0, 360]}
