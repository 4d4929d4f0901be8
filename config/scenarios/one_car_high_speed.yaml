# Thesis Test 3 (section 5.3): one car at high speed; the deceleration is not given in the text, -0.06 m/s^2 assumed (mid of the 0.04-0.08 range)
# Generated from config/rig.yaml (configuration 'chapter5', updated parameters) by
# `python -m vbi_ros.rig.scenarios`; edit the rig file, not this one. Output points: the
# displacement sensors and the mid-spans. The car starts with its front axle at the plate's
# left end (x = 0) at t = 0; 1 s of free vibration is simulated after the last car leaves.
name: one_car_high_speed
description: 'Thesis Test 3 (section 5.3): one car at high speed; the deceleration is not given in the
  text, -0.06 m/s^2 assumed (mid of the 0.04-0.08 range)'
structure:
  spans: [0.9, 0.9, 0.9, 0.9]
  EI: 229.741074
  rhoA: 2.941734
  modes: 8
  basis: fe
  elements_per_span: 24
  damping_ratio: 0.0
  support_stiffness: 1858000.0
  point_springs:
  - {x: 0.45, k: 9379.0, mass: 0.0673, c: 1.487}
  - {x: 1.35, k: 9379.0, mass: 0.0673, c: 1.487}
  - {x: 2.25, k: 9379.0, mass: 0.0673, c: 1.487}
  - {x: 3.15, k: 9379.0, mass: 0.0673, c: 1.487}
vehicles:
- {name: car1, kind: rigid_car, mass: 4.335, pitch_inertia: 0.012, wheelbase: 0.126, stiffness: 200000.0,
  speed: 2.44, acceleration: -0.06, start: -0.063, start_time: 0.0}
solver: {dt: 0.0005, scheme: coupled, contact_loss: true}
outputs:
  points: [0.45, 1.35, 2.25, 3.15]
  free_vibration_s: 1.0
