"""The package's version (a module of its own, so that the modules that write it need
not import the package's public face)."""

__version__ = "0.1.0"
