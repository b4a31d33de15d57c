"""Training: the embedded policy, the verifiers and the advisor, on data built by `etts.data`."""
