"""Scenario files: the parameter dataclasses, loading and validation, the generated world."""
