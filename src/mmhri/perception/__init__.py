"""Perception: radar windows -> human state (the DRP network with its memory, baselines, training)."""
