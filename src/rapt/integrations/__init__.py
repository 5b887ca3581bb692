"""Integrations with environment and robot frameworks (optional dependencies)."""
