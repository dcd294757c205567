"""The package version (one place: ``toolkit.__version__`` and ``occ --version`` read it)."""

__version__ = "0.1.0"
