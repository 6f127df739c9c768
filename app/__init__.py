"""Composition: runtime loop, scenarios, experiments, CLI and the viser console."""
