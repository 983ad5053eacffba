"""The rigid-geometry levels of ``build_model(geometry=...)`` and ``calibrate --geometry``
(a module of its own so that the command line can list them without loading the model)."""

#: registration: the measuring frame and tool points only; offsets: plus the joint zero
#: offsets; full: every identifiable placement error of every joint
GEOMETRY_LEVELS = ("registration", "offsets", "full")


def default_geometry(real_robot_set: bool, validation: bool = False,
                     chosen: bool = False) -> str | None:
    """The starting rigid-geometry level when the user names none.

    ``real_robot_set`` (:func:`calib.tables.robot_tables.is_real_robot_set`: a point table,
    or a URDF robot): ``"full"``, every identifiable placement error, since the paper's
    ``d_alpha, d_a, d_d`` per joint assumes MDH joints that a URDF chain need not have.
    Otherwise None, the paper's level. When the model lab chooses the level (on a
    ``validation`` session, or ``chosen`` by cross-validation) None as well.
    """
    return "full" if real_robot_set and not (validation or chosen) else None


def default_selection(real_robot_set: bool) -> str:
    """How the model lab chooses without a validation session: ``"cv"`` (repeated grouped
    cross-validation with the one-standard-error rule, for the small sets of real robots),
    else ``"diagnose"`` (add the diagnosis' best suggestion while it helps)."""
    return "cv" if real_robot_set else "diagnose"


def default_chebyshev(real_robot_set: bool) -> bool:
    """Whether the model lab starts with the paper's Chebyshev term: not on a real-robot set
    (a flexible fit that small real sets cannot support), yes on the paper's arms."""
    return not real_robot_set
