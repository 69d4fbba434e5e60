"""The package version: one place, read by the recordings it writes and by the package."""

__version__ = "0.1.0"
