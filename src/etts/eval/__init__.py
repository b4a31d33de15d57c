"""Evaluation: the runners (`runner`, `ray_runner`), the results store (`store`) and the report (`report`)."""
