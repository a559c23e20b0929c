# Beyond the paper: the four-axis command with a 12 kg payload (half the plate's mass, its
# centre of mass 0.1 m above the plate) that only the plant knows about. The controllers keep
# the paper's nominal model of the bare 24 kg plate: this is the model error RNTC's robust term
# is meant to absorb.
name: four_axis_payload
description: "Beyond the paper: four-axis command with an unmodelled 12 kg payload."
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
logging:
  metrics_start: 1.0
