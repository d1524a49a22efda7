"""Shared infrastructure: errors, defaults, paths, provenance, output folders, model files, executors."""
