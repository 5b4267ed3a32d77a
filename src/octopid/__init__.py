"""octopid: octocopter simulation with the Expert PID flight controller."""

__version__ = "0.1.0"
