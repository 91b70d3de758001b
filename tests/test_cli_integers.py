"""Every integer option of every command (seeds, workers, budgets, versions), found in
the parser, refuses values out of its range in one line with exit status 2, and writes
nothing."""

from __future__ import annotations

import pytest
from paper import paper_data, write_scenario

from gpi_cosim.cli.app import build_parser, main


def integer_options():
    """``(command, flag)`` of each option the parser reads as an int."""
    commands = build_parser()._subparsers._group_actions[0].choices
    return [(name, action.option_strings[-1]) for name, parser in commands.items()
            for action in parser._actions if action.type is int]


OUT_OF_RANGE = (-1, -2 ** 70, 2 ** 32 + 1, 2 ** 70, 10 ** 30)


def test_the_parser_has_integer_options_to_check():
    flags = {flag for _, flag in integer_options()}
    assert {"--seed", "--max-evaluations", "--workers", "--dask-local"} <= flags


@pytest.mark.parametrize("command, flag", integer_options())
def test_an_integer_option_out_of_range_is_one_line_exit_2(command, flag, tmp_path, capsys):
    data = paper_data("single_link", simulation__stop_time=0.1)
    data["sweep"] = {"grid": {"controller.design.wn": [2.0, 3.0]}}
    path = write_scenario(tmp_path, data)
    for value in OUT_OF_RANGE:
        out = tmp_path / ("out.fmu" if command == "export" else f"out{value}")
        argv = [command, str(path), "--out", str(out), flag, str(value)]
        try:
            code = main(argv)
        except SystemExit as exit_:  # argparse's own refusal
            code = exit_.code
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and flag in err[0], (value, err)
        assert err[0].startswith("gpi-cosim: error: ")
        assert not out.exists()
