"""The CLI surface: every option names its value, closed sets are Enums that match the library's own lists, every
command that writes a file takes -o/--output (old names still work), and the command grammar of cli.grammar."""

from __future__ import annotations

import re
import typing
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from cli import options
from cli.grammar import camera_arg, parse_camera, parse_robot, robot_arg, stage_overrides
from cli.main import app
from follow.errors import ConfigError
from follow.evaluate import ASSOCIATIONS
from follow.formats.color_images import COLOR_FORMATS
from follow.formats.topics import DEPTH_FORMATS
from follow.importers.images import IMAGE_DEPTH_ENCODINGS
from follow.profile import CameraConfig, NearestConfig, PerceptionConfig
from follow.sessions.inspect import PCD_FORMATS
from follow.sweep.spec import OBJECTIVES

# commands that write files → the option names that must (still) reach the output parameter
WRITERS = {"record": {"--output", "-o"}, "replay": {"--output", "-o"}, "evaluate": {"--output", "-o", "--plot"},
           "demo": {"--output", "-o", "--out"}, "filter": {"--output", "-o"}, "view": {"--output", "-o"},
           "follow": {"--output", "-o", "--record"}, "import": {"--output", "-o"}, "sweep": {"--output", "-o"},
           "tune": {"--output", "-o"}}
TYPER_TYPE_NAMES = re.compile(r"<(bool|str|int|float|path|list\[[^\]]*\]|[a-z_]+ range)>|\bTEXT\b|\bINTEGER\b|\bFLOAT\b")


def _commands() -> dict[str, Any]:
    root = typer.main.get_command(app)
    out: dict[str, Any] = {"": root}
    for name, cmd in root.commands.items():  # type: ignore[attr-defined]
        out[name] = cmd
        for sub, subcmd in getattr(cmd, "commands", {}).items():
            out[f"{name} {sub}"] = subcmd
    return out


COMMANDS = _commands()


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_option_has_an_explicit_metavar(name: str) -> None:
    cmd = COMMANDS[name]
    ctx = typer.Context(cmd)
    for param in cmd.get_params(ctx):
        assert param.metavar is not None, f"{name} {param.opts}: no metavar"


@pytest.mark.parametrize("name", list(COMMANDS))
def test_help_shows_no_typer_type_names(name: str) -> None:
    result = CliRunner().invoke(app, [*name.split(), "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    found = TYPER_TYPE_NAMES.findall(result.output)
    assert not found, f"`follow {name} --help` shows {found}"


@pytest.mark.parametrize("name", list(WRITERS))
def test_commands_that_write_take_dash_o(name: str) -> None:
    cmd = COMMANDS[name]
    outputs = [p for p in cmd.params if "--output" in p.opts]
    assert len(outputs) == 1, f"{name} has no --output"
    assert WRITERS[name] <= set(outputs[0].opts), (name, outputs[0].opts)


def _literal(cls: type, field: str) -> tuple[str, ...]:
    return typing.get_args(typing.get_type_hints(cls)[field])


@pytest.mark.parametrize(("enum", "values"), [
    (options.Association, ASSOCIATIONS),
    (options.Backend, _literal(PerceptionConfig, "backend")),
    (options.NearestMethod, _literal(NearestConfig, "method")),
    (options.DepthFormat, DEPTH_FORMATS),
    (options.DepthFormat, _literal(CameraConfig, "depth_format")),
    (options.ColorFormat, COLOR_FORMATS),
    (options.DepthEncoding, IMAGE_DEPTH_ENCODINGS),
    (options.PcdFormat, PCD_FORMATS),
    (options.Scenario, _literal(CameraConfig, "scenario")),
    (options.Objective, tuple(OBJECTIVES)),
])
def test_enums_match_the_library(enum: type, values: tuple[str, ...]) -> None:
    assert tuple(e.value for e in enum) == tuple(values)


@pytest.mark.parametrize("args", [
    ["evaluate", "a.csv", "b.csv", "--associate", "closest"],
    ["filter", "x.pcd", "--backend", "gpu"],
    ["view", "x.pcd", "-o", "x.png", "--nearest", "mean"],
    ["record", "-o", "x.mcap", "--depth-format", "zip"],
    ["import", "x.bag", "-o", "x.mcap", "--depth-encoding", "tum"],
    ["replay", "x.mcap", "-o", "r.mcap", "--robot", "ur5"],
    ["follow", "--camera", "webcam"],
    ["sweep", "x.mcap", "-o", "d", "--objective", "speed"],
    ["demo", "--scenario", "circle"],
])
def test_bad_choices_are_usage_errors_naming_the_choices(args: list[str]) -> None:
    result = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert result.exit_code == 2, result.output
    assert "Invalid value" in result.output


def test_camera_and_robot_grammar(tmp_path: Path) -> None:
    assert parse_camera("kinect2") == ["camera.type=kinect2"]
    rec = tmp_path / "r.mcap"
    rec.write_bytes(b"")
    assert parse_camera(f"mcap:{rec}") == ["camera.type=mcap", f"camera.path={rec}"]
    with pytest.raises(ConfigError, match="does not exist"):
        parse_camera(f"bag:{tmp_path / 'missing.bag'}")
    assert parse_robot("rtde://192.168.1.10") == ["robot.type=rtde", "robot.host=192.168.1.10"]
    with pytest.raises(ConfigError):
        parse_robot("192.168.1.10")
    assert camera_arg("synthetic") == "synthetic" and robot_arg("sim") == "sim"
    with pytest.raises(typer.BadParameter, match="use sim or rtde://HOST"):
        robot_arg("ur5")


def test_stage_grammar() -> None:
    assert stage_overrides(voxel="0.01", sor="25,1.0", crop="off", backend="fast") == [
        "perception.voxel.enabled=true", "perception.voxel.leaf_m=0.01", "perception.sor.enabled=true",
        "perception.sor.k=25", "perception.sor.std_mul=1.0", "perception.crop.enabled=false", "perception.backend=fast"]
    assert stage_overrides(ror="0.02, 14") == ["perception.ror.enabled=true", "perception.ror.radius_m=0.02",
                                               "perception.ror.min_neighbors=14"]
    for kwargs, match in (({"sor": "25"}, "--sor"), ({"sor": "2.5,1"}, "whole number"), ({"crop": "a,b"}, "--crop")):
        with pytest.raises(ConfigError, match=match):
            stage_overrides(**kwargs)
