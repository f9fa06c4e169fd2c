"""The wire schemas (JSON Schema files beside this one), shipped as package data."""
