"""The model lab: compare the model with the measurements, name the missing effect, add it.

Modules:

- ``loop``: the lab loop (identify, diagnose, add the best supported effect, re-identify;
  :func:`run_lab`);
- ``select``: model selection on a second session;
- ``cv``: selection on small sets by repeated grouped cross-validation with the
  one-standard-error rule (geometry level and effects);
- ``pose_noise_check``: the lab's check for a measuring-side error (pose errors that turn
  about a pivot), on the richest model it tried;
- ``replay``: the model of a lab.json or a diagnosis.json, to replay in ``calibrate``
  (``--effects-from``);
- ``diagnose/``: the diagnosis (residual views, candidate ranking, noise floor, verdict).

Names are imported on first use (see :mod:`calib.utils.lazy`).
"""

from calib.utils.lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "LabResult": ".loop",
    "LabStep": ".loop",
    "run_lab": ".loop",
    "select_on_validation": ".select",
    "ValidationSelection": ".select",
})
