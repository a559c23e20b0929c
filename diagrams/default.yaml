# The built-in default scenario: the paper's four-axis command under RNTC, 5 s.
# Every key not listed keeps its default (the paper's platform, sensors, estimator, gains).
name: default
description: "Default: four-axis command, RNTC, full plant with friction and sensor noise."
duration: 5.0
command:
  fade_in: 1.0
  sinusoids:
    - {axis: roll, amplitude: 2.0, frequency: 1.0}
    - {axis: pitch, amplitude: 5.0, frequency: 0.5}
    - {axis: yaw, amplitude: 2.5, frequency: 1.0}
    - {axis: z, amplitude: 5.0, frequency: 0.5}
