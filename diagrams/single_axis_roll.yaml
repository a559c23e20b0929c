# Paper Figs. 8-10: roll 5 deg at 0.5 Hz; the other five axes are held at home.
name: single_axis_roll
description: "Single-axis tracking (Figs. 8-10): roll 5 deg / 0.5 Hz."
duration: 5.0
command:
  fade_in: 1.0
  sinusoids:
    - {axis: roll, amplitude: 5.0, frequency: 0.5}
controller:
  kind: RNTC
logging:
  metrics_start: 1.0
