"""Outputs read results; they never recompute physics."""
