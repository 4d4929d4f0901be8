# Thesis Figure 5.33: speed ratio at which contact loss begins, against the car's mass ratio
# (car mass over the whole rig structure, 10.59 kg), one car at constant speed.
name: fig5_33_rig_contact_loss_mass
description: 'Figure 5.33: rig, contact-loss onset speed ratio vs mass ratio'
base: one_car_low_speed
set: {acceleration: 0.0}
options: {mass_ratio_of: structure}
axes:
- param: mass_ratio
  values: [0.1, 0.2, 0.3, 0.41, 0.5, 0.6]
- param: speed_ratio
  values: {start: 0.05, stop: 0.5, step: 0.025}
plots:
- {kind: onset, x: mass_ratio, over: speed_ratio, title: 'Figure 5.33: contact-loss onset (rig, one car)'}
workers: 2
