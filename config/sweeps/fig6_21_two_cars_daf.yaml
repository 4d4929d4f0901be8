# Thesis Figure 6.21: DAF at the mid-spans against the speed ratio for several mass ratios,
# two connected cars at constant speed. The thesis finds a new peak at speed ratio 0.0731,
# where the travelling frequency v / d (d = 12.6 cm between adjacent wheel sets) is close to
# the first frequency of the structure (resonance of the connected-car load train).
name: fig6_21_two_cars_daf
description: 'Figure 6.21: two connected cars, DAF vs speed ratio (resonance near 0.073)'
base: two_connected_cars_low_speed
set: {acceleration: 0.0}
options: {mass_ratio_of: structure}
axes:
- param: mass_ratio
  values: [0.05, 0.1, 0.25, 0.35]
- param: speed_ratio
  values: {start: 0.0122, stop: 0.1463, step: 0.0024}
plots:
- {x: speed_ratio, y: daf, by: mass_ratio, title: 'Figure 6.21: DAF vs speed ratio, two connected cars'}
workers: 2
