"""Policies: one protocol (infer(observation) -> action chunk), backends, wrappers."""
