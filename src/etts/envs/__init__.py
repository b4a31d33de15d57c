"""Environments: `tabletop` (fast, pure numpy) and `libero` (the real benchmark)."""
