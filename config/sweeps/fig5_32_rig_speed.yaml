# Thesis Figure 5.32: DAF at the four mid-spans of the rig against the car's speed ratio (one
# car, mass ratio 0.41 over the whole structure), at constant speed. Rig model as in
# config/scenarios/one_car_low_speed.yaml (v_cr from its own first frequency; the thesis quotes
# 38.236 m/s from the measured one). The thesis reports contact loss above speed ratio 0.2.
name: fig5_32_rig_speed
description: 'Figure 5.32: rig, DAF vs speed ratio, one car'
base: one_car_low_speed
set: {acceleration: 0.0}
axes:
- param: speed_ratio
  values: {start: 0.015, stop: 0.25, step: 0.005}
plots:
- {x: speed_ratio, y: daf, title: 'Figure 5.32: DAF of the mid-spans vs speed ratio'}
- {x: speed_ratio, y: min_contact_force_N}
workers: 2
