# Paper Fig. 5: inverse kinematics of the estimated pose against the measured lengths,
# under the four-axis command (claim: below 0.1 % of the 435 mm home length).
name: estimator_check
description: "Estimator check (Fig. 5): IK of the estimate vs the measured cylinder lengths."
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
