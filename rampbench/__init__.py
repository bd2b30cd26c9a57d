"""rampbench: evaluation and ablation toolkit for RL lane-change policies at highway ramps."""

__version__ = "0.1.0"
