"""Benchmarks behind `etts bench engine|env|runner|serve|verifier`: each prints JSON as its last line.

They sit above the packages they time (engine, envs, eval, serve, verifiers), so that none of
those imports a benchmark's scenario.
"""
