"""Bundled data: the reference platform file."""
