# Robustness of the paper's claim: the four-axis command (Figs. 11-13) on plants
# drawn around the nominal one, while every controller keeps the nominal geometry, plate
# mass and inertia and the identified friction values of its feed-forward.
#
#   stewart-drake study diagrams/robustness.yaml --samples 200 --out results/studies/robustness
#
# Each range says why it is what it is. SI units (m, kg, N, s); "scale" multiplies the
# nominal value, "add" adds to it, "set" replaces it.
study:
  name: robustness
  base: four_axis                  # the paper's four-axis experiment, by library name
  controllers: [RNTC, NCFFC, PIDFFC, PID]
  samples: 200
  seed: 2026
scenario:
  duration: 3.0                    # s: 2 s of metrics after the 1 s fade-in, one full period
  logging: {metrics_start: 1.0}    #    of the slowest (0.5 Hz) component
  # the payload drawn below (up to 12 kg) is unknown to the controllers: the supervisor
  # is told that the plate may carry that much unmodelled (docs/supervisor.md)
  supervisor: {unknown_payload_mass: 12.0}
  uncertainty:
    resample_noise_seeds: true     # a new encoder and gyro noise sequence per sample
    parameters:
      # -- friction (Sec. 4.2: identified Coulomb 32-88 N, viscous 478-778 N s/m per
      # cylinder). The feed-forward keeps those identified values; the plant's true ones
      # differ by the identification error, taken as +/-25 % (Coulomb) and +/-20 % (viscous):
      # friction identified from constant-velocity runs drifts with temperature and
      # lubrication by that much.
      - {key: plant.friction.coulomb, kind: uniform, low: 0.75, high: 1.25, apply: scale}
      - {key: plant.friction.viscous, kind: uniform, low: 0.80, high: 1.20, apply: scale}
      # Stribeck breakaway F_s / F_c: not identified in the paper; 1.0 (none) to 1.5.
      - {key: plant.friction.breakaway_ratio, kind: uniform, low: 1.0, high: 1.5}
      # -- payload (unknown to every controller): 0-12 kg, the 12 kg of the project's
      # payload experiment being half the plate's 24 kg; its centre of mass 5-15 cm above
      # the plate and up to ~3 cm off centre, its inertia +/-30 % of a solid cylinder's.
      - {key: plant.payload_mass, kind: uniform, low: 0.0, high: 12.0}
      - {key: plant.payload_height, kind: uniform, low: 0.05, high: 0.15}
      - {key: plant.payload_com_offset, kind: normal, mean: 0.0, std: 0.01}
      - {key: plant.payload_inertia_scale, kind: uniform, low: 0.7, high: 1.3}
      # -- plate (Table 1: 24 kg, 0.43/0.43/0.61 kg m^2 from CAD): +/-5 % of the mass,
      # +/-0.04 kg m^2 (about 10 %) on each principal inertia.
      - {key: plant.model_errors.plate_mass_error, kind: uniform, low: -1.2, high: 1.2}
      - {key: plant.model_errors.plate_inertia_error, kind: uniform, low: -0.04, high: 0.04}
      # -- legs (not in the paper; the project's ETS32-class figures): housing and rod
      # masses +/-20 %, rotor + screw inertia +/-30 % (3.95 kg reflected, 2.8-5.1 kg).
      - {key: plant.model_errors.housing_mass, kind: uniform, low: 1.6, high: 2.4}
      - {key: plant.model_errors.rod_mass, kind: uniform, low: 0.64, high: 0.96}
      - {key: plant.model_errors.rotor_inertia, kind: uniform, low: 0.7e-5, high: 1.3e-5}
      # -- kinematic calibration: every joint centre (36 coordinates) off by a fraction of
      # a millimetre (0.2 mm standard deviation, at most 0.6 mm): a platform measured with
      # a CMM and machined to IT7-IT8 tolerances on a 0.5 m part.
      - {key: plant.calibration.base_point_errors, kind: normal, mean: 0.0, std: 2.0e-4}
      - {key: plant.calibration.top_point_errors, kind: normal, mean: 0.0, std: 2.0e-4}
      # -- encoders (AT6450 board, 2.5 um counts): each cylinder's zero (the home length it
      # is referenced to) known to 50 um; the ball-screw lead error of a class C5 screw,
      # 1e-4 (30 um over the 0.3 m of travel); one count of bias; noise 1-4 um.
      - {key: length_sensor.zero_offsets, kind: normal, mean: 0.0, std: 5.0e-5}
      - {key: length_sensor.scale_errors, kind: normal, mean: 0.0, std: 1.0e-4}
      - {key: length_sensor.biases, kind: normal, mean: 0.0, std: 2.5e-6}
      - {key: length_sensor.noise_std, kind: uniform, low: 1.0e-6, high: 4.0e-6}
      # -- drives (Sec. 4.2: 267 N/V current amplifiers): each amplifier's gain times its
      # motor's torque constant within +/-5 %; the current loop's force lag 0-0.3 ms (a
      # current loop of 0.5 kHz or more). The paper computes and writes the D/A within the
      # 3 ms sample: no latency (one sample of latency makes all four controllers saturate
      # in a limit cycle, see docs/robustness/README.md).
      - {key: actuators.gain_errors, kind: uniform, low: -0.05, high: 0.05}
      - {key: actuators.time_constant, kind: uniform, low: 0.0, high: 3.0e-4}
      - {key: actuators.latency_samples, kind: fixed, value: 0}
