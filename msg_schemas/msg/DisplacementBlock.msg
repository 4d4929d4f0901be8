# A block of consecutive samples of the laser displacement sensors under the plate.
#
# Conventions (SI units, REP-103): the track frame (header.frame_id, "plate" by default) has its
# origin at the plate's left end on the plate's top surface, x along the track towards the right
# end, z up. Displacement is the vertical deflection of the plate at a sensor, upward positive,
# relative to the sensor's zero (unloaded plate).
#
# Time mapping: sample k of this block (k = 0 .. n_samples-1) was taken at
#   header.stamp + k * sample_period
# and has the source sample index first_sample_index + k.
#
# Array layout: displacement and status are row-major (n_samples x n_channels) with
# n_channels = len(channel_names) = len(positions): element [k, c] is at index k * n_channels + c.

# Per-sample status codes (status[]). They equal vbi_ros.devices.source.Status (same names and
# values); SpeedBlock defines the same set.
uint8 OK=0                # valid sample
uint8 NO_TARGET=1         # no object in the measuring range
uint8 TOO_CLOSE=2         # target before the start of the measuring range
uint8 TOO_FAR=3           # target beyond the end of the measuring range
uint8 CANNOT_EVALUATE=4   # signal cannot be evaluated
uint8 LASER_OFF=5         # laser switched off
uint8 TRIGGER_TOO_FAST=6  # trigger rate above what the sensor can follow
uint8 OUT_OF_RANGE=7      # analog value outside its valid span (e.g. < 4 mA or > 20 mA)
uint8 SENSOR_ERROR=8      # analog error level or device-reported error
uint8 DROPOUT=9           # sample missing (lost frame)

# stamp: acquisition time of the block's first sample (sample 0); frame_id: track frame of
# the positions (see above).
std_msgs/Header header

# Block counter of this publisher, +1 per block, starting at 0; a gap means lost block(s).
uint64 sequence

# Source sample index of the block's first sample (counts from 0 when the source was opened,
# never resets on reconnect, skips the indices of samples known to be lost). Dimensionless.
uint64 first_sample_index

# Time between consecutive samples, s (1 / sample rate).
float64 sample_period

# Name of each channel (sensor), e.g. "laser_1"; defines the column order.
string[] channel_names

# Position of each channel's measuring point along the track, m, from the plate's left end
# (x in the track frame); same length and order as channel_names.
float64[] positions

# Number of samples (rows) in this block.
uint32 n_samples

# Vertical displacement, m, upward positive; row-major n_samples x n_channels;
# NaN where status != OK.
float64[] displacement

# Per-sample status code (constants above); same shape and layout as displacement.
uint8[] status
