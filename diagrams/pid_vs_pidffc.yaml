# Paper Fig. 7: joint-space PID with and without the friction feed-forward, roll 5 deg / 0.5 Hz.
# `stewart-drake simulate diagrams/pid_vs_pidffc.yaml --controller PID` gives the other half.
name: pid_vs_pidffc
description: "PID vs PIDFFC (Fig. 7): the joint-space PID with and without friction feed-forward."
duration: 5.0
command:
  fade_in: 1.0
  sinusoids:
    - {axis: roll, amplitude: 5.0, frequency: 0.5}
controller:
  kind: PIDFFC
logging:
  metrics_start: 1.0
