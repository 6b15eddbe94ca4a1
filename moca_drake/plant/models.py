"""Where the MOCA models live, how to parse them, and the names they give MOCA's parts.

The models are a Drake package (``models/package.xml``, package name ``moca_models``) found through
``package://moca_models/...`` URIs. Scenes are Drake model directives under ``models/scenes``.
"""

import os
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import LoadModelDirectives, ModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import MultibodyPlant

PACKAGE_NAME = "moca_models"

#: The task scenes, each a model-directives file ``models/scenes/<name>.dmd.yaml``.
SCENES = (
    "empty",
    "navigation",
    "door_opening",
    "wall_drilling",
    "valve_turning",
    "full_mission",
)


def models_dir() -> Path:
    """Returns the folder that holds ``package.xml`` of the ``moca_models`` package.

    That is ``$MOCA_MODELS_DIR`` if set, else ``models/`` beside the Python package in the source
    checkout (the project is installed with ``pip install -e``).
    """
    override = os.environ.get("MOCA_MODELS_DIR")
    candidate = Path(override) if override else Path(__file__).resolve().parents[2] / "models"
    if not (candidate / "package.xml").is_file():
        raise FileNotFoundError(
            f"The moca_models package was not found: {candidate / 'package.xml'} does not exist "
            "(install the project from its source checkout with pip install -e, or set MOCA_MODELS_DIR)."
        )
    return candidate


def ConfigureParser(parser: Parser) -> Parser:
    """Registers the ``moca_models`` package with ``parser``'s package map and returns it."""
    package_map = parser.package_map()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.Add(PACKAGE_NAME, str(models_dir()))
    return parser


def scene_directives_path(scene: str) -> Path:
    """Returns the model-directives file of a named scene.

    Raises:
        ValueError: if ``scene`` is not one of :data:`SCENES`.
        FileNotFoundError: if the scene's file is missing (a broken checkout).
    """
    if scene not in SCENES:
        raise ValueError(f"Unknown scene {scene!r}; the scenes are: {', '.join(SCENES)}.")
    path = models_dir() / "scenes" / f"{scene}.dmd.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"The directives file of scene {scene!r} is missing: {path}")
    return path


def robot_directives_path() -> Path:
    """Returns the model-directives file of MOCA itself (base, arm, hand)."""
    path = models_dir() / "moca.dmd.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"The MOCA robot directives file is missing: {path}")
    return path


#: The names the model files give MOCA's model instances, joints and frames.
ROBOT_INSTANCES = ("summit_xl", "panda", "softhand")
BASE_JOINTS = ("base_x", "base_y", "base_yaw")
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
SYNERGY_JOINT = "softhand_synergy_joint"
#: The end-effector (TCP) frame: the SoftHand's grasp frame.
EE_FRAME = "softhand_grasp"
FLANGE_FRAME = "panda_link8"
#: q_ready = [0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4], Franka's start posture (the arm's default).
Q_READY = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])


def LoadDirectives(path) -> ModelDirectives:
    """The model directives of ``path``; a file Drake cannot load is an error naming it."""
    try:
        return LoadModelDirectives(str(path))
    except Exception as e:  # Drake raises RuntimeError with the YAML error.
        raise RuntimeError(f"Could not load model directives {path}: {e}") from e


def ProcessDirectives(directives: ModelDirectives, plant: MultibodyPlant, parser: Parser, source) -> None:
    """Adds the models of ``directives`` to ``plant``; a failure names ``source``."""
    try:
        ProcessModelDirectives(directives, plant, parser)
    except Exception as e:
        raise RuntimeError(f"Could not load the models of {source}: {e}") from e
