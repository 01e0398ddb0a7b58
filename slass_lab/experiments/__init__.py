"""Experiments: the figures and the seeded policy comparisons of the paper's section IV."""
