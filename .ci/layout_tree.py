"""Write a tree of symbolic links with the installed package layout, for tools that find
modules on disk: ``python .ci/layout_tree.py [DEST]`` (default ``build/layout``).

pyproject's ``[tool.setuptools.package-dir]`` installs the repository's top-level folders
(``assets/``, ``envs/``, ...) as ``masslift.assets``, ``masslift.envs``, ...; the editable install
maps them with an import hook, which neither import-linter (grimp walks the package's folder)
nor mypy (no import hooks) follows. ``DEST/masslift/`` links each entry of ``masslift/`` and
each mapped package's folder, so both tools see ``masslift.envs`` where Python does. Links, not
copies: edits show at once; ``make lint`` writes the tree afresh before each check.
"""

from __future__ import annotations

import shutil
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def write_tree(dest: Path) -> Path:
    with open(ROOT / "pyproject.toml", "rb") as f:
        mapping: dict[str, str] = tomllib.load(f)["tool"]["setuptools"]["package-dir"]
    if dest.is_symlink() or dest.is_file():
        dest.unlink()
    elif dest.exists():
        shutil.rmtree(dest)
    # Parents before children: a mapped subpackage's link replaces nothing its parent linked.
    for package in sorted(mapping, key=lambda name: name.count(".")):
        source = ROOT / mapping[package]
        target = dest.joinpath(*package.split("."))
        if target.is_symlink():
            target.unlink()
        if package.count(".") == 0:
            target.mkdir(parents=True)
            for entry in sorted(source.iterdir()):
                if entry.name != "__pycache__":
                    (target / entry.name).symlink_to(entry)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.symlink_to(source, target_is_directory=True)
    return dest


if __name__ == "__main__":
    print(write_tree(Path(sys.argv[1] if len(sys.argv) > 1 else ROOT / "build" / "layout")))
