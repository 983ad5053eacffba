"""``calibrate --effects-from FILE``: the model a lab or a diagnosis found, replayed.

    >>> from calib.lab.replay import read_effects_from
    >>> effects, geometry, chebyshev = read_effects_from("lab/lab.json")   # doctest: +SKIP

The console shows effects by short name (``gravity``, ``harmonic:joints=3``); the machine
specs (start values, knots, fitted values) are in the JSON files, and this reads them back:

- ``lab.json`` (``elastocal lab``): its ``replay`` entry, the final model's effect specs,
  geometry level and Chebyshev term;
- ``diagnosis.json`` or the ``diagnose --json`` file: the first suggestion's ``effects``
  (the diagnosed model with that suggestion added; geometry and Chebyshev term not stated).
"""

from __future__ import annotations

from calib.utils.errors import InputError
from calib.utils.fileio import read_json


def read_effects_from(path) -> tuple[str | None, str | None, bool | None]:
    """(effects as a comma-joined spec string or None, geometry level or None, Chebyshev
    term or None) from a lab.json or a diagnosis JSON file; None: not stated there."""
    d = read_json(path, "--effects-from file")
    if not isinstance(d, dict):
        raise InputError("expected a lab.json or diagnosis.json object", path=path)
    if "replay" in d:
        r = d["replay"]
        effects = r.get("effects") if isinstance(r, dict) else None
        if not isinstance(effects, list) or not all(isinstance(e, str) for e in effects):
            raise InputError("'replay.effects' must be a list of effect specs", path=path)
        geometry = r.get("geometry")
        chebyshev = r.get("chebyshev")
        return (",".join(effects) or None, geometry if isinstance(geometry, str) else None,
                chebyshev if isinstance(chebyshev, bool) else None)
    if "suggestions" in d:
        sug = d["suggestions"]
        if not isinstance(sug, list) or not sug:
            raise InputError("the diagnosis has no suggestion to replay", path=path)
        effects = sug[0].get("effects") if isinstance(sug[0], dict) else None
        if not isinstance(effects, str):
            raise InputError("the first suggestion has no 'effects' spec", path=path)
        return effects or None, None, None
    raise InputError("neither a lab.json ('replay') nor a diagnosis file ('suggestions')", path=path)
