"""Agents: the method interface and registry, and rampbench's own methods."""

from rampbench.agents.base import Method, available_methods, get_method

__all__ = ["Method", "available_methods", "get_method"]
