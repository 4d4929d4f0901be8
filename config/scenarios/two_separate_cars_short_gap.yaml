# Section 6.3.1: two separate cars, 2.385 s gap
# Generated from config/rig.yaml (configuration 'chapter6', updated parameters) by
# `python -m vbi_ros.rig.scenarios`; edit the rig file, not this one. Output points: the
# displacement sensors and the mid-spans. The car starts with its front axle at the plate's
# left end (x = 0) at t = 0; 1 s of free vibration is simulated after the last car leaves.
name: two_separate_cars_short_gap
description: 'Section 6.3.1: two separate cars, 2.385 s gap'
structure:
  spans: [0.9, 0.9, 0.9, 0.9]
  EI: 187.405962
  rhoA: 2.941734
  modes: 8
  basis: fe
  elements_per_span: 24
  damping_ratio: 0.0
  rotational_stiffness: 826.6
  point_springs:
  - {x: 0.181, k: 8548.0, mass: 0.0673, c: 1.487}
  - {x: 1.081, k: 8548.0, mass: 0.0673, c: 1.487}
  - {x: 1.981, k: 8548.0, mass: 0.0673, c: 1.487}
  - {x: 2.881, k: 8548.0, mass: 0.0673, c: 1.487}
vehicles:
- {name: car1, kind: rigid_car, mass: 4.335, pitch_inertia: 0.012, wheelbase: 0.126, stiffness: 200000.0,
  speed: 1.21, acceleration: -0.0647, start: -0.063, start_time: 0.0}
- {name: car2, kind: rigid_car, mass: 4.207, pitch_inertia: 0.012, wheelbase: 0.126, stiffness: 200000.0,
  speed: 1.59, acceleration: -0.0461, start: -0.063, start_time: 2.385}
solver: {dt: 0.0005, scheme: coupled, contact_loss: true}
outputs:
  points: [0.45, 1.35, 2.25, 3.15]
  free_vibration_s: 1.0
