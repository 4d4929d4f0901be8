# Thesis Figure 3.8: DAF of a simply supported 30 m beam and of a two-span continuous beam
# (2 x 30 m) under a moving constant force, against the speed ratio v / v_cr (eq. 3.47).
# Section 3.1.3 bridge: EI = 28.25e9 x 7.84 N m^2, rhoA = 5400 x 7.73 kg/m, P = 4.255e4 x 9.81 N,
# 8 exact modes, no damping. Expected (errata note, reproduced by the closed forms):
# simply supported peak 1.73-1.75 near 0.6; second mid-span of the two-span beam 3.21 near 0.88.
name: fig3_8_daf_speed_ratio
description: 'Figure 3.8: DAF vs speed ratio, simply supported and two-span beams'
base:
  structure: {spans: [30.0, 30.0], EI: 221480000000.0, rhoA: 41742.0, modes: 8, basis: analytic,
              damping_ratio: 0.0}
  vehicles:
  - {kind: force, magnitude: 417415.5, speed: 100.0, start: 0.0}
  solver: {dt: 0.001, scheme: coupled, contact_loss: false}
axes:
- name: beam
  cases:
    simply_supported: {structure.spans: [30.0], outputs.points: [15.0]}
    two_span: {structure.spans: [30.0, 30.0], outputs.points: [15.0, 45.0]}
- param: speed_ratio
  values: {start: 0.05, stop: 1.0, step: 0.01}
plots:
- {x: speed_ratio, y: daf, by: beam, title: 'Figure 3.8: DAF vs speed ratio'}
workers: 2
