"""The robustness study's perturbations: a documented, versioned set of task-config overrides.

Each perturbation is a named change of the world a trained policy did not see (no retraining):
task-config overrides applied to the **evaluation** env only (``benchmark eval``'s machinery;
the policy, and a checkpoint's ProMP refitted from its training task's demonstrations, stay as
trained). Two users' tables compare when they name the same ``PERTURBATION_SET_VERSION``; any
change of a name or a value below bumps it. The values are written out (not computed from the
defaults) so that a change of a task default cannot move them silently; a test checks each
against the multiple of today's default it is documented as.

Block insertion (defaults: stiffness 300 N/m and 20 N·m/rad, unmodelled block 0.5 kg, joint
friction b = 0.1 / 0.05 N·m·s/rad and f_c = 0.5 / 0.2 N·m, clearance 2 mm, exact observations):

==================  =============================================================================
name                what changes
==================  =============================================================================
stiffness-x0.5      the impedance controller's stiffness halved: k_p 150 N/m, k_o 10 N·m/rad
                    (damping follows: critical, from the model's inertia)
stiffness-x2        doubled: k_p 600 N/m, k_o 40 N·m/rad
payload+0.5kg       0.5 kg more on the held block (peg_mass 1.0 kg) the controller's model does
                    not know (peg_modelled_mass stays 0)
joint-friction-x0.5 the plant's joint friction (viscous and Coulomb, every joint) halved
joint-friction-x2   doubled
clearance-0.5mm     the hole 0.5 mm wider than the block (total), instead of 2 mm
clearance-1mm       1 mm
clearance-3mm       3 mm (looser)
obs-noise-1mm       white Gaussian noise, std 1 mm per axis, on the observed block position
obs-noise-3mm       3 mm
==================  =============================================================================

Hand tasks (each task's own object-mass field: write-on-paper's marker ``pen_mass`` 20 g,
trigger-lever's ``bar_mass`` 0.1 kg, test-tube-rack's ``tube_mass`` 20 g; ``friction`` 1.0 on
the hand and the object; the Allegro's finger drives kp 3 N·m/rad, kd 0.1 N·m·s/rad):

==================  =============================================================================
mass-x0.5           the manipulated object's mass halved
mass-x2             doubled
friction-x0.5       the hand's and the object's friction coefficient 0.5
friction-x2         2.0
finger-drive-x0.5   the finger joints' drive stiffness and damping halved (``finger_drive_scale``;
                    the wrist's drives and every torque limit unchanged)
finger-drive-x2     doubled
obs-noise-1mm       white Gaussian noise, std 1 mm per axis, on the object's observed position
obs-noise-3mm       3 mm
==================  =============================================================================

``nominal`` (no override) is scored beside them: the drop of a perturbation is paired with it,
seed by seed, on the same policy and the same episodes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

PERTURBATION_SET_VERSION = 1
"""Version of the set below; bump on any change of a name or a value."""

NOMINAL = "nominal"
"""The unperturbed task (no override), scored beside every perturbation."""


@dataclass(frozen=True)
class Perturbation:
    """One named change of the evaluation task."""

    name: str
    about: str
    """What changes, in words (the table's legend)."""
    task: dict = field(default_factory=dict)
    """Task-config overrides (``--set task.FIELD=VALUE`` as a table; nested for nested
    configs, e.g. ``{"gains": {"translational_stiffness": 150.0}}``)."""


def _friction(scale: float) -> dict:
    return {"joint_friction": {"viscous": [round(scale * b, 6) for b in (0.1,) * 4 + (0.05,) * 3],
                               "coulomb": [round(scale * f, 6) for f in (0.5,) * 4 + (0.2,) * 3]}}


_NOMINAL = Perturbation(NOMINAL, "the task as trained (no override)")

BLOCK_INSERTION = (
    _NOMINAL,
    Perturbation("stiffness-x0.5", "controller stiffness ×0.5 (150 N/m, 10 N·m/rad)",
                 {"gains": {"translational_stiffness": 150.0, "rotational_stiffness": 10.0}}),
    Perturbation("stiffness-x2", "controller stiffness ×2 (600 N/m, 40 N·m/rad)",
                 {"gains": {"translational_stiffness": 600.0, "rotational_stiffness": 40.0}}),
    Perturbation("payload+0.5kg", "0.5 kg unmodelled payload (block 1.0 kg, model 0 kg)",
                 {"peg_mass": 1.0, "peg_modelled_mass": 0.0}),
    Perturbation("joint-friction-x0.5", "plant joint friction ×0.5", _friction(0.5)),
    Perturbation("joint-friction-x2", "plant joint friction ×2", _friction(2.0)),
    Perturbation("clearance-0.5mm", "hole clearance 0.5 mm (2 mm nominal)", {"clearance": 0.0005}),
    Perturbation("clearance-1mm", "hole clearance 1 mm", {"clearance": 0.001}),
    Perturbation("clearance-3mm", "hole clearance 3 mm", {"clearance": 0.003}),
    Perturbation("obs-noise-1mm", "block position observed with 1 mm white noise",
                 {"object_position_noise": 0.001}),
    Perturbation("obs-noise-3mm", "block position observed with 3 mm white noise",
                 {"object_position_noise": 0.003}),
)

_OBJECT_MASS = {"write-on-paper-v1": ("pen_mass", 0.02), "trigger-lever-v1": ("bar_mass", 0.1),
                "test-tube-rack-v1": ("tube_mass", 0.02)}
"""Each hand task's object-mass field and its default (kg)."""


def _hand(task: str) -> tuple[Perturbation, ...]:
    name, mass = _OBJECT_MASS[task]
    return (
        _NOMINAL,
        Perturbation("mass-x0.5", f"object mass ×0.5 ({name} {mass / 2:g} kg)",
                     {name: round(mass / 2, 9)}),
        Perturbation("mass-x2", f"object mass ×2 ({name} {2 * mass:g} kg)",
                     {name: round(2 * mass, 9)}),
        Perturbation("friction-x0.5", "hand and object friction ×0.5 (0.5)", {"friction": 0.5}),
        Perturbation("friction-x2", "hand and object friction ×2 (2.0)", {"friction": 2.0}),
        Perturbation("finger-drive-x0.5", "finger drive stiffness and damping ×0.5",
                     {"finger_drive_scale": 0.5}),
        Perturbation("finger-drive-x2", "finger drive stiffness and damping ×2",
                     {"finger_drive_scale": 2.0}),
        Perturbation("obs-noise-1mm", "object position observed with 1 mm white noise",
                     {"object_position_noise": 0.001}),
        Perturbation("obs-noise-3mm", "object position observed with 3 mm white noise",
                     {"object_position_noise": 0.003}),
    )


PERTURBATIONS: dict[str, tuple[Perturbation, ...]] = {
    "block-insertion-v1": BLOCK_INSERTION,
    **{task: _hand(task) for task in _OBJECT_MASS},
}
"""The set, per task id: ``nominal`` first, then the perturbations in the table's order."""


def perturbations_of(task: str) -> tuple[Perturbation, ...]:
    """The perturbations of ``task`` (a versioned id), ``nominal`` first; ``KeyError`` naming
    the tasks that have a set."""
    try:
        return PERTURBATIONS[task]
    except KeyError:
        raise KeyError(f"no perturbation set for task {task!r}; the set "
                       f"(version {PERTURBATION_SET_VERSION}) covers "
                       f"{', '.join(PERTURBATIONS)}") from None
