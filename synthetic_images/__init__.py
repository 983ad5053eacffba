"""elastocal.synthetic_images: the simulated world with its ground truth, written apart from
the code it validates (its own lens, sensor, renderer and true arm).

Modules:

- ``board_render``: Independent renderer of calibration boards (ChArUco, chessboard) for
  intrinsics tests;
- ``calibration_set``: The camera-calibration images of a synthetic dataset
  (``calibration/``);
- ``dataset``: Write a synthetic dataset folder exactly as docs/DATASET.md describes;
- ``hidden_spec``: Hidden effects by name: the ``name:key=value:key=value`` specs of
  ``--hidden`` and of a scenario's ``hidden`` list, parsed into the registered
  :class:`~synthetic_images.truth.HiddenEffect` classes (the model lab's planted effects
  register themselves on import of ``planted``);
- ``imperfections``: What a real laboratory gets wrong and its user is not told: the
  imperfections of the ``lab`` world (:func:`synthetic_images.world.default_world`);
- ``lens``: The synthetic world's own lens: projection, distortion and its inversion,
  written apart from vision (the code the world validates);
- ``optics``: Optics of the synthetic world beyond the lens geometry: defocus that varies
  with depth and motion blur during the exposure (used by render.py);
- ``planted``: Planted effects: physics the simulator can hide in a data set to test the
  model lab;
- ``render``: Physically honest, fast rendering of printed fiducial markers seen by the
  world's camera;
- ``sensor``: The world's camera sensor: irradiance to digital numbers, shared by both
  renderers;
- ``tracker``: Synthetic laser-tracker measurements of the set-up (docs/TRACKER.md
  describes the files);
- ``truth``: The "true" robot of the synthetic world: nominal MDH + true geometric errors
  + Chebyshev elasticity (scaled by the payload) + optional hidden effects;
- ``visibility``: Which markers the camera sees in which configuration: field of view,
  facing, depth, and occlusion by the arm's own links and by the other marker's plate;
- ``world``: The synthetic world of the paper's experiment: arm, camera, marker-1,
  marker-2, tracker.
"""
