# A block of consecutive samples of the laser vibrometer that reads the model car's speed.
#
# Sign convention: speed is the car's speed along the track, positive in the car's direction of
# travel (a car driving forwards reads > 0 whichever end of the track it starts from; a negative
# value means it moves backwards). The driver applies the sign of the vibrometer's beam
# direction so that this holds.
#
# Time mapping: sample k of this block (k = 0 .. n_samples-1) was taken at
#   header.stamp + k * sample_period
# and has the source sample index first_sample_index + k.

# Per-sample status codes (status[]). They equal vbi_ros.devices.source.Status (same names and
# values); DisplacementBlock defines the same set.
uint8 OK=0                # valid sample
uint8 NO_TARGET=1         # no object in the measuring range
uint8 TOO_CLOSE=2         # target before the start of the measuring range
uint8 TOO_FAR=3           # target beyond the end of the measuring range
uint8 CANNOT_EVALUATE=4   # signal cannot be evaluated
uint8 LASER_OFF=5         # laser switched off
uint8 TRIGGER_TOO_FAST=6  # trigger rate above what the sensor can follow
uint8 OUT_OF_RANGE=7      # analog value outside its valid span (e.g. < 4 mA or > 20 mA)
uint8 SENSOR_ERROR=8      # analog error level or device-reported error
uint8 DROPOUT=9           # sample missing (lost frame, vibrometer signal lost)

# stamp: acquisition time of the block's first sample (sample 0); frame_id: the vibrometer's
# frame (e.g. "vibrometer").
std_msgs/Header header

# Block counter of this publisher, +1 per block, starting at 0; a gap means lost block(s).
uint64 sequence

# Source sample index of the block's first sample (counts from 0 when the source was opened,
# never resets on reconnect, skips the indices of samples known to be lost). Dimensionless.
uint64 first_sample_index

# Time between consecutive samples, s (1 / sample rate).
float64 sample_period

# Number of samples in this block.
uint32 n_samples

# Car speed along the track, m/s, positive in the car's direction of travel (see above);
# n_samples values; NaN where status != OK.
float64[] speed

# Per-sample status code (constants above); n_samples values.
uint8[] status
