# Beyond the paper: the four-axis command (Figs. 11-13) with the task-space laws' nominal
# model extended by the legs' and rotors' inertia and weight, computed from the plant
# (controller.nominal_model: plate_and_legs; the paper's model is the plate alone). The
# legs' 49 N of weight is what leaves the plate-only laws a heave offset of about
# weight / Kp_z = 0.2 mm.
name: four_axis_legs_model
description: "Beyond the paper: four-axis command, nominal model with the legs and rotors."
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
  nominal_model: plate_and_legs
logging:
  metrics_start: 1.0
