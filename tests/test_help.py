"""Every command's ``--help`` reads as a command line's help, not as Python (no processes).

Recent typer labels options with Python type names (``<bool>``, ``<list[str]>``, ``{topology}``);
:mod:`swarmrt.helpstyle` replaces them. Help is for users, so it does not cite the tracker
("issue 7") either, and units in brackets ("[s]") survive.
"""

from __future__ import annotations

import re

import pytest
import typer.main
from typer.testing import CliRunner

from swarmrt.cli import app

COMMANDS = sorted(typer.main.get_command(app).commands)  # type: ignore[attr-defined]
PYTHON_TYPES = re.compile(
    r"<(bool|str|int|float|path|list\[[^\]]*\])>|\{(?!id\})[a-z_]+\}|list\[str\]|\bNoneType\b")
# ({id} is no type name: the robot-id placeholder of --ros2-pose-topic, /{id}/odom)


def _help(*args: str) -> str:
    res = CliRunner().invoke(app, [*args, "--help"], env={"COLUMNS": "120"})
    assert res.exit_code == 0, res.output
    return res.output


@pytest.mark.parametrize("command", ["", *COMMANDS])
def test_help_has_no_python_type_names_and_no_tracker_words(command: str) -> None:
    text = _help(*([command] if command else []))
    assert text.strip(), command
    found = PYTHON_TYPES.findall(text)
    assert not found, f"swarmrt {command} --help shows Python type names {found}:\n{text}"
    assert not re.search(r"\bissues?\b", text, re.I), f"swarmrt {command} --help: {text}"


def test_help_is_in_the_usual_style() -> None:
    text = _help("up")
    assert "Usage: swarmrt up [OPTIONS] TOPOLOGY" in text
    assert re.search(r"--duration FLOAT\s+Override sim.duration \[s\]", text), text
    assert re.search(r"--report\s+Write figures", text), text  # a flag: no type after it
    assert "--set TEXT" in text
    assert "pip install 'swarmrt[bench]'" in " ".join(_help("bench").split())


def test_every_command_is_covered() -> None:
    # the role commands pass --help to their own parser; the list must include them
    assert {"sim", "up", "monitor", "agent", "plant", "supervisor", "router", "bench"} <= set(
        COMMANDS)
