"""docs/evaluate_your_estimator.md: its commands run as written, on fewer objects and episodes."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import masslift.benchmarks.protocol as protocol
from masslift.cli import main

DOCS = Path(__file__).parents[2] / "docs"
# The tutorial's sizes, reduced so that CI runs every command in seconds.
REDUCED = {"--count": "6", "--episodes": "3", "--tune-episodes": "1"}


def tutorial_commands() -> list[list[str]]:
    text = (DOCS / "evaluate_your_estimator.md").read_text()
    blocks = re.findall(r"```(?:bash|console)\n(.*?)```", text, flags=re.S)
    commands = []
    for block in blocks:
        for line in block.splitlines():
            if line.startswith(("masslift ", "python docs/")):
                argv = shlex.split(line)
                for i, word in enumerate(argv[:-1]):
                    if word in REDUCED:
                        argv[i + 1] = REDUCED[word]
                commands.append(argv)
    return commands


def _tiny_latest(tmp_path, monkeypatch) -> None:
    """The latest protocol shrunk to a 4-object library and 2 episodes, pinned to this
    machine, so that the tutorial's protocol command runs in seconds."""
    import dataclasses
    from types import MappingProxyType

    lib = protocol.LibraryDef("default", "default", 4, 0, sha256="")
    protocol._build_library(lib, tmp_path / "ref", workers=1)
    lib = dataclasses.replace(lib, sha256=protocol.library_sha256(tmp_path / "ref"))
    tiny = dataclasses.replace(
        protocol.PROTOCOLS[protocol.LATEST], libraries=(lib,), episodes=2, tune_episodes=1,
        pins=MappingProxyType(protocol.current_versions()),
    )  # fmt: skip
    monkeypatch.setattr(protocol, "PROTOCOLS", MappingProxyType({protocol.LATEST: tiny}))


def test_the_tutorial_runs_from_install_to_a_score(tmp_path, monkeypatch):
    commands = tutorial_commands()
    assert [c[:3] for c in commands if c[0] == "masslift"] == [
        ["masslift", "assets", "build"],
        ["masslift", "bench", "grasp"],
        ["masslift", "bench", "export-views"],
        ["masslift", "bench", "grasp"],
        ["masslift", "bench", "grasp"],  # --protocol LATEST
    ]
    assert commands[-1][commands[-1].index("--protocol") + 1] == protocol.LATEST
    _tiny_latest(tmp_path, monkeypatch)
    shutil.copytree(DOCS, tmp_path / "docs")
    monkeypatch.chdir(tmp_path)
    for argv in commands:
        if argv[0] == "masslift":
            quiet = [] if argv[1:3] == ["bench", "export-views"] else ["--no-progress"]
            assert main([*argv[1:], *quiet]) == 0, argv
        else:
            subprocess.run([sys.executable, *argv[1:]], check=True, timeout=120)
    assert (tmp_path / "tut" / "grasp" / "grasp.md").is_file()
    scored = (tmp_path / "tut" / "grasp_csv" / "grasp.md").read_text()
    assert "csv predictions.csv" in scored
    assert (
        "python docs/examples/box_density.py:make" in (tmp_path / "tut/grasp/grasp.md").read_text()
    )
    report = (tmp_path / "tut" / protocol.LATEST / "protocol.md").read_text()
    assert "headline success" in report and "python:docs/examples/box_density.py:make" in report
