# Thesis Figure 6.20: speed ratio at which contact loss begins against the mass ratio, for one
# car and for two connected cars (the total mass shared equally, adjacent wheel sets 12.6 cm
# apart), constant speed, on the rig.
name: fig6_20_onset_one_vs_two_cars
description: 'Figure 6.20: contact-loss onset, one car vs two connected cars'
base: two_connected_cars_low_speed
set: {acceleration: 0.0}
options: {mass_ratio_of: structure, car_gap: 0.126}
axes:
- param: n_cars
  values: [1, 2]
- param: mass_ratio
  values: [0.1, 0.2, 0.3, 0.4, 0.5]
- param: speed_ratio
  values: {start: 0.05, stop: 0.5, step: 0.025}
plots:
- {kind: onset, x: mass_ratio, over: speed_ratio, by: n_cars, title: 'Figure 6.20: contact-loss onset'}
workers: 2
