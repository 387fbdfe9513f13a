"""The forward solver's version: recorded in every run's summary, checkpoint and table provenance."""

__version__ = "0.11.0"
