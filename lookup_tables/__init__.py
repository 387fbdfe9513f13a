"""Shipped lookup tables (data files: ``<name>.manifest.json`` + ``<name>.*.parquet``); see README.md here."""
