"""JSBSim aircraft definitions; MODEL_DIR is the folder to hand JSBSim as its aircraft path."""

from pathlib import Path

MODEL_DIR = Path(__file__).resolve().parent
