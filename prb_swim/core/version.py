"""The package version (one place; read by fit records and the CLI)."""
__version__ = "0.1.0"
