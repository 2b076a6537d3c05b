"""mimicbench: benchmark harness for humanoid imitation of human motion capture."""

__version__ = "0.1.0"
