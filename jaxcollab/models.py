"""The bundled MJCF models: their names, and the one place that finds their files.

The files live in the repository's top-level ``models/`` folder (its ``README.md``
says what each model is). Two ways to run, one lookup (:func:`root`):

- an installed wheel: the build copies ``models/`` into the package as
  ``jaxcollab/_models/`` (``models/_build.py``, a setuptools ``build_py`` step named
  in ``pyproject.toml``), read from there;
- a checkout (``PYTHONPATH=.``, or an editable install): no copy exists, and the
  files are read in place from ``models/`` beside the package.
"""

from pathlib import Path

#: Whole mobile manipulators, loadable with :func:`jaxcollab.load_robot` by name.
ROBOTS = ("mobile_lwr4", "ur_offset6")
#: Bare arms and a tool to mount on the base (:func:`jaxcollab.tools.mounting.mount`).
ARMS = ("arms/offset6", "arms/panda7", "arms/gripper")
#: The robot of the paper's experiments (KUKA LWR4 on an omnidirectional base).
DEFAULT = "mobile_lwr4"

_PACKAGE = Path(__file__).resolve().parent
#: Where the files are looked for, in order: the wheel's copy, then the checkout's.
PLACES = (_PACKAGE / "_models", _PACKAGE.parent / "models")


def root() -> Path:
    """The folder holding the bundled ``.xml`` files.

    Raises:
        FileNotFoundError: neither place holds them (a wheel built without its copy).
    """
    for place in PLACES:
        if (place / f"{DEFAULT}.xml").is_file():
            return place
    raise FileNotFoundError(
        f"the bundled models are missing: no {DEFAULT}.xml in {' or '.join(map(str, PLACES))}"
    )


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
