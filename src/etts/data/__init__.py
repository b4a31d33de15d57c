"""Data building: LIBERO demos (`demos`), per-step training arrays (`steps`), verifier and advisor
examples (`verifier_data`) and action preference pairs (`pairs`).

Below the policies and verifiers that train on it: what it needs from a policy (the takeover
driver of `etts data demos --takeover`) is passed in.
"""
