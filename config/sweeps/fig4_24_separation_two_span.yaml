# Thesis Figure 4.24: speed ratio at which a sprung mass starts to separate from a two-span
# continuous beam (2 x 30 m, the bridge of section 3.1.3), against the mass ratio (per span,
# as in chapter 4). Contact stiffness k_v = 2e10 N/m. The thesis quotes an onset tending to
# about 0.25 above mass ratio 0.3. dt = 1e-4 s (the thesis used 1e-5; see the errata note
# for the convergence check with 8 and 16 modes).
name: fig4_24_separation_two_span
description: 'Figure 4.24: separation onset speed ratio vs mass ratio, two-span beam'
base:
  structure: {spans: [30.0, 30.0], EI: 221480000000.0, rhoA: 41742.0, modes: 8, basis: analytic}
  vehicles:
  - {kind: sprung_mass, mass: 125226.0, stiffness: 2.0e+10, speed: 100.0, start: 0.0}
  solver: {dt: 1.0e-4, scheme: coupled, contact_loss: true}
  outputs: {points: [15.0, 45.0]}
options: {mass_ratio_of: span}
axes:
- param: mass_ratio
  values: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
- param: speed_ratio
  values: {start: 0.1, stop: 1.2, step: 0.05}
plots:
- {kind: onset, x: mass_ratio, over: speed_ratio, title: 'Figure 4.24: separation onset (two-span)'}
workers: 2
