"""Every ``--out`` of every command: a name longer than the file system takes (or a path
longer than the system's limit) is one line naming --out, exit 2, nothing created; a
name with odd characters (spaces, tabs, $, non-ASCII) is just a name."""

from __future__ import annotations

import pytest
from paper import paper_data, write_scenario

from gpi_cosim.cli.app import build_parser, main


def commands_with_out() -> set[str]:
    """The (sub)commands whose parser has ``--out``, e.g. ``run``, ``fmus build``."""
    found = set()

    def walk(parser, prefix):
        for action in parser._actions:
            if "--out" in action.option_strings:
                found.add(prefix.strip())
            if hasattr(action, "choices") and isinstance(action.choices, dict):
                for name, sub in action.choices.items():
                    walk(sub, f"{prefix} {name}")
    walk(build_parser(), "")
    return found


def argv(command: str, scenario, out) -> list[str]:
    """The command line of ``command`` writing to ``out``."""
    if command == "fmus build":
        return ["fmus", "build", "--out", str(out)]
    flags = {"sweep": ["--serial"], "tune": ["--serial", "--max-evaluations", "1"],
             "export": ["--no-verify"]}.get(command, [])
    return [command, str(scenario), "--out", str(out), *flags]


COMMANDS = ["run", "sweep", "tune", "export", "analyze", "fmus build"]


def test_every_command_with_out_is_covered():
    assert commands_with_out() == set(COMMANDS)


def too_long(tmp_path):
    """Names past 255 bytes (ASCII and multibyte, as the leaf and in the middle) and a
    path past 4096 bytes."""
    return [tmp_path / ("a" * 256), tmp_path / ("b" * 300) / "x", tmp_path / ("é" * 128),
            tmp_path / "sub" / ("名" * 86) / "y", tmp_path.joinpath(*["c" * 200] * 21)]


@pytest.mark.parametrize("command", COMMANDS)
def test_a_name_too_long_for_the_file_system_is_one_line(command, tmp_path, capsys):
    data = paper_data("single_link", simulation__stop_time=0.1)
    data["sweep"] = {"grid": {"controller.design.wn": [2.0, 3.0]}}
    scenario = write_scenario(tmp_path, data)
    work = tmp_path / "w"
    work.mkdir()
    for out in too_long(work):
        out = out.with_suffix(".fmu") if command == "export" else out
        code = main(argv(command, scenario, out))
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and "--out" in err[0], (command, err)
        assert "bytes" in err[0] and "shorter" in err[0], err
        assert list(work.iterdir()) == []


ODD = ["with space", "tab\there", "dollar$HOME", "é-ß-名前", "semi;colon", "quote'd", "-dash"]


def test_a_name_with_odd_characters_is_just_a_name(tmp_path, capsys):
    scenario = write_scenario(tmp_path, paper_data("single_link", simulation__stop_time=0.05))
    for name in ODD:
        out = tmp_path / name / name
        assert main(["run", str(scenario), "--out", str(out)]) == 0, capsys.readouterr().err
        assert {p.name for p in out.iterdir()} == {"trace.csv", "metrics.json", "units.json",
                                                   "response.png"}
