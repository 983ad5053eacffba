"""Simulated worlds that the tests and the benchmarks share (one importable place).

Each world is written apart from the code it checks (its own kinematics or its own noise),
and returns tables in the project's formats with the truth beside them.

- ``eye_in_hand_world``: a camera on a flange (or a board on it) with truth, noise in the
  camera frame as a board pose is measured, corrupted pairs (issue 19);
- ``floor_world``: pose tables with a known noise floor (an elastic arm and its true sigmas);
- ``linearity_world``: one marker rendered through linear, read-noise-limited and gamma
  sensors (vision's linear-response gate);
- ``marker_views``: views of one ArUco marker (the vision envelope tests);
- ``outlier_world``: the floor world plus gross errors of known rows (flipped, offset, swapped);
- ``physics_world``: arms with point-mass gravity, load-dependent friction and thermal growth,
  written apart from the library's effects;
- ``gravity_world``: point masses at every MDH frame origin and the TALOS chain with URDF
  inertials, gravity torques of its own (issue 18);
- ``pivot_world``: camera poses of a board whose errors turn about a pivot (the UR10
  finding), with the UR10's own kinematics;
- ``reach_corners_world``: a ChArUco pose plan whose inner corners come within 50-130 px
  of the four image corners;
- ``tracker_world``: a laser-tracker set-up (joint-axis circles, two-marker hand-eye);
- ``physics_cases``: planted physics cases run through the lab;
- ``tiago``: the real TIAGo sessions and FIGAROH's score;
- ``ur10``: the real UR10 eye-in-hand session and its cross-validation;
- ``urdf_world``: the TIAGo URDF's own FK, a perturbed true arm, point rows.
"""
