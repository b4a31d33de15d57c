"""Verifiers and the feedback advisor: reasoning verifier V_c, action verifier V_a, advisor F."""
