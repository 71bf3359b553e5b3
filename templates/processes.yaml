# Process data for print-in-place / SDM joints. Millimetres.
# Every number is data with its source, never a constant in code (pipeline/fabrication.py reads it).
# radial_clearance: per side, between a pin and its bore.   axial_clearance: between stacked links.
# min_wall: thinnest wall the process builds reliably.        layer_height: typical layer.
# max_height: build volume height (Z) of a typical machine of the process.
# chord_error: the absolute mesh chord error is fraction * (smallest clearance used), capped at max.
# pin / insert: default joint parameters when the spec gives none; default_joint: the joint template
# used when the spec names no kind.
# max_bridge_mm: longest span the process prints over nothing (null: the process supports every overhang
# itself, powder bed or sacrificial material). extrusion_width (FDM): the slicer's line width, written
# into the 3MF so the slicer prints the widths the gaps were designed for.
units: mm
processes:
  fdm:
    description: Fused deposition modelling (FFF), 0.4 mm nozzle
    radial_clearance: {default: 0.3, min: 0.2}
    axial_clearance: {default: 0.3, min: 0.2}     # at least one layer
    min_wall: 1.2                                  # three 0.4 mm perimeters
    layer_height: 0.2
    max_height: 220.0                              # Prusa MK4: 250 x 210 x 220 mm
    chord_error: {fraction: 0.1, max: 0.05}
    default_joint: pin
    pin: {pin_d: 5.0, cap_thickness: 1.2}
    max_bridge_mm: 10.0
    extrusion_width: 0.45                          # PrusaSlicer's automatic width for a 0.4 mm nozzle
    source:
      - "Hubs (Protolabs Network), 'Key design guidelines for 3D printing' (FDM): horizontal bridges up to 10 mm"
      - "PrusaSlicer 2.5 documentation, 'Extrusion width': auto width 1.125 x nozzle diameter (0.45 mm for 0.4 mm)"
      - "Prusa Research knowledge base, 'Print in place' / 'Designing for FFF': 0.2-0.4 mm clearance per side, Z gap of at least one layer (0.2-0.3 mm)"
      - "Hubs (Protolabs Network), 'How to design parts for FDM 3D printing': connecting/moving parts clearance 0.3-0.5 mm, min wall 0.8-1.2 mm"
      - "Hergel and Lefebvre, '3D Fabrication of 2D Mechanisms', Computer Graphics Forum 34(2), 2015 (layered print-in-place linkages on FDM)"
  sla:
    description: Stereolithography (resin), e.g. Formlabs Form 3/4
    radial_clearance: {default: 0.2, min: 0.15}
    axial_clearance: {default: 0.2, min: 0.1}
    min_wall: 0.6                                  # unsupported wall
    layer_height: 0.05
    max_height: 185.0                              # Form 3: 145 x 145 x 185 mm
    chord_error: {fraction: 0.1, max: 0.02}
    default_joint: pin
    pin: {pin_d: 4.0, cap_thickness: 0.8}
    max_bridge_mm: 21.0
    source:
      - "Formlabs, 'Design guide for SLA 3D printing': horizontal bridges (supported on both ends) up to 21 mm"
      - "Formlabs, 'Design guide for SLA 3D printing' / 'Print-in-place assemblies': clearance 0.15-0.3 mm, min unsupported wall 0.6 mm"
      - "Formlabs Form 3 technical specifications: build volume 14.5 x 14.5 x 18.5 cm"
  sls:
    description: Selective laser sintering, PA12
    radial_clearance: {default: 0.4, min: 0.3}     # 0.3-0.6, more for larger parts
    axial_clearance: {default: 0.4, min: 0.3}
    min_wall: 0.8
    layer_height: 0.1
    max_height: 300.0                              # Formlabs Fuse 1: 165 x 165 x 300 mm
    max_bridge_mm: null                            # the powder bed supports every overhang
    chord_error: {fraction: 0.1, max: 0.03}
    default_joint: pin
    pin: {pin_d: 5.0, cap_thickness: 1.2}
    source:
      - "Formlabs, 'SLS design guide' (Fuse series, PA12): assembly clearance 0.3-0.6 mm, min wall 0.6-0.8 mm"
      - "Materialise / Xometry SLS PA12 design guidelines: interlocking/moving parts 0.5 mm, larger parts more"
  mjf:
    description: HP Multi Jet Fusion, PA12
    radial_clearance: {default: 0.45, min: 0.4}    # 0.4-0.5
    axial_clearance: {default: 0.4, min: 0.4}
    min_wall: 0.8
    layer_height: 0.08
    max_height: 380.0                              # HP Jet Fusion 5200: 380 x 284 x 380 mm
    max_bridge_mm: null                            # the powder bed supports every overhang
    chord_error: {fraction: 0.1, max: 0.04}
    default_joint: pin
    pin: {pin_d: 5.0, cap_thickness: 1.2}
    source:
      - "HP, 'Design guidelines for HP Multi Jet Fusion 3D printing' (PA12): clearance for moving parts 0.4-0.5 mm, wall thickness >= 0.5-0.8 mm"
      - "HP Jet Fusion 5200 series datasheet: effective build volume 380 x 284 x 380 mm"
  sdm:
    description: Shape deposition manufacturing (Stanford SDM); joints are prefabricated inserts embedded in cast/milled layers
    radial_clearance: {default: 0.05, min: 0.02}   # set by the prefabricated shaft/bushing fit (machined parts)
    axial_clearance: {default: 0.2, min: 0.1}      # sacrificial-material gap milled between layers
    min_wall: 1.0
    layer_height: 0.5                              # deposit-and-machine layers are thick; pockets are milled
    max_height: 100.0                              # bench-top SDM cell (CNC mill Z travel with fixture)
    max_bridge_mm: null                            # sacrificial support material fills every layer
    chord_error: {fraction: 0.1, max: 0.01}
    default_joint: insert
    pin: {pin_d: 3.0, cap_thickness: 1.0}
    insert: {shaft_d: 3.0, bushing_od: 6.0}
    source:
      - "Weiss, Merz, Prinz et al., 'Shape deposition manufacturing of heterogeneous structures', J. Manufacturing Systems 16(4), 1997"
      - "Cham, Bailey, Clark, Full, Cutkosky, 'Fast and robust: hexapedal robots via shape deposition manufacturing', IJRR 21(10), 2002 (embedded prefabricated joints)"
      - "Rajagopalan and Cutkosky, 'Tolerance representation for mechanism assemblies in layered manufacturing', DETC99 (seed paper)"
