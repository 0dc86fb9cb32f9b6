"""alfredmat: Moment-based Adversarial Training for ALFRED, reproduced without the simulator."""

__version__ = "0.1.0"
