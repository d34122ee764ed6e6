"""Simulated and adversarial problem instances."""
