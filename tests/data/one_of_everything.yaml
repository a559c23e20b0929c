# One of everything the scenario schema offers, in one short run (tests/test_scenario_library.py):
# a CSV pose table plus a sinusoid, an unmodelled payload, Drake's SAP ball constraints on a
# discrete plant, RNTC with a task-space integral term, friction off, exact sensors.
name: one_of_everything
description: "CSV command, payload, ball constraint, integral term, friction and sensors off."
duration: 0.3
command:
  csv_file: ""                    # set by the test (--set command.csv_file=...)
  fade_in: 0.1
  sinusoids:
    - {axis: yaw, amplitude: 0.5, frequency: 2.0}
plant:
  closure: ball_constraint
  payload_mass: 5.0
  payload_height: 0.05
  friction: {enabled: false}
length_sensor: {noise_std: 0.0, resolution: 0.0}
rate_gyro: {noise_std: 0.0}
controller:
  kind: RNTC
  task_space:
    Ki: [2.0e+5, 2.0e+5, 1.25e+6, 1.0e+4, 1.0e+4, 7.0e+3]
logging: {metrics_start: 0.15}
