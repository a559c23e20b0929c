# Beyond the paper: four_axis_payload under RNTC with an integral of the pose error added to
# Eq. 13 (controller.task_space.Ki, diagonal; zero in the paper). The integral time constants
# Kp / Ki are 0.15-0.35 s (corner frequencies well below the loop's bandwidth); it removes
# the heave offset that the payload's (and the legs') unmodelled weight leaves under a
# PD-type law.
name: four_axis_payload_integral
description: "Beyond the paper: the payload run under RNTC with a task-space integral term."
duration: 5.0
plant:
  payload_mass: 12.0
  payload_height: 0.1
command:
  fade_in: 1.0
  sinusoids:
    - {axis: roll, amplitude: 2.0, frequency: 1.0}
    - {axis: pitch, amplitude: 5.0, frequency: 0.5}
    - {axis: yaw, amplitude: 2.5, frequency: 1.0}
    - {axis: z, amplitude: 5.0, frequency: 0.5}
controller:
  kind: RNTC
  task_space:
    Ki: [2.0e+5, 2.0e+5, 1.25e+6, 1.0e+4, 1.0e+4, 7.0e+3]
logging:
  metrics_start: 1.0
