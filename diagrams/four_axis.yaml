# Paper Figs. 11-13: roll 2 deg/1 Hz, pitch 5 deg/0.5 Hz, yaw 2.5 deg/1 Hz, heave 5 mm/0.5 Hz.
# Amplitudes in mm (x, y, z) and deg (roll, pitch, yaw); frequencies in Hz.
name: four_axis
description: "Multi-axis tracking (Figs. 11-13): the paper's four-axis sinusoidal command."
duration: 5.0
command:
  fade_in: 1.0
  sinusoids:
    - {axis: roll, amplitude: 2.0, frequency: 1.0}
    - {axis: pitch, amplitude: 5.0, frequency: 0.5}
    - {axis: yaw, amplitude: 2.5, frequency: 1.0}
    - {axis: z, amplitude: 5.0, frequency: 0.5}
controller:
  kind: RNTC
logging:
  metrics_start: 1.0
