"""The rigid-geometry levels of ``build_model(geometry=...)`` and ``calibrate --geometry``
(a module of its own so that the command line can list them without loading the model)."""

#: registration: the measuring frame and tool points only; offsets: plus the joint zero
#: offsets; full: every identifiable placement error of every joint
GEOMETRY_LEVELS = ("registration", "offsets", "full")
