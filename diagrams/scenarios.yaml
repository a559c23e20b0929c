# The paper's experiments (Sec. 4), one named scenario each, loaded with Drake's
# yaml_load_typed(..., child_name=NAME) (stewart_drake.experiments.scenarios.load_paper_scenario;
# `stewart-drake simulate NAME`). A scenario lists only what differs from the defaults (the
# paper's platform, sensors, estimator and gains: stewart_drake/experiments/scenarios.py); the command
# and the common settings are written once, as YAML anchors, and merged with `<<:`.
# Amplitudes in mm (x, y, z) and deg (roll, pitch, yaw); frequencies in Hz.

# Paper Figs. 11-13: roll 2 deg/1 Hz, pitch 5 deg/0.5 Hz, yaw 2.5 deg/1 Hz, heave 5 mm/0.5 Hz.
four_axis: &four_axis
  name: four_axis
  description: "Multi-axis tracking (Figs. 11-13): the paper's four-axis sinusoidal command."
  duration: 5.0
  command: &four_axis_command
    fade_in: 1.0
    sinusoids:
      - {axis: roll, amplitude: 2.0, frequency: 1.0}
      - {axis: pitch, amplitude: 5.0, frequency: 0.5}
      - {axis: yaw, amplitude: 2.5, frequency: 1.0}
      - {axis: z, amplitude: 5.0, frequency: 0.5}
  controller: {kind: RNTC}
  logging: {metrics_start: 1.0}

# Paper Figs. 8-10: roll 5 deg at 0.5 Hz; the other five axes are held at home.
single_axis_roll: &single_axis_roll
  <<: *four_axis
  name: single_axis_roll
  description: "Single-axis tracking (Figs. 8-10): roll 5 deg / 0.5 Hz."
  command: &roll_command
    fade_in: 1.0
    sinusoids:
      - {axis: roll, amplitude: 5.0, frequency: 0.5}

# Paper Fig. 5: inverse kinematics of the estimated pose against the measured lengths,
# under the four-axis command (claim: below 0.1 % of the 435 mm home length).
estimator_check:
  <<: *four_axis
  name: estimator_check
  description: "Estimator check (Fig. 5): IK of the estimate vs the measured cylinder lengths."

# Paper Fig. 6: the estimated roll rate against the rate gyro under roll 5 deg / 0.5 Hz.
angular_rate_check:
  <<: *single_axis_roll
  name: angular_rate_check
  description: "Angular-rate check (Fig. 6): estimated body rates vs the rate gyro."

# Paper Fig. 7: joint-space PID with and without the friction feed-forward, roll 5 deg /
# 0.5 Hz. `stewart-drake simulate pid_vs_pidffc --controller PID` gives the other half.
pid_vs_pidffc:
  <<: *single_axis_roll
  name: pid_vs_pidffc
  description: "PID vs PIDFFC (Fig. 7): the joint-space PID with and without friction feed-forward."
  controller: {kind: PIDFFC}

# Beyond the paper: the four-axis command with a 12 kg payload (half the plate's mass, its
# centre of mass 0.1 m above the plate) that only the plant knows about. The controllers keep
# the paper's nominal model of the bare 24 kg plate: this is the model error RNTC's robust
# term is meant to absorb. The supervisor is told that the plate may carry up to 12 kg that
# the controllers do not model, and allows for its weight (docs/supervisor.md).
four_axis_payload: &four_axis_payload
  <<: *four_axis
  name: four_axis_payload
  description: "Beyond the paper: four-axis command with an unmodelled 12 kg payload."
  plant: {payload_mass: 12.0, payload_height: 0.1}
  supervisor: {unknown_payload_mass: 12.0}

# Beyond the paper: four_axis_payload under RNTC with an integral of the pose error added to
# Eq. 13 (controller.task_space.Ki, diagonal; zero in the paper). The integral time constants
# Kp / Ki are 0.15-0.35 s (corner frequencies well below the loop's bandwidth); it removes
# the heave offset that the payload's (and the legs') unmodelled weight leaves under a
# PD-type law.
four_axis_payload_integral:
  <<: *four_axis_payload
  name: four_axis_payload_integral
  description: "Beyond the paper: the payload run under RNTC with a task-space integral term."
  controller:
    kind: RNTC
    task_space:
      Ki: [2.0e+5, 2.0e+5, 1.25e+6, 1.0e+4, 1.0e+4, 7.0e+3]

# Beyond the paper: the four-axis command (Figs. 11-13) with the task-space laws' nominal
# model extended by the legs' and rotors' inertia and weight, computed from the plant
# (controller.nominal_model: plate_and_legs; the paper's model is the plate alone). The
# legs' 49 N of weight is what leaves the plate-only laws a heave offset of about
# weight / Kp_z = 0.2 mm.
four_axis_legs_model:
  <<: *four_axis
  name: four_axis_legs_model
  description: "Beyond the paper: four-axis command, nominal model with the legs and rotors."
  controller: {kind: RNTC, nominal_model: plate_and_legs}

# The built-in default scenario: the paper's four-axis command under RNTC, 5 s.
default:
  <<: *four_axis
  name: default
  description: "Default: four-axis command, RNTC, full plant with friction and sensor noise."
