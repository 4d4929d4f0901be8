# The vehicle-bridge-interaction lab rig: a 4-span continuous steel plate with two rails glued on
# top, pinned at 5 supports, one actuator rod under each span, model cars rolling across.
#
# One file every tool reads (simulator, drivers, predictor, reports): vbi_ros.rig.load_rig().
# Units: SI throughout (m, kg, s, N, Pa). Unknown keys are errors.
# Coordinates: x along the track, 0 at the first (entry) support of the plate, +x the cars'
# direction of travel; the plate ends at sum(spans) = 3.6 m. Vertical w positive upward.
# Facts: thesis sections 5.2.1-5.2.5 and 6.1-6.2, shared/notes/thesis-errata.md ("The rig").
# Values the thesis only showed in (missing) figures are listed under `assumptions:` below.
# `vbi rig show` prints the derived section properties, masses and frequencies.
schema_version: 1
name: vbi-4span-plate-rig
description: >-
  Four-span continuous plate (4 x 0.9 m) with two copper-alloy rails, four actuators (grounded
  springs with moving mass and damping), displacement sensors under each span, a laser
  vibrometer for the car speed.
source: "thesis ch. 5-6 (shared/thesis/000_3a74814a18e62902.txt); shared/notes/thesis-errata.md"
units: SI

plate:
  width: 0.10167            # m (101.67 mm)
  thickness: 0.00316        # m (3.16 mm)
  youngs_modulus: 183.4e+9  # Pa, from modal testing of a plate specimen (5.2.2)
  density: 7699.8           # kg/m^3

rails:
  count: 2
  area: 28.0e-6             # m^2 each, from the CAD profile of the rail section
  second_moment: 207.0e-12  # m^4 each, about the rail's own centroid
  youngs_modulus: 86.6e+9   # Pa (copper alloy), from modal testing of a rail specimen
  density: 8356.5           # kg/m^3
  width: 0.00685            # m
  height: 0.00852           # m
  centroid_height: 0.00426  # m, rail centroid above the plate's top surface (assumed: mid rail height)
  gauge: 0.060              # m between the rails' centre lines (assumed)

section:
  # EI of the beam model: 0 = no composite action (84.9 N m^2), 1 = full composite action by the
  # parallel-axis theorem (237.7 N m^2). EI / rhoA given here directly override the computed values.
  composite_action: 1.0
  EI: null                  # N m^2
  rhoA: null                # kg/m (computed: 2.942)

spans: [0.9, 0.9, 0.9, 0.9] # m

supports:
  kind: pinned              # five pin supports: only rotation allowed (5.2.5)
  interior_stiffness: null  # N/m, nominal: rigid (a number, or one per interior support)
  rotational_stiffness: 0.0 # N m/rad at every support, nominal: free rotation

actuators:                  # one per span; nominal positions mid-span (assumed), see configurations
  - {name: A1, x: 0.45, stiffness: 8548.0, rod_mass: 0.050, shaker_mass: 0.0173, damping: 1.487}
  - {name: A2, x: 1.35, stiffness: 8548.0, rod_mass: 0.050, shaker_mass: 0.0173, damping: 1.487}
  - {name: A3, x: 2.25, stiffness: 8548.0, rod_mass: 0.050, shaker_mass: 0.0173, damping: 1.487}
  - {name: A4, x: 3.15, stiffness: 8548.0, rod_mass: 0.050, shaker_mass: 0.0173, damping: 1.487}
# stiffness: 8548 N/m average (tension/compression tests); the impact test of a shaker gave
# 7903.1 N/m with moving mass 17.3 g (eqs. 5.10-5.11); damping 1.487 N s/m (eq. 5.13).

track:                      # rigid extra spans, not part of the beam model
  approach_length: 0.5      # m (assumed)
  exit_length: 0.5          # m (assumed)

sensors:
  displacement:             # optoNCDT 1401 laser transducers, one below each span
    - {name: D1, x: 0.45, line: plate_centre, side: below, model: optoNCDT 1401}
    - {name: D2, x: 1.35, line: plate_centre, side: below, model: optoNCDT 1401}
    - {name: D3, x: 2.25, line: plate_centre, side: below, model: optoNCDT 1401}
    - {name: D4, x: 3.15, line: plate_centre, side: below, model: optoNCDT 1401}
  vibrometer:               # Polytec PSV-500, measures the speed of one car at a time
    name: LDV
    model: Polytec PSV-500
    x: 4.1                  # m, where the beam meets the track axis: the far end of the exit track
    looks: "-x"             # the beam travels against the direction of travel ...
    sees: front             # ... so it sees the front of an approaching car

cars:
  car1:
    mass: 4.335             # kg, car body with added mass No. 1 (mass ratio 0.41 of 10.59 kg)
    added_mass_label: "No. 1"
    mass_without_added_mass: null   # kg, not given in the thesis
    pitch_inertia: 0.012    # kg m^2 (see errata: Table 5.3 pitch values imply 0.005735)
    wheelbase: 0.126        # m
    body_length: 0.208      # m
    contact_stiffness_per_wheel: 1.0e+5   # N/m, wheel-rail contact spring
    wheels_per_axle: 2
  car2:
    mass: 4.207             # kg, car body with added mass No. 2 (mass ratio 0.40)
    added_mass_label: "No. 2"
    mass_without_added_mass: null
    pitch_inertia: 0.012    # kg m^2 (assumed equal to car 1)
    wheelbase: 0.126        # m (assumed equal to car 1)
    body_length: 0.208      # m (assumed equal to car 1)
    contact_stiffness_per_wheel: 1.0e+5
    wheels_per_axle: 2

connector:
  gap: 0.126                # m, leader's rear axle to follower's front axle (d = 12.6 cm, 6.2)
  description: aluminium stick; each car pitches on its own

default_configuration: chapter5

configurations:
  bare:
    description: plate and rails on the five pin supports, actuators not attached (Table 5.1)
    actuators_attached: false
    measured:
      frequencies_hz: [17.386, 19.779, 25.257, 31.436]
      source: "thesis Table 5.1 (modal testing, LMS system, accelerometers)"
      date: null            # not stated in the thesis
      method: impact modal test
    updated:
      date: '2026-12-14'
      source: 'vbi update, measured: thesis Table 5.1 (modal testing, LMS system, accelerometers)'
      fit: [EI_factor, rotational_stiffness]
      parameters: {EI_factor: 0.7709, rotational_stiffness: 248.7}
      model_hz: [17.333, 19.862, 25.228, 31.434]
      error_pct: [-0.3, 0.42, -0.11, -0.01]
      max_abs_error_pct: 0.42

  chapter5:
    description: layout of Figure 5.3 (one-car tests of chapter 5)
    actuators_attached: true
    actuator_x: [0.45, 1.35, 2.25, 3.15]   # m (assumed mid-span: Figure 5.3 is missing)
    measured:
      frequencies_hz: [21.242, 23.381, 28.632, 36.374, 68.541, 73.564, 83.080, 93.560]
      source: "thesis Table 5.2, 'Experimental' row"
      date: null            # not stated in the thesis
      method: modal testing of the plate with actuators attached
      thesis_model_hz: [20.376, 22.582, 28.180, 34.990, 65.417, 71.036, 82.704, 95.278]
      thesis_model: "ABAQUS shell (S4R) + beam (B31) model, offset ratio 1.87"
    updated:
      date: '2026-12-14'
      source: 'vbi update, measured: thesis Table 5.2, ''Experimental'' row'
      fit: [EI_factor, support_stiffness, actuator_stiffness]
      parameters: {EI_factor: 0.9665, actuator_stiffness: 9379.0, support_stiffness: 1858000.0}
      model_hz: [21.192, 23.421, 29.033, 35.726, 68.551, 73.405, 83.547, 93.579]
      error_pct: [-0.24, 0.17, 1.4, -1.78, 0.01, -0.22, 0.56, 0.02]
      max_abs_error_pct: 1.78

  chapter6:
    description: layout of Figure 6.1 (two-car tests of chapter 6; actuators moved slightly)
    actuators_attached: true
    actuator_x: [0.45, 1.35, 2.25, 3.15]   # m (assumed mid-span: Figure 6.1 is missing)
    measured:
      frequencies_hz: [21.781, 23.676, 27.995, 33.386, 68.573, 72.964, 81.002, 89.935]
      source: "thesis Table 6.1, 'Measured Fre.' row"
      date: null            # not stated in the thesis
      method: modal testing of the plate with actuators attached
      thesis_model_hz: [20.218, 22.465, 28.069, 34.919, 65.921, 71.591, 83.429, 96.343]
      thesis_model: "ABAQUS shell (S4R) + beam (B31) model, offset ratio 1.885"
    updated:
      date: '2026-12-14'
      source: 'vbi update, measured: thesis Table 6.1, ''Measured Fre.'' row'
      fit: [EI_factor, rotational_stiffness, actuator_offset]
      parameters:
        EI_factor: 0.7884
        actuator_x: [0.181, 1.081, 1.981, 2.881]
        rotational_stiffness: 826.6
      model_hz: [21.671, 23.948, 28.183, 32.976, 67.636, 72.412, 81.3, 90.846]
      error_pct: [-0.5, 1.15, 0.67, -1.23, -1.37, -0.76, 0.37, 1.01]
      max_abs_error_pct: 1.37

assumptions:
  - field: rails.centroid_height
    note: mid rail height (rectangular rail); the real profile is not rectangular. Full composite action with it gives 237.7 N m^2 (errata).
  - field: rails.gauge
    note: rail spacing not given; only used to place sensors on a rail line.
  - field: actuators[*].x
    note: actuator positions were only drawn in Figures 5.3 / 6.1 (missing); nominal mid-span, the updated positions per configuration are fitted.
  - field: configurations.chapter5.actuator_x
    note: Figure 5.3 missing; mid-span assumed before updating.
  - field: configurations.chapter6.actuator_x
    note: Figure 6.1 missing ("location of actuators slightly different"); mid-span assumed before updating.
  - field: sensors.displacement[*].x
    note: sensor positions only in Figure 5.3 (missing); mid-span assumed (the thesis compares deflections at four points, one per span).
  - field: sensors.displacement[*].line
    note: the lasers look at the underside of the plate; its centre line assumed.
  - field: sensors.vibrometer
    note: position and direction of the vibrometer only in Figure 5.3; assumed at the far end of the exit track looking back at the approaching car.
  - field: track
    note: lengths of the extra (approach / exit) spans not given ("quite short").
  - field: cars.car2.pitch_inertia
    note: not given for car 2; car 1's value assumed.
  - field: cars.car2.wheelbase
    note: not given for car 2; car 1's value assumed.
  - field: cars.car2.body_length
    note: not given for car 2; car 1's value assumed.
