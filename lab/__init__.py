"""Runs things: the run engine and its safety guarantee, the recorder, configuration, the CLI."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("springroll-lab")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0+source"
