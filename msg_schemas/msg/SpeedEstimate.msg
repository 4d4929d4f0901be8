# Kinematic estimate of one car's motion along the track, fitted to the vibrometer samples.
#
# Model (constant acceleration), for a time t:
#   v(t) = v0 + a * (t - t_ref)                                  speed, m/s
#   x(t) = x(header.stamp) + direction * integral of v from header.stamp to t
# Speeds are positive in the car's direction of travel (as in SpeedBlock); positions are along
# the track in the track frame (header.frame_id, "plate" by default: origin at the plate's left
# end, x along the track towards the right end, z up; REP-103).
# The car's position is that of its reference point: the contact point of its leading axle
# (the first axle in the direction of travel). It is negative before the plate's left end.

# Direction of travel along the track frame's x axis (direction).
int8 DIRECTION_POSITIVE_X=1   # the car drives from the plate's left end towards its right end
int8 DIRECTION_NEGATIVE_X=-1  # the car drives from the plate's right end towards its left end

# stamp: time at which speed and position below are evaluated (the time of the newest sample
# used, or later while extrapolating); frame_id: track frame of position.
std_msgs/Header header

# Car index in the run, 0 for the first car detected, +1 per car.
uint32 car_index

# Direction of travel along x (DIRECTION_* constants above).
int8 direction

# Reference time of the model (the time at which v0 applies).
builtin_interfaces/Time t_ref

# Speed at t_ref, m/s, positive in the direction of travel.
float64 v0

# Acceleration along the direction of travel, m/s^2 (positive = speeding up when v > 0).
float64 a

# Covariance of (v0, a), row-major 2x2:
# [var(v0) (m/s)^2, cov(v0, a) m^2/s^3, cov(a, v0) m^2/s^3, var(a) (m/s^2)^2].
float64[4] covariance

# Speed at header.stamp, m/s, positive in the direction of travel.
float64 speed

# Position of the car's reference point at header.stamp, m along the track from the plate's
# left end (x in the track frame).
float64 position

# Fraction of the samples in the fit window accepted as inliers, 0..1 (dimensionless).
float64 inlier_fraction

# Number of vibrometer samples the fit used (inliers).
uint32 n_samples_used

# True when the estimate is usable (enough inliers, fit converged); false: ignore the numbers.
bool valid

# True when the vibrometer signal is lost and speed/position are extrapolated from the model.
bool extrapolating

# Free-form human-readable remark (e.g. why the estimate is invalid); empty when none.
string note
