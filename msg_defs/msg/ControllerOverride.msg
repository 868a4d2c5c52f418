# Replaces one inner-loop controller output of the (simulated) flight controller, e.g. by the MRFT relay.
# While active, `command` is added to the hover feed-forward in place of the PD controller's output.
# The vehicle echoes what it applies on control/override_applied (same type): header.stamp = the vehicle
# time from which the output is in force, `command` = the output applied (MODE_MRFT: the relay's output).

uint8 CHANNEL_Z=0
uint8 CHANNEL_ROLL=1
uint8 CHANNEL_PITCH=2

# MODE_COMMAND: `command` replaces the controller output (the sender runs any relay; its transport delay is
# in the loop). MODE_MRFT: the vehicle runs the MRFT relay (eq 15) itself on its own measurement of the
# channel against its own setpoint, with amplitude h = `command` and the mrft_* settings below, so the
# transport delay to the sender stays out of the loop; the sender re-sends the request (a request older
# than the vehicle's timeout ends the relay).
uint8 MODE_COMMAND=0
uint8 MODE_MRFT=1

std_msgs/Header header
uint8 channel        # one of the CHANNEL_ constants
bool active          # false hands the channel back to its controller
float64 command      # z: collective command offset from hover [normalised]; roll/pitch: torque command [normalised]
uint8 mode           # one of the MODE_ constants (default MODE_COMMAND)
float64 mrft_beta                   # MODE_MRFT: beta in (-1, 1)
float64 mrft_noise_band             # MODE_MRFT: noise band of the switching [channel units: m for z]
float64 mrft_min_switch_interval_s  # MODE_MRFT: minimum time between relay switches [s]
float64 mrft_max_error              # MODE_MRFT: |error| beyond this ends the relay [channel units]; 0 = no limit
