"""The installed fitkit's version, in a module of its own so that every module can name it without importing the package."""

import importlib.metadata

try:
    __version__ = importlib.metadata.version("fitkit")
except importlib.metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+unknown"
