"""MJCF models and built-in scenarios (package data)."""
from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent
SCENARIOS_DIR = MODELS_DIR / "scenarios"
