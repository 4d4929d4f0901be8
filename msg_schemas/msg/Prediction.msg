# A block of the live model's prediction on the displacement sensors' sample grid.
#
# Conventions (SI units, REP-103): the track frame (header.frame_id, "plate" by default) has its
# origin at the plate's left end on the plate's top surface, x along the track towards the right
# end, z up. Displacements and heave are upward positive.
#
# Time mapping: row k (k = 0 .. n_samples-1) is the state at
#   header.stamp + k * sample_period
# which is the time of the displacement sensors' sample first_sample_index + k, so a
# Prediction row lines up with the DisplacementBlock sample of the same index.
#
# Array layout: every 2-D array is row-major (n_samples x n_columns): element [k, j] is at
# index k * n_columns + j, with n_columns = n_points, n_axles, n_cars or n_modes, where
#   n_points = len(point_names) = len(positions)
#   n_axles  = len(axle_car)
#   n_cars   = len(car_indices)
#   n_modes  = n_modes

# stamp: time of row 0 (a sample time of the displacement sensors); frame_id: track frame of
# positions.
std_msgs/Header header

# Block counter of this publisher, +1 per block, starting at 0; a gap means lost block(s).
uint64 sequence

# Model revision: +1 each time the speed estimate changes and the prediction is re-simulated;
# blocks with different revisions come from different simulations.
uint32 revision

# Displacement-sensor sample index of row 0 (see DisplacementBlock.first_sample_index).
uint64 first_sample_index

# Time between consecutive rows, s (the displacement sensors' sample period).
float64 sample_period

# Number of rows (time steps) in this block.
uint32 n_samples

# Name of each prediction point (e.g. the displacement channel it corresponds to, "laser_1").
string[] point_names

# Position of each prediction point along the track, m, from the plate's left end (x).
float64[] positions

# Predicted vertical plate displacement at the points, m, upward positive;
# row-major n_samples x n_points.
float64[] displacement

# Car index (as in SpeedEstimate.car_index) of each car column; defines the car column order.
uint32[] car_indices

# For each axle column: the car index (as in SpeedEstimate.car_index) the axle belongs to.
# Axles of one car are consecutive, leading axle (first in the direction of travel) first.
uint32[] axle_car

# Axle-plate contact force, N, compression positive (the wheel presses on the plate);
# row-major n_samples x n_axles; 0 while the axle is off the plate or lifted off.
float64[] axle_force

# Axle contact state: 1 = wheel in contact with the plate, 0 = not in contact (lifted off or
# off the plate); row-major n_samples x n_axles.
uint8[] axle_contact

# Car body heave (vertical displacement of its centre of mass from static equilibrium), m,
# upward positive; row-major n_samples x n_cars.
float64[] car_heave

# Car body pitch, rad, right-handed about the car's y axis (REP-103 body frame: x in the
# direction of travel, y left, z up), so positive = nose down; from static equilibrium;
# row-major n_samples x n_cars.
float64[] car_pitch

# Number of modes (columns of modal_coordinates).
uint32 n_modes

# Modal coordinates of the plate, m (mode shapes normalised to a unit peak displacement, so a
# coordinate is the mode's peak contribution); mode order as in the model, lowest natural
# frequency first; row-major n_samples x n_modes.
float64[] modal_coordinates
