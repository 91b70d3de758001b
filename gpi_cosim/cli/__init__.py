# PYTHON_ARGCOMPLETE_OK
"""The ``gpi-cosim`` command line.

Imports: anything of gpi_cosim; nothing imports it.
"""

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """The ``gpi-cosim`` command (:func:`gpi_cosim.cli.app.main`); SIGINT and SIGTERM are
    handled from the start, before the commands' modules are imported."""
    from gpi_cosim.cli.shutdown import run_command

    def command() -> int:
        from gpi_cosim.cli.app import main as app_main

        return app_main(argv)

    return run_command(command, keep_handlers=argv is None)
