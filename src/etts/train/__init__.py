"""Training: preference-data synthesis and the action verifier (graded Bradley-Terry)."""
