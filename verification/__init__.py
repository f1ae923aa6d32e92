"""Checks of the model's identities, of the paper's printed equations and of its theorems."""
