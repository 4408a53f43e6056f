"""The package version (one place; the lowest layer, so that writers can record it)."""

__version__ = "0.1.0"
