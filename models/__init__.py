"""The bundled MJCF models, shipped inside the package as ``jaxcollab.models``.

This folder is the one place that names them: :func:`path` turns a model name into the
file an installed package (wheel, editable or plain) reads. See ``README.md`` here for
what each model is.
"""

from importlib import resources
from pathlib import Path

#: Whole mobile manipulators, loadable with :func:`jaxcollab.load_robot` by name.
ROBOTS = ("mobile_lwr4", "ur_offset6")
#: Bare arms and a tool to mount on the base (:func:`jaxcollab.tools.mounting.mount`).
ARMS = ("arms/offset6", "arms/panda7", "arms/gripper")
#: The robot of the paper's experiments (KUKA LWR4 on an omnidirectional base).
DEFAULT = "mobile_lwr4"


def root() -> Path:
    """The folder holding the bundled ``.xml`` files."""
    return Path(str(resources.files(__name__)))


def path(name: str = DEFAULT) -> Path:
    """The file of a bundled model, by name (``"mobile_lwr4"``, ``"arms/panda7"``).

    Raises:
        FileNotFoundError: for a name that is not bundled, listing those that are.
    """
    if name not in ROBOTS + ARMS:
        raise FileNotFoundError(
            f"no bundled model named {name!r}; bundled: {', '.join(ROBOTS + ARMS)}"
        )
    return root() / f"{name}.xml"


def resolve(model) -> Path:
    """A bundled model's name, or a path to an MJCF file as it is (for the CLI)."""
    text = str(model)
    if text in ROBOTS + ARMS:
        return path(text)
    return Path(model)
