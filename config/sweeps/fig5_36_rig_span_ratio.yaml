# Thesis Figures 5.36-5.37: maximum deflection of the mid-spans against the span ratio
# (wheelbase / span length; the wheelbase alone changes), mass ratio 0.41 (the 4.335 kg car),
# speed ratio 0.027 (about 1.05 m/s), constant speed. The thesis finds minima near span ratios
# 0.7 (first span) and 0.8 (the others); the rig cars have span ratio 0.14 (0.126 m / 0.9 m).
name: fig5_36_rig_span_ratio
description: 'Figure 5.36: rig, peak deflection vs span ratio'
base: one_car_low_speed
set: {acceleration: 0.0, speed_ratio: 0.027}
axes:
- param: span_ratio
  values: {start: 0.1, stop: 3.0, step: 0.1}
plots:
- {x: span_ratio, y: peak_displacement_m, title: 'Figure 5.36: peak deflection vs span ratio'}
workers: 2
