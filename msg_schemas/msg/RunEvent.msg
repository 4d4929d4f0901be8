# A discrete event of a test run on the rig (run start/end, car detected / on / off the plate).

# Event kinds (event). 0 is not a valid event (an uninitialised message).
uint8 CAR_DETECTED=1    # a car was detected approaching the plate (speed signal acquired)
uint8 CAR_ON_PLATE=2    # the car's leading axle reached the plate
uint8 CAR_LEFT_PLATE=3  # the car's trailing axle left the plate
uint8 RUN_STARTED=4     # a run started (acquisition armed)
uint8 RUN_FINISHED=5    # the run finished

# stamp: time the event happened (not when it was published); frame_id: track frame
# ("plate"), may be empty.
std_msgs/Header header

# Event kind (constants above).
uint8 event

# Car index in the run (0 for the first car, as in SpeedEstimate.car_index) for CAR_* events;
# 0 and meaningless for RUN_* events.
uint32 car_index

# Identifier of the run the event belongs to (e.g. "2024-05-14T10-31-07_one_car_low_speed").
string run_id

# Free-form human-readable detail; empty when none.
string detail
