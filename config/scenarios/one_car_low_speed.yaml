# Thesis Test 2: one car (with mass No. 1), low speed
# On the nominal rig model: EI with full composite action (237.7 N m^2), actuators
# assumed at mid-span (their positions were only drawn in the thesis's figures).
# Contact stiffness per axle = 2 x 1e5 N/m (two wheels per axle). Speeds and decelerations
# from the thesis (see shared notes, thesis-errata.md). Output points: the four mid-spans.
name: one_car_low_speed
description: 'Thesis Test 2: one car (with mass No. 1), low speed'
structure:
  spans: [0.9, 0.9, 0.9, 0.9]
  EI: 237.7
  rhoA: 2.942
  modes: 8
  basis: fe
  elements_per_span: 24
  damping_ratio: 0.0
  point_springs:
  - {x: 0.45, k: 8548.0, mass: 0.0673, c: 1.487}
  - {x: 1.35, k: 8548.0, mass: 0.0673, c: 1.487}
  - {x: 2.25, k: 8548.0, mass: 0.0673, c: 1.487}
  - {x: 3.15, k: 8548.0, mass: 0.0673, c: 1.487}
vehicles:
- {kind: rigid_car, name: car1, mass: 4.335, pitch_inertia: 0.012, wheelbase: 0.126,
  stiffness: 200000.0, speed: 1.171, acceleration: -0.07137, start: -0.063, start_time: 0.0}
solver: {dt: 0.0005, scheme: coupled, contact_loss: true}
outputs:
  points: [0.45, 1.35, 2.25, 3.15]
