# What kinematic calibration buys: the four-axis command (Figs. 11-13) on plants that
# differ from the nominal one only in their joint centres and encoders, each sample run
# before and after it is calibrated in the twin (stewart-drake calibrate, docs/calibration.md).
#
#   stewart-drake study diagrams/calibration.yaml --samples 32 --out results/studies/calibration
#
# The ranges are the robustness study's (diagrams/robustness.yaml, where each is argued);
# every other parameter is nominal. SI units.
study:
  name: calibration
  base: four_axis                  # the paper's four-axis experiment, by library name
  controllers: [RNTC, NCFFC, PIDFFC]
  samples: 32
  seed: 2026
scenario:
  duration: 3.0                    # s: 2 s of metrics after the 1 s fade-in
  logging: {metrics_start: 1.0}
  uncertainty:
    resample_noise_seeds: true     # a new encoder and gyro noise sequence per sample
    parameters:
      # every joint centre (36 coordinates): 0.2 mm standard deviation, at most 0.6 mm
      - {key: plant.calibration.base_point_errors, kind: normal, mean: 0.0, std: 2.0e-4}
      - {key: plant.calibration.top_point_errors, kind: normal, mean: 0.0, std: 2.0e-4}
      # encoders: zero known to 50 um, a C5 ball screw's lead error 1e-4, one count of bias
      - {key: length_sensor.zero_offsets, kind: normal, mean: 0.0, std: 5.0e-5}
      - {key: length_sensor.scale_errors, kind: normal, mean: 0.0, std: 1.0e-4}
      - {key: length_sensor.biases, kind: normal, mean: 0.0, std: 2.5e-6}
calibration:
  poses: 30                        # D-optimal among workspace candidates
  scale_errors: true               # the plants' lead errors: identified too (without, the
                                   # residuals' chi-square rejects the reading model)
