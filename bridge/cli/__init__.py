"""Command-line interface of qlk-sumo (``qlk-sumo COMMAND ...``)."""

from bridge.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
