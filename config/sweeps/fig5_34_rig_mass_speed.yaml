# Thesis Figure 5.34: DAF at the four mid-spans against mass ratio and speed ratio (one car,
# constant speed) on the rig.
name: fig5_34_rig_mass_speed
description: 'Figure 5.34: rig, DAF vs speed ratio for several mass ratios'
base: one_car_low_speed
set: {acceleration: 0.0}
options: {mass_ratio_of: structure}
axes:
- param: mass_ratio
  values: [0.1, 0.2, 0.3, 0.35, 0.41]
- param: speed_ratio
  values: {start: 0.015, stop: 0.2, step: 0.005}
plots:
- {x: speed_ratio, y: daf, by: mass_ratio, title: 'Figure 5.34: DAF vs speed ratio and mass ratio'}
workers: 2
