"""The wheel's copy of this folder: a setuptools ``build_py`` that copies the MJCF
files and README.md into the built package as ``jaxcollab/_models/``, where
``jaxcollab/models.py`` finds them once installed. Named in ``pyproject.toml``
(``[tool.setuptools.cmdclass]``); used by ``pip wheel`` / ``pip install``, never at
run time."""

import shutil
from pathlib import Path

from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent


class BuildPy(build_py):
    def run(self):
        super().run()
        if self.editable_mode:  # an editable install reads models/ in place
            return
        target = Path(self.build_lib) / "jaxcollab" / "_models"
        shutil.copytree(
            HERE,
            target,
            ignore=shutil.ignore_patterns("*.py", "__pycache__"),
            dirs_exist_ok=True,
        )
        if not (target / "mobile_lwr4.xml").is_file():
            raise RuntimeError(f"the models were not copied to {target}")
