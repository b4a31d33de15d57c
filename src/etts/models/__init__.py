"""In-house small torch models (tiny VLMs for tests, benchmarks and the embedded default)."""
