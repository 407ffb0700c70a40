"""Every command's --help is readable at 80 columns: no option name is cut."""

import typer
from typer.testing import CliRunner

from wastegan_cli import app


def _commands(group, prefix: tuple[str, ...] = ()):
    for name, command in group.commands.items():
        if hasattr(command, "commands"):
            yield from _commands(command, (*prefix, name))
        else:
            yield (*prefix, name), command


def test_every_option_name_is_whole_in_help_at_80_columns():
    root = typer.main.get_command(app)
    runner = CliRunner()
    checked = 0
    for path, command in _commands(root):
        result = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "80"}, terminal_width=80)
        assert result.exit_code == 0, (path, result.output)
        for param in command.params:
            for opt in param.opts:
                if opt.startswith("--"):
                    assert opt in result.output, f"wastegan {' '.join(path)} --help cuts {opt}"
        assert max(len(line) for line in result.output.splitlines()) <= 80, path
        checked += 1
    assert checked >= 15
