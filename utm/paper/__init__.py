"""Reproduction of the paper's published numbers and simulations (issue 6)."""
