"""The analysis layer: studies of the model beside the runs: the MuJoCo peer of the plant,
the 3 ms leg-length PD rig, the linearised hold oscillation, the gain design aid of the
robust term, the reference fault cases, the workspace maps and the preview of a command."""
