# Paper Fig. 6: the estimated roll rate against the rate gyro under roll 5 deg / 0.5 Hz.
name: angular_rate_check
description: "Angular-rate check (Fig. 6): estimated body rates vs the rate gyro."
duration: 5.0
command:
  fade_in: 1.0
  sinusoids:
    - {axis: roll, amplitude: 5.0, frequency: 0.5}
controller:
  kind: RNTC
logging:
  metrics_start: 1.0
