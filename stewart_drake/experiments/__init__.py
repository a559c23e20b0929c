"""The experiments layer: scenarios and runs.

The scenario schema and library (``yaml_load_typed``), ``--set`` overrides and the
uncertainty of studies; the loop's assembly (the one place that joins the hardware and the
digital layers); a run with results that are never lost, its figures of merit and bounds;
Meshcat; the Dask runner that every many-run job uses; and kinematic calibration in the
twin (``stewart-drake calibrate``, docs/calibration.md).
"""
