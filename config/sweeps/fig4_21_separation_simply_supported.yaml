# Thesis Figure 4.21: speed ratio at which a sprung mass starts to separate from a simply
# supported beam, against the mass ratio (vehicle / beam mass). Section 4.3: the 30 m bridge of
# section 3.1.3, contact stiffness k_v = 1e11 N/m, no damping, no irregularities.
# NOTE (shared notes, thesis-errata.md): the figure's claim (onset tending to ~1.3 above mass
# ratio 0.4) is contradicted by independent coupled solutions, which give ~0.3-0.45 for mass
# ratios 0.3-0.6 with separation starting near the exit support. Nothing here is tuned to it.
name: fig4_21_separation_simply_supported
description: 'Figure 4.21: separation onset speed ratio vs mass ratio, simply supported beam'
base:
  structure: {spans: [30.0], EI: 221480000000.0, rhoA: 41742.0, modes: 8, basis: analytic}
  vehicles:
  - {kind: sprung_mass, mass: 125226.0, stiffness: 1.0e+11, speed: 100.0, start: 0.0}
  solver: {dt: 1.0e-4, scheme: coupled, contact_loss: true}
  outputs: {points: [15.0]}
options: {mass_ratio_of: span}
axes:
- param: mass_ratio
  values: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
- param: speed_ratio
  values: {start: 0.1, stop: 1.5, step: 0.05}
plots:
- {kind: onset, x: mass_ratio, over: speed_ratio, title: 'Figure 4.21: separation onset (simply supported)'}
- {x: speed_ratio, y: min_contact_force_N, by: mass_ratio}
workers: 2
