"""Scenario files shipped with tri-ftc, importable as package data (`tri_ftc_scenarios`)."""
