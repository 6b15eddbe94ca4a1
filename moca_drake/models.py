"""Where the MOCA models live and how to parse them.

The models are a Drake package (``models/package.xml``, package name ``moca_models``) found through
``package://moca_models/...`` URIs. Scenes are Drake model directives under ``models/scenes``.
"""

import os
from pathlib import Path

from pydrake.multibody.parsing import Parser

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
    candidate = Path(override) if override else Path(__file__).resolve().parent.parent / "models"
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
