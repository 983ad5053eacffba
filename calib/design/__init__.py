"""What a lab does with the model before and after identification (the paper's steps 4-6).

Modules:

- ``detmax``: D-optimal selection of configurations (DETMAX) and the predicted accuracy
  of a design;
- ``multiload``: several payloads (step 5): identify once per tool mass, average;
- ``compensation``: target poses to joint commands that the real arm reaches (step 6).

Names are imported on first use (see :mod:`calib.utils.lazy`).
"""

from calib.utils.lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "predict_accuracy": ".detmax",
    "random_design": ".detmax",
    "calibrate_multiload": ".multiload",
    "compensate": ".compensation",
})
