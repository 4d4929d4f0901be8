# Thesis Figure 6.24: DAF at the mid-spans against the initial speed ratio for several car
# accelerations, two connected cars, mass ratio 0.35.
name: fig6_24_two_cars_acceleration
description: 'Figure 6.24: two connected cars, DAF vs initial speed ratio for several accelerations'
base: two_connected_cars_low_speed
set: {mass_ratio: 0.35}
options: {mass_ratio_of: structure}
axes:
- param: acceleration
  values: [0.0, -0.035, -0.07, -0.14]
- param: speed_ratio
  values: [0.0488, 0.061, 0.0731, 0.0853, 0.0975, 0.1097, 0.1219, 0.1341, 0.1463]
plots:
- {x: speed_ratio, y: daf, by: acceleration, title: 'Figure 6.24: DAF vs initial speed ratio and acceleration'}
workers: 2
