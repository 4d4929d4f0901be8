# Thesis Figures 5.38-5.45: influence of the wheel-rail contact stiffness on the DAF, mass
# ratio 0.41, car speeds 1.05 m/s (speed ratio 0.027) and 5.74 m/s (0.15), constant speed.
# The thesis's x axis is the stiffness of one wheel spring (1e2 .. 1e5 N/m and beyond); the
# model's contact stiffness is per axle = 2 x per wheel (two wheels in parallel).
name: fig5_38_rig_contact_stiffness
description: 'Figure 5.38: rig, DAF vs contact stiffness at two speeds'
base: one_car_low_speed
set: {acceleration: 0.0}
axes:
- param: speed
  values: [1.05, 5.74]
- param: stiffness
  values: {start: 2.0e+2, stop: 2.0e+7, num: 11, log: true}
plots:
- {x: stiffness, y: daf, by: speed, logx: true, title: 'Figure 5.38: DAF vs contact stiffness (per axle)'}
- {x: stiffness, y: min_contact_force_N, by: speed, logx: true}
workers: 2
